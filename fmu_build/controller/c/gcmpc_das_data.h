/*
 * gcmpc_das_data.h - the online data of a designed GCMPC DAS schedule, as exported by
 * fmu_build.controller.export (one gcmpc_das_data per build, read-only).
 *
 * Units as in the Python controller (gcmpc_fmu/das.py): SI, ISO 8855 (x forward, y left, yaw and
 * angles positive to the left); the QP of each design in its scaled units (u = Fyf / force_scale).
 * The arrays of a design are the "daqp" backend's problem (H, A, blo, sense, soft weights), the
 * per-step vector maps of gcmpc_fmu/gcmpc/formulation.py (rows_i, rs, Cx, neg_SX, du_lin_coef,
 * K0, inv_tn, Dg, Dp) and what the solution check / cost bound read (T_diag, Cw, coef_rs, Yx, Yv,
 * P0, cost_coef), all row-major.
 */
#ifndef GCMPC_DAS_DATA_H
#define GCMPC_DAS_DATA_H

typedef struct {
    int nv, nt, nsd, nx, nrows, nsig, ndu, mr, N, q, n, nr, soft, window_on, n_in;
    const double *H;        /* nx x nx */
    const double *A;        /* mr x nx: [A_env; A_sig; A_du] */
    const double *f0;       /* nx: the constant part of the linear cost */
    const double *blo;      /* nx + mr */
    const int *sense;       /* nx + mr: DAQP sense flags (8: soft) */
    const double *rho;      /* nx + mr (soft only): DAQP rho_u */
    const double *wsoft;    /* nx + mr (soft only): DAQP w_u */
    const int *rows_i;      /* nrows: bound index of each kept row */
    const double *rs;       /* nrows: row normalizers */
    const double *Cx;       /* nrows x n */
    const double *neg_SX;   /* nsig x n */
    double du_lin_coef;     /* f[0] = du_lin_coef (u_prev + K0 x0) */
    const double *K0;       /* n */
    const double *inv_tn;   /* ndu */
    double tn0;             /* norm of the first rate row */
    const double *Dg;       /* ndu x n */
    const double *Dp;       /* ndu */
    const int *Dj;          /* ndu (all 0: one input) */
    const double *T_diag;   /* nv: v = T w (diagonal for one input) */
    const double *Cw;       /* nrows x nv */
    const double *coef_rs;  /* nrows x N */
    const double *Yx;       /* N q x n */
    const double *Yv;       /* N q x nv */
    const double *P0;       /* n x n */
    const double *cost_coef;/* N x N */
    const int *in_rows;     /* input rows (Mx = 0) of the design's constraints */
    const double *in_a;     /* their Mu coefficient */
    const double *row_scale;/* nr: raw bound of each envelope row at the design speed */
    double alpha_r_max, mu_min, Fyf_max, r_factor, win_lo, win_hi;
    const double *o_extra;  /* extra rows' bounds (ExtraRows), appended to o */
    const double *b0;       /* nrows + nsig + ndu: constant part of the right-hand sides (the
                             * additive channel's margins, -rs const_rows; 0 elsewhere) */
    const double *F3, *F4;  /* n: rows vy, r of the design model's F (nominal prediction) */
    double G3, G4;          /* rows vy, r of its G (one input) */
} gcmpc_das_design;

typedef struct {
    int n_designs;
    const gcmpc_das_design *designs;
    int n_vx, n_alpha, n_tire, n_inv, n_rate, n_ref;
    const double *vx_grid;     /* m/s */
    const double *alpha_grid;  /* rad */
    const int *nearest;        /* n_vx x n_alpha: design index of the nearest feasible point */
    const double *tire_alpha, *tire_F_bar;  /* front F_bar table [rad, N] */
    const double *inv_force, *inv_alpha;    /* |F_bar| -> slip on the monotone branch */
    const double *rate_vx, *rate_max;       /* m/s, rad/s */
    const double *ref_table;   /* n_ref x 6: Fd00 Fd01 Fd10 Fd11 Gd0 Gd1 at vx = (ref_k0+i)/100 */
    double F_bar_max, alpha_inv_max;
    double a, b, g, Ts, force_scale, vx_min;
    int rate_on;
    double rate_fraction;
    int front_mid;             /* DasSettings.front_angle: 1 "mid-step", 0 "start" */
    double dv;                 /* m/s: ax_max N Ts, the speed range of the envelope rows */
    double max_abs_vx, max_abs_vy, max_abs_r, max_abs_delta, angle_max, vx_ref_max;
    double o_clip, daqp_inf, deadline;
    int deadline_on;
    double cost_scale, feas_tol, du_weight;
    int iter_limit;
    double pivot_tol; /* DAQP's pivot_tol (backend_daqp.PIVOT_TOL: 0, no reordering) */
    /* the row screening (backend_daqp.SCREEN_KEEP, SCREEN_SLACK; 0 rows kept: off): rows kept
     * per epigraph block, the envelope rows' margin at the reference point (normalized units) */
    int screen_keep;
    double screen_slack;
    double time_limit_cpu, time_limit_wall; /* DAQP time limit / deadline, by clock (0: none) */
    /* the cold restart's deadline rule (time_limits.second_solve_limit), per deadline: started
     * only before (1 - restart_room) D, its limit cut to end at solvers_end D (from the step's
     * start; DasSettings.backup_room, solvers_room), at least time_limit_floor [s] */
    double restart_room, solvers_end, time_limit_floor;
    int ref_k0;
    int status_optimal, status_soft, status_infeasible, status_fallback,
        status_passthrough_low_speed;
    int same_shape;
    const char *schedule_key;  /* DesignSpec.key(): the designs' cache key */
    const char *data_sha256;   /* SHA-256 of every exported number */
    const char *token;         /* the FMUs' GUID / instantiationToken, from data_sha256 */
} gcmpc_das_data;

#endif
