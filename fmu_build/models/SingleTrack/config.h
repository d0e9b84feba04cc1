/*
 * config.h - SingleTrack: identity, value references and the instance data of the nonlinear
 * single-track (bicycle) vehicle with Fiala tires. The value references here must match
 * FMI2.xml and FMI3.xml (fmu_build checks this at build time).
 */
#ifndef SINGLETRACK_CONFIG_H
#define SINGLETRACK_CONFIG_H

#include <stdbool.h>

#define MODEL_IDENTIFIER SingleTrack
#define MODEL_NAME "SingleTrack"
#define INSTANTIATION_TOKEN "{5d0f3c1e-7b2a-4c8e-9a61-3f2b8e4d1c70}"

#define N_STATES 7  /* X, Y, psi, vx, vy, r, delta */

typedef unsigned int ValueReference;

enum {
    vr_time = 0,
    /* inputs */
    vr_delta_cmd = 1, vr_ax_cmd = 2,
    vr_Cf_scale = 3, vr_Cr_scale = 4, vr_mu_f_scale = 5, vr_mu_r_scale = 6,
    vr_Rmu_f_scale = 7, vr_Rmu_r_scale = 8,
    /* outputs */
    vr_X = 10, vr_Y = 11, vr_psi = 12, vr_vx = 13, vr_vy = 14, vr_r = 15,
    vr_ay = 16, vr_beta = 17, vr_alpha_f = 18, vr_alpha_r = 19, vr_Fyf = 20, vr_Fyr = 21,
    vr_delta = 22, vr_Fzf = 23, vr_Fzr = 24,
    /* parameters */
    vr_m = 30, vr_Iz = 31, vr_a = 32, vr_b = 33, vr_Cf = 34, vr_Cr = 35, vr_mu = 36,
    vr_Rmu_f = 37, vr_Rmu_r = 38, vr_g = 39, vr_h_int = 40, vr_vx_min = 41,
    vr_actuator_enabled = 42, vr_actuator_tau = 43, vr_actuator_rate_max = 44,
    vr_X0 = 50, vr_Y0 = 51, vr_psi0 = 52, vr_vx0 = 53, vr_vy0 = 54, vr_r0 = 55
};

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
