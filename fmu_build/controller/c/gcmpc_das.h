/*
 * gcmpc_das.h - libgcmpc_das: the GCMPC steer-by-wire driver assistance, one control period per
 * call, in C99 (the per-step algorithm of gcmpc_fmu/das.py over data exported from a designed
 * schedule by fmu_build.controller; docs/controller_fmu.md).
 *
 * Units SI, ISO 8855 (x forward, y left, angles and yaw rate positive to the left):
 *   input  vx [m/s], vy [m/s], r [rad/s], delta_driver [rad] (the driver's road-wheel request)
 *   output delta [rad] road-wheel angle command, Fyf_des [N] desired front axle force,
 *          status (St_SolverStatus code of can_dbc/sbw.dbc), reason (GCMPC_DAS_REASON_*),
 *          slack (largest slack as a fraction of its bound), envelope bounds r_max [rad/s],
 *          alpha_r_max [rad], Fyf_max [N] (NaN where the step has none: pass-through, rejected
 *          input), cost_bound (guaranteed cost bound, NaN likewise), solve_time [s].
 *
 * Every state lives in the instance (no globals; the exported data is read-only and may be
 * shared by any number of instances). gcmpc_das_new allocates the instance; gcmpc_das_prepare
 * sets every design's DAQP workspace up (allocation, factorization) at start-up, otherwise the
 * first solve of each design does, as the Python controller does. A workspace, once set up,
 * stays until gcmpc_das_free (gcmpc_das_reset keeps it and forgets its working set): after
 * gcmpc_das_prepare no step allocates (gcmpc_das_workspace_setups counts the set-ups). Bad input never crashes and never gives a NaN command: it is
 * rejected (status fallback, reason GCMPC_DAS_REASON_INVALID_MEASUREMENT).
 */
#ifndef GCMPC_DAS_H
#define GCMPC_DAS_H

#include "gcmpc_das_data.h"

#ifdef __cplusplus
extern "C" {
#endif

/* GCMPC_DAS_SHARED: building a shared libgcmpc_das (the API exported); otherwise the symbols
 * keep the build's visibility (the FMU hides them: it exports the FMI functions only) */
#if defined(GCMPC_DAS_SHARED) && defined(__GNUC__)
#define GCMPC_DAS_API __attribute__((visibility("default")))
#else
#define GCMPC_DAS_API
#endif

/* the exported data of this build (fmu_build.controller writes it as gcmpc_das_data.c) */
extern const gcmpc_das_data GCMPC_DAS_DATA;

/* why a step did not use an in-time solver solution (0: it did); order of gcmpc_fmu.das.REASONS */
enum {
    GCMPC_DAS_REASON_NONE = 0,
    GCMPC_DAS_REASON_INFEASIBLE = 1,
    GCMPC_DAS_REASON_ITERATION_LIMIT = 2,
    GCMPC_DAS_REASON_TIME_LIMIT = 3,
    GCMPC_DAS_REASON_SOLVER_FAILED = 4,
    GCMPC_DAS_REASON_CHECK_FAILED = 5,
    GCMPC_DAS_REASON_DEADLINE = 6,
    GCMPC_DAS_REASON_INVALID_MEASUREMENT = 7
};

/* the compute-budget clock: "cpu" (the calling thread's CPU time) or "wall" (monotonic) */
enum { GCMPC_DAS_CLOCK_CPU = 0, GCMPC_DAS_CLOCK_WALL = 1 };

typedef struct {
    double vx, vy, r, delta_driver;
} gcmpc_das_input;

typedef struct {
    double delta, Fyf_des, slack, r_max, alpha_r_max, Fyf_max, cost_bound, solve_time;
    int status, reason, iterations, design;
} gcmpc_das_output;

typedef struct gcmpc_das gcmpc_das;

/* A new instance over `data` (NULL when out of memory). */
GCMPC_DAS_API gcmpc_das *gcmpc_das_new(const gcmpc_das_data *data);
GCMPC_DAS_API void gcmpc_das_free(gcmpc_das *s);
/* Set every design's DAQP workspace up now (call once after gcmpc_das_new, before the first
 * step); the steps are the same as without it (the same working sets, the same commands).
 * 0, or -1 when a workspace could not be set up (that design's solves then try again, and a
 * failure gives the fallback, reason solver-failed). */
GCMPC_DAS_API int gcmpc_das_prepare(gcmpc_das *s);
/* The number of DAQP workspaces set up since gcmpc_das_new (gcmpc_das_prepare: one per design;
 * every later set-up would be an allocation inside a step). */
GCMPC_DAS_API long gcmpc_das_workspace_setups(const gcmpc_das *s);
/* The number of cold restarts since gcmpc_das_new / the last gcmpc_das_reset: a warm-started
 * DAQP solve that cycled or hit the iteration limit, solved once more from the base working set
 * (before the deadline) before the step settles for the fallback. */
GCMPC_DAS_API long gcmpc_das_cold_restarts(const gcmpc_das *s);
/* The driver-reference state [vy_ref [m/s], r_ref [rad/s]] the next step starts from (the
 * state the last step's driver-intent model produced; zero after gcmpc_das_reset). */
GCMPC_DAS_API void gcmpc_das_xref(const gcmpc_das *s, double xref[2]);
/* The DAQP time limit [s] (0: none) a cold restart gets if the step started at t0 restarts at
 * t (instants of the instance's clock), or -1 if it does not restart: the Python rule
 * (gcmpc_fmu/gcmpc/time_limits.second_solve_limit with das' instants): only before the deadline
 * less DasSettings.backup_room, the limit cut to end solvers_room after t0. */
GCMPC_DAS_API double gcmpc_das_restart_limit(const gcmpc_das *s, double t0, double t);
/* The DAQP pivot_tol of design `design`'s workspace (NaN: not set up). */
GCMPC_DAS_API double gcmpc_das_pivot_tol(const gcmpc_das *s, int design);
/* Zero the reference state, forget the previous command and every solver warm start (the DAQP
 * workspaces stay set up). */
GCMPC_DAS_API void gcmpc_das_reset(gcmpc_das *s);
/* Compute budget of one step [s] (<= 0 or not finite: none) on `clock` (GCMPC_DAS_CLOCK_*);
 * the exported default is the designed controller's DasSettings.deadline. */
GCMPC_DAS_API void gcmpc_das_set_deadline(gcmpc_das *s, double seconds, int clock);
/* One control period; returns the status code (also in out->status). */
GCMPC_DAS_API int gcmpc_das_step(gcmpc_das *s, const gcmpc_das_input *in, gcmpc_das_output *out);
/* The exported data's fingerprints. */
GCMPC_DAS_API const char *gcmpc_das_schedule_key(const gcmpc_das *s);
GCMPC_DAS_API const char *gcmpc_das_data_sha256(const gcmpc_das *s);
/* the data this build exports (GCMPC_DAS_DATA), for callers that load the library at run time */
GCMPC_DAS_API const gcmpc_das_data *gcmpc_das_exported_data(void);

#ifdef __cplusplus
}
#endif
#endif
