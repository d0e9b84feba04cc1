/*
 * fmu_core.h - the FMI-version independent part of the GCMPC_DAS co-simulation FMU: one
 * libgcmpc_das instance, its variables by value reference, the step rule. The FMI 2 / FMI 3 glue
 * (fmi2_glue.c, fmi3_glue.c) only translates calls. Hidden symbols: the shared library exports
 * the FMI functions only.
 *
 * Timing: fmi2DoStep / fmi3DoStep(t, h) runs the controller period that starts at t on the
 * inputs set at t; the outputs read after it are the command for [t, t + h] (a master applies
 * them to the plant over that interval: the order of the Python bench). h must equal the
 * controller period Ts (the designs' step).
 */
#ifndef GCMPC_DAS_FMU_CORE_H
#define GCMPC_DAS_FMU_CORE_H

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

#include "gcmpc_das.h"

/* value references (the model descriptions list the same; tests check them) */
enum {
    VR_VX = 1, VR_VY = 2, VR_R = 3, VR_DELTA_DRIVER = 4,
    VR_DELTA = 10, VR_FYF_DES = 11, VR_STATUS = 12, VR_REASON = 13, VR_SLACK = 14,
    VR_R_MAX = 15, VR_ALPHA_R_MAX = 16, VR_FYF_MAX = 17, VR_COST_BOUND = 18,
    VR_SOLVE_TIME = 19, VR_ITERATIONS = 20,
    VR_DEADLINE = 30, VR_DEADLINE_CLOCK = 31, VR_TS = 32,
    VR_SCHEDULE_KEY = 40, VR_DATA_SHA256 = 41
};

/* The FMI state machine's states this co-simulation FMU has, as bit flags (a call lists the
 * states it is allowed in; the FMI 2.0 / 3.0 standards' state machines, as the Reference-FMUs
 * check them). Reset returns to FMU_INSTANTIATED from any state. */
enum {
    FMU_INSTANTIATED = 1, FMU_INITIALIZATION = 2, FMU_STEP = 4, FMU_TERMINATED = 8
};

typedef void (*fmu_log_fn)(void *env, const char *name, int status, const char *category,
                           const char *message);

typedef struct {
    gcmpc_das *das;
    const gcmpc_das_data *data;
    double in[4];          /* vx, vy, r, delta_driver */
    gcmpc_das_output out;  /* the last period's outputs (NaN replaced by 0, see fmu_core.c) */
    double deadline;       /* s, <= 0: no budget; applied at ExitInitializationMode */
    int deadline_clock;    /* 0 cpu, 1 wall; applied likewise */
    double time;           /* s: the start time, then t + h of the last step */
    int stop_defined;      /* the importer gave a stop time (SetupExperiment / */
    double stop_time;      /* EnterInitializationMode), s: no step goes past it */
    int state;             /* FMU_* */
    char name[128];
    fmu_log_fn log;
    void *log_env;
} FmuController;

FmuController *fmu_new(const char *name, fmu_log_fn log, void *env);
void fmu_free(FmuController *c);
void fmu_reset(FmuController *c);
/* 1 when c is in one of the states `allowed` (FMU_* flags); else logs "<function>: illegal call
 * sequence ..." and returns 0 */
int fmu_allowed(FmuController *c, const char *function, int allowed);
/* the experiment: start time [s], stop time [s] when stop_defined */
void fmu_setup(FmuController *c, double start, int stop_defined, double stop);
int fmu_enter_init(FmuController *c);
int fmu_exit_init(FmuController *c);
int fmu_get_real(FmuController *c, unsigned vr, double *v);
/* Set one variable in call `fn` (its name for the messages): 0, or -1 with a logged error when
 * the variable is not settable in this state (fmu_core.c: the FMI rules) or the value is out of
 * its range */
int fmu_set_real(FmuController *c, const char *fn, unsigned vr, double v);
int fmu_get_int(FmuController *c, unsigned vr, int *v);
int fmu_set_int(FmuController *c, const char *fn, unsigned vr, int v);
int fmu_get_string(FmuController *c, unsigned vr, const char **v);
/* -1 (and a logged error) unless t is finite and the FMU's time (within 1e-9 Ts + 1e-12 |t|),
 * h = Ts and t + h not past a defined stop time (within 1e-9 Ts + 1e-9 |stop|) */
int fmu_do_step(FmuController *c, double t, double h);
void fmu_error(FmuController *c, const char *msg);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif
#endif
