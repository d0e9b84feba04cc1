/*
 * config.h - TwoTrack: identity, value references and the instance data of the two-track
 * (four-wheel) vehicle with quasi-static load transfer, Pacejka Magic Formula lateral tires and a
 * rate-limited steering actuator. The value references here must match FMI2.xml, FMI3.xml and
 * FMI2ME.xml (generated from variables.toml / me.toml; fmu_build checks this at build time).
 */
#ifndef TWOTRACK_CONFIG_H
#define TWOTRACK_CONFIG_H

#include <stdbool.h>

#define MODEL_IDENTIFIER TwoTrack
#define MODEL_NAME "TwoTrack"
#define INSTANTIATION_TOKEN "{9c4e2a71-3f6b-4d58-b0e2-7a1c5d8f3e26}"

#define N_STATES 7            /* X, Y, psi, vx, vy, r, delta */
#define N_EVENT_INDICATORS 2  /* vx (speed clip), actuator rate-limit margin */
#define N_WHEELS 4            /* fl, fr, rl, rr */

typedef unsigned int ValueReference;

enum {
    vr_time = 0,
    /* inputs (as SingleTrack) */
    vr_delta_cmd = 1, vr_ax_cmd = 2,
    vr_Cf_scale = 3, vr_Cr_scale = 4, vr_mu_f_scale = 5, vr_mu_r_scale = 6,
    vr_Rmu_f_scale = 7, vr_Rmu_r_scale = 8,
    /* outputs (as SingleTrack; axle values are wheel means / sums) */
    vr_X = 10, vr_Y = 11, vr_psi = 12, vr_vx = 13, vr_vy = 14, vr_r = 15,
    vr_ay = 16, vr_beta = 17, vr_alpha_f = 18, vr_alpha_r = 19, vr_Fyf = 20, vr_Fyr = 21,
    vr_delta = 22, vr_Fzf = 23, vr_Fzr = 24, vr_ax = 25,
    /* per-wheel outputs */
    vr_alpha_fl = 60, vr_alpha_fr = 61, vr_alpha_rl = 62, vr_alpha_rr = 63,
    vr_Fy_fl = 64, vr_Fy_fr = 65, vr_Fy_rl = 66, vr_Fy_rr = 67,
    vr_Fz_fl = 68, vr_Fz_fr = 69, vr_Fz_rl = 70, vr_Fz_rr = 71,
    /* parameters */
    vr_m = 30, vr_Iz = 31, vr_a = 32, vr_b = 33, vr_mu = 36, vr_g = 39, vr_h_int = 40,
    vr_vx_min = 41, vr_actuator_enabled = 42, vr_actuator_tau = 43, vr_actuator_rate_max = 44,
    vr_X0 = 50, vr_Y0 = 51, vr_psi0 = 52, vr_vx0 = 53, vr_vy0 = 54, vr_r0 = 55,
    vr_pB_f = 80, vr_pC_f = 81, vr_pD_f = 82, vr_pE_f = 83,
    vr_pB_r = 84, vr_pC_r = 85, vr_pD_r = 86, vr_pE_r = 87,
    vr_pDz_f = 88, vr_pDz_r = 89, vr_pBz_f = 90, vr_pBz_r = 91,
    vr_h_cg = 92, vr_track_f = 93, vr_track_r = 94, vr_roll_stiffness_front = 95,
    vr_drive_split_front = 96
};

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
