/*
 * fmu_core.c - see fmu_core.h. Outputs without a value at a step (the force and the bounds of a
 * pass-through or rejected step, NaN in libgcmpc_das and in the Python controller) are 0 on the
 * FMU's outputs: an FMU output is never NaN; the status says what the step was.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmu_core.h"

static double finite_or_zero(double x) { return isfinite(x) ? x : 0.0; }

void fmu_error(FmuController *c, const char *msg) {
    if (c && c->log) c->log(c->log_env, c->name, 3, "logStatusError", msg);
}

FmuController *fmu_new(const char *name, fmu_log_fn log, void *env) {
    FmuController *c = (FmuController *)calloc(1, sizeof(FmuController));
    if (!c) return NULL;
    c->data = &GCMPC_DAS_DATA;
    c->das = gcmpc_das_new(c->data);
    if (!c->das) { free(c); return NULL; }
    /* every design's DAQP workspace now: no doStep allocates; a failure here is not fatal
     * (that design's first solve tries again, a failure there is the solver-failed fallback) */
    if (gcmpc_das_prepare(c->das) < 0 && log)
        log(env, name ? name : "GCMPC_DAS", 1, "logStatusWarning",
            "a DAQP workspace could not be set up at instantiation");
    c->log = log;
    c->log_env = env;
    snprintf(c->name, sizeof c->name, "%s", name ? name : "GCMPC_DAS");
    fmu_reset(c);
    return c;
}

void fmu_free(FmuController *c) {
    if (!c) return;
    gcmpc_das_free(c->das);
    free(c);
}

/* The state right after instantiation: every variable at its start value (the model
 * description's: the deadline and its clock too), state Instantiated. */
void fmu_reset(FmuController *c) {
    gcmpc_das_reset(c->das);
    c->deadline = c->data->deadline_on ? c->data->deadline : 0.0;
    c->deadline_clock = 0;
    memset(c->in, 0, sizeof c->in);
    memset(&c->out, 0, sizeof c->out);
    c->out.status = c->data->status_fallback; /* nothing computed yet */
    c->time = 0.0;
    c->stop_defined = 0;
    c->stop_time = 0.0;
    c->state = FMU_INSTANTIATED;
}

void fmu_setup(FmuController *c, double start, int stop_defined, double stop) {
    c->time = start;
    c->stop_defined = stop_defined != 0;
    c->stop_time = stop_defined ? stop : 0.0;
}

static const char *state_name(int state) {
    switch (state) {
    case FMU_INSTANTIATED: return "Instantiated";
    case FMU_INITIALIZATION: return "Initialization Mode";
    case FMU_STEP: return "Step Mode";
    case FMU_TERMINATED: return "Terminated";
    default: return "an unknown state";
    }
}

int fmu_allowed(FmuController *c, const char *function, int allowed) {
    char msg[200];
    if (!c) return 0;
    if (c->state & allowed) return 1;
    snprintf(msg, sizeof msg, "%s: illegal call sequence (the FMU is in %s)", function,
             state_name(c->state));
    fmu_error(c, msg);
    return 0;
}

int fmu_enter_init(FmuController *c) {
    c->state = FMU_INITIALIZATION;
    return 0;
}

/* The deadline and its clock are parameters (variability fixed): settable in Instantiated and
 * in Initialization Mode, applied here, so a value set in either state is the one the steps
 * run with. */
int fmu_exit_init(FmuController *c) {
    gcmpc_das_set_deadline(c->das, c->deadline, c->deadline_clock);
    c->state = FMU_STEP;
    return 0;
}

int fmu_get_real(FmuController *c, unsigned vr, double *v) {
    switch (vr) {
    case 0: *v = c->time; return 0; /* FMI 3 independent variable */
    case VR_VX: *v = c->in[0]; return 0;
    case VR_VY: *v = c->in[1]; return 0;
    case VR_R: *v = c->in[2]; return 0;
    case VR_DELTA_DRIVER: *v = c->in[3]; return 0;
    case VR_DELTA: *v = c->out.delta; return 0;
    case VR_FYF_DES: *v = c->out.Fyf_des; return 0;
    case VR_SLACK: *v = c->out.slack; return 0;
    case VR_R_MAX: *v = c->out.r_max; return 0;
    case VR_ALPHA_R_MAX: *v = c->out.alpha_r_max; return 0;
    case VR_FYF_MAX: *v = c->out.Fyf_max; return 0;
    case VR_COST_BOUND: *v = c->out.cost_bound; return 0;
    case VR_SOLVE_TIME: *v = c->out.solve_time; return 0;
    case VR_DEADLINE: *v = c->deadline; return 0;
    case VR_TS: *v = c->data->Ts; return 0;
    default: return -1;
    }
}

/* The variables a Set may name, with what the model description says of them (build.py):
 * inputs (continuous, causality input), the two fixed parameters, and the rest (outputs, the
 * constant Ts and the FMI 3 independent time), which no Set may change. */
static const char *var_name(unsigned vr) {
    switch (vr) {
    case 0: return "time";
    case VR_VX: return "vx";
    case VR_VY: return "vy";
    case VR_R: return "r";
    case VR_DELTA_DRIVER: return "delta_driver";
    case VR_DELTA: return "delta";
    case VR_FYF_DES: return "Fyf_des";
    case VR_STATUS: return "status";
    case VR_REASON: return "reason";
    case VR_SLACK: return "slack";
    case VR_R_MAX: return "r_max";
    case VR_ALPHA_R_MAX: return "alpha_r_max";
    case VR_FYF_MAX: return "Fyf_max";
    case VR_COST_BOUND: return "cost_bound";
    case VR_SOLVE_TIME: return "solve_time";
    case VR_ITERATIONS: return "iterations";
    case VR_DEADLINE: return "deadline";
    case VR_DEADLINE_CLOCK: return "deadline_clock";
    case VR_TS: return "Ts";
    case VR_SCHEDULE_KEY: return "schedule_key";
    case VR_DATA_SHA256: return "data_sha256";
    default: return NULL;
    }
}

/* The FMI 2.0 / 3.0 rules for Set (co-simulation, the states this FMU has):
 *   inputs: Instantiated (they have start values), Initialization Mode and Step Mode;
 *   parameters of variability fixed (deadline, deadline_clock): Instantiated and
 *     Initialization Mode only (this FMU has no tunable parameter, none is settable in Step Mode);
 *   outputs, constants, the independent variable: never;
 *   nothing in Terminated.
 * 1 when vr (of the Set's type, `is_real`) may be set now; else a logged error naming the
 * call, the variable, its kind and the state, and 0. */
static int settable(FmuController *c, const char *fn, unsigned vr, int is_real) {
    char msg[240];
    const char *name = var_name(vr);
    int is_input = vr >= VR_VX && vr <= VR_DELTA_DRIVER;
    int is_param = vr == VR_DEADLINE || vr == VR_DEADLINE_CLOCK;
    int real_vr = is_input || vr == VR_DEADLINE;
    int allowed;
    if (!name || ((is_input || is_param) && real_vr != is_real)) {
        snprintf(msg, sizeof msg, "%s: value reference %u is no settable variable of this type",
                 fn, vr);
        fmu_error(c, msg);
        return 0;
    }
    if (!is_input && !is_param) {
        snprintf(msg, sizeof msg, "%s: %s (value reference %u) is %s: not settable", fn, name, vr,
                 vr == 0 ? "the independent variable" : vr == VR_TS ? "a constant" : "an output");
        fmu_error(c, msg);
        return 0;
    }
    allowed = is_input ? (FMU_INSTANTIATED | FMU_INITIALIZATION | FMU_STEP)
                       : (FMU_INSTANTIATED | FMU_INITIALIZATION);
    if (c->state & allowed) return 1;
    snprintf(msg, sizeof msg, "%s: %s (value reference %u, %s) is not settable in %s%s", fn, name,
             vr, is_input ? "an input" : "a parameter of variability fixed", state_name(c->state),
             is_input ? "" : " (only in Instantiated and Initialization Mode)");
    fmu_error(c, msg);
    return 0;
}

int fmu_set_real(FmuController *c, const char *fn, unsigned vr, double v) {
    char msg[200];
    if (!settable(c, fn, vr, 1)) return -1;
    /* any value is accepted on an input: the controller rejects bad measurements itself */
    switch (vr) {
    case VR_VX: c->in[0] = v; return 0;
    case VR_VY: c->in[1] = v; return 0;
    case VR_R: c->in[2] = v; return 0;
    case VR_DELTA_DRIVER: c->in[3] = v; return 0;
    default: /* VR_DEADLINE */
        if (!(v >= 0.0 && v < 1.0)) {
            snprintf(msg, sizeof msg, "%s: deadline = %g s: must be in [0, 1) s (0: no budget)",
                     fn, v);
            fmu_error(c, msg);
            return -1;
        }
        c->deadline = v;
        return 0;
    }
}

int fmu_get_int(FmuController *c, unsigned vr, int *v) {
    switch (vr) {
    case VR_STATUS: *v = c->out.status; return 0;
    case VR_REASON: *v = c->out.reason; return 0;
    case VR_ITERATIONS: *v = c->out.iterations; return 0;
    case VR_DEADLINE_CLOCK: *v = c->deadline_clock; return 0;
    default: return -1;
    }
}

int fmu_set_int(FmuController *c, const char *fn, unsigned vr, int v) {
    char msg[200];
    if (!settable(c, fn, vr, 0)) return -1;
    if (v != 0 && v != 1) { /* VR_DEADLINE_CLOCK */
        snprintf(msg, sizeof msg, "%s: deadline_clock = %d: must be 0 (CPU) or 1 (wall)", fn, v);
        fmu_error(c, msg);
        return -1;
    }
    c->deadline_clock = v;
    return 0;
}

int fmu_get_string(FmuController *c, unsigned vr, const char **v) {
    if (vr == VR_SCHEDULE_KEY) { *v = c->data->schedule_key; return 0; }
    if (vr == VR_DATA_SHA256) { *v = c->data->data_sha256; return 0; }
    return -1;
}

int fmu_do_step(FmuController *c, double t, double h) {
    gcmpc_das_input in;
    double Ts = c->data->Ts;
    if (!isfinite(t)) {
        char msg[120];
        snprintf(msg, sizeof msg, "DoStep: communication point t = %g s is not finite", t);
        fmu_error(c, msg);
        return -1;
    }
    /* the step must start where the last one ended (or at the start time): an importer that
     * skips or repeats a step is told; the tolerance (20 ps at Ts = 20 ms, plus 1e-12 of |t| for
     * an importer's own rounding of long runs) is far below a period */
    if (!(fabs(t - c->time) <= 1e-9 * Ts + 1e-12 * fabs(c->time))) {
        char msg[200];
        snprintf(msg, sizeof msg, "DoStep: currentCommunicationPoint = %.16g s, but the FMU's "
                 "time is %.16g s (the start time plus the steps done): a skipped or repeated step",
                 t, c->time);
        fmu_error(c, msg);
        return -1;
    }
    if (!(fabs(h - Ts) <= 1e-9 * Ts)) {
        char msg[160];
        snprintf(msg, sizeof msg, "communication step %.9g s: this controller runs every "
                 "Ts = %.9g s (its designs' period); step with h = Ts", h, Ts);
        fmu_error(c, msg);
        return -1;
    }
    /* FMI 2.0 / 3.0: a step past a defined stop time is an error (the tolerance is fmpy's
     * rel_tol 1e-9 of the stop time, with which its master takes the last step) */
    if (c->stop_defined && t + h > c->stop_time + 1e-9 * Ts + 1e-9 * fabs(c->stop_time)) {
        char msg[200];
        snprintf(msg, sizeof msg, "DoStep: the step from %.16g s to %.16g s goes past the stop "
                 "time %.16g s", t, t + h, c->stop_time);
        fmu_error(c, msg);
        return -1;
    }
    in.vx = c->in[0];
    in.vy = c->in[1];
    in.r = c->in[2];
    in.delta_driver = c->in[3];
    gcmpc_das_step(c->das, &in, &c->out);
    c->out.Fyf_des = finite_or_zero(c->out.Fyf_des);
    c->out.r_max = finite_or_zero(c->out.r_max);
    c->out.alpha_r_max = finite_or_zero(c->out.alpha_r_max);
    c->out.Fyf_max = finite_or_zero(c->out.Fyf_max);
    c->out.cost_bound = finite_or_zero(c->out.cost_bound);
    c->time = t + h;
    return 0;
}
