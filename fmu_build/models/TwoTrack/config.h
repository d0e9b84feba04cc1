/*
 * config.h - TwoTrack: identity and instance data of the two-track (four-wheel) vehicle with
 * quasi-static load transfer, Pacejka Magic Formula lateral tires and a rate-limited steering
 * actuator. The variables (value references, units, starts, ranges) are in variables.toml; the
 * generated variables.c maps them to the fields below.
 */
#ifndef TWOTRACK_CONFIG_H
#define TWOTRACK_CONFIG_H

#include <stdbool.h>

#define MODEL_IDENTIFIER TwoTrack
#define MODEL_NAME "TwoTrack"

#define N_STATES 7            /* X, Y, psi, vx, vy, r, delta */
#define N_EVENT_INDICATORS 2  /* vx (speed clip), actuator rate-limit margin */
#define N_WHEELS 4            /* fl, fr, rl, rr */
#define HAS_PROJECT_STATES    /* vehicle.c: vx >= 0 */

/* Indices into ModelData.x and the wheel arrays */
enum { ix_X = 0, ix_Y, ix_psi, ix_vx, ix_vy, ix_r, ix_delta };
enum { FL = 0, FR, RL, RR };

typedef struct {
    /* inputs */
    double delta_cmd, ax_cmd;
    double Cf_scale, Cr_scale, mu_f_scale, mu_r_scale, Rmu_f_scale, Rmu_r_scale;
    /* parameters (SI) */
    double m, Iz, a, b, mu, g, h_int, vx_min;
    bool   actuator_enabled;
    double actuator_tau, actuator_rate_max;
    double X0, Y0, psi0, vx0, vy0, r0;
    double pB_f, pC_f, pD_f, pE_f, pB_r, pC_r, pD_r, pE_r, pDz_f, pDz_r, pBz_f, pBz_r;
    double h_cg, track_f, track_r, roll_stiffness_front, drive_split_front;
    /* continuous state */
    double x[N_STATES];
    /* outputs other than the states (computed by calculateValues) */
    double ay, ax, beta, alpha_f, alpha_r, Fyf, Fyr, delta, Fzf, Fzr;
    double alpha_w[N_WHEELS], Fy_w[N_WHEELS], Fz_w[N_WHEELS];
} ModelData;

#endif /* TWOTRACK_CONFIG_H */
