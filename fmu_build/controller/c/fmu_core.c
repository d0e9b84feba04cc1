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
    c->state = FMU_INSTANTIATED;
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

int fmu_set_real(FmuController *c, unsigned vr, double v) {
    /* any value is accepted on an input: the controller rejects bad measurements itself */
    switch (vr) {
    case VR_VX: c->in[0] = v; return 0;
    case VR_VY: c->in[1] = v; return 0;
    case VR_R: c->in[2] = v; return 0;
    case VR_DELTA_DRIVER: c->in[3] = v; return 0;
    case VR_DEADLINE:
        if (!(c->state & (FMU_INSTANTIATED | FMU_INITIALIZATION)) || !(v >= 0.0 && v < 1.0))
            return -1;
        c->deadline = v;
        return 0;
    default: return -1;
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

int fmu_set_int(FmuController *c, unsigned vr, int v) {
    if (vr == VR_DEADLINE_CLOCK && (c->state & (FMU_INSTANTIATED | FMU_INITIALIZATION)) &&
        (v == 0 || v == 1)) {
        c->deadline_clock = v;
        return 0;
    }
    return -1;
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
    if (!(fabs(h - Ts) <= 1e-9 * Ts)) {
        char msg[160];
        snprintf(msg, sizeof msg, "communication step %.9g s: this controller runs every "
                 "Ts = %.9g s (its designs' period); step with h = Ts", h, Ts);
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
