/*
 * config.h - SingleTrack: identity and instance data of the nonlinear single-track (bicycle)
 * vehicle with Fiala tires. The variables (value references, units, starts, ranges) are in
 * variables.toml; the generated variables.c maps them to the fields below.
 */
#ifndef SINGLETRACK_CONFIG_H
#define SINGLETRACK_CONFIG_H

#include <stdbool.h>

#define MODEL_IDENTIFIER SingleTrack
#define MODEL_NAME "SingleTrack"

#define N_STATES 7  /* X, Y, psi, vx, vy, r, delta */
#define HAS_PROJECT_STATES  /* vehicle.c: vx >= 0 */

/* Indices into ModelData.x */
enum { ix_X = 0, ix_Y, ix_psi, ix_vx, ix_vy, ix_r, ix_delta };

typedef struct {
    /* inputs */
    double delta_cmd, ax_cmd;
    double Cf_scale, Cr_scale, mu_f_scale, mu_r_scale, Rmu_f_scale, Rmu_r_scale;
    /* parameters (SI) */
    double m, Iz, a, b, Cf, Cr, mu, Rmu_f, Rmu_r, g, h_int, vx_min;
    bool   actuator_enabled;
    double actuator_tau, actuator_rate_max;
    double X0, Y0, psi0, vx0, vy0, r0;
    /* continuous state */
    double x[N_STATES];
    /* outputs other than the states (computed by calculateValues) */
    double ay, beta, alpha_f, alpha_r, Fyf, Fyr, delta, Fzf, Fzr;
} ModelData;

#endif /* SINGLETRACK_CONFIG_H */
