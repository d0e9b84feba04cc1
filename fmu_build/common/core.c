/*
 * core.c - the shared, model-independent C core of the FMUs: logging, instance creation, the
 * mode check, get / set and range checks through the model's variable table, start values,
 * the continuous-state copy, the fixed-step RK4 co-simulation loop, FMU-state copies and
 * serialization, and the Model Exchange helpers the FMI 2 and FMI 3 glue share.
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "model.h"

#define SERIAL_MAGIC "GCMPCFMU"  /* 8 bytes */
#define MESSAGE_LENGTH 1024

void modelLog(ModelInstance *comp, Status status, const char *category, const char *fmt, ...) {
    char message[MESSAGE_LENGTH];
    char *p;
    va_list args;
    if (!comp || !comp->logAdapter || !comp->logger) return;
    if (status < Warning && !comp->loggingOn) return;
    va_start(args, fmt);
    vsnprintf(message, sizeof(message), fmt, args);
    va_end(args);
    /* FMI 2 importers treat the message as a printf format: never hand them a '%' */
    for (p = message; *p; p++) {
        if (*p == '%') *p = ' ';
    }
    comp->logAdapter(comp, status, category, message);
}

bool allowedIn(ModelInstance *comp, const char *function, int allowed) {
    if (!comp) return false;
    if ((int)comp->state & allowed) return true;
    logError(comp, "%s: not allowed in the current mode (state flag %d)", function,
             (int)comp->state);
    return false;
}

ModelInstance *createInstance(const char *instanceName, FMIVersion version, void *environment,
                              void *logger, LogAdapter adapter, bool loggingOn) {
    ModelInstance *comp = (ModelInstance *)calloc(1, sizeof(ModelInstance));
    const char *name = instanceName ? instanceName : "";
    if (!comp) return NULL;
    comp->instanceName = (char *)malloc(strlen(name) + 1);
    if (!comp->instanceName) {
        free(comp);
        return NULL;
    }
    strcpy(comp->instanceName, name);
    comp->fmiVersion = version;
    comp->environment = environment;
    comp->logger = logger;
    comp->logAdapter = adapter;
    comp->loggingOn = loggingOn;
    comp->state = Instantiated;
    comp->time = 0.0;
    comp->isDirtyValues = true;
    setStartValues(comp);
    return comp;
}

void freeInstance(ModelInstance *comp) {
    if (!comp) return;
    free(comp->instanceName);
    free(comp);
}

/* ---- the variable table ---------------------------------------------------------------------- */

static const VariableInfo *findVariable(ValueReference vr) {
    size_t lo = 0, hi = nModelVariables;
    while (lo < hi) {  /* binary search: the table is sorted by value reference */
        const size_t mid = lo + (hi - lo) / 2;
        if (modelVariables[mid].vr == vr) return &modelVariables[mid];
        if (modelVariables[mid].vr < vr) lo = mid + 1; else hi = mid;
    }
    return NULL;
}

static double *float64Field(ModelData *d, const VariableInfo *v) {
    return (double *)(void *)((char *)d + v->offset);
}

static bool *booleanField(ModelData *d, const VariableInfo *v) {
    return (bool *)(void *)((char *)d + v->offset);
}

void setStartValues(ModelInstance *comp) {
    size_t i;
    for (i = 0; i < nModelVariables; i++) {
        const VariableInfo *v = &modelVariables[i];
        if (v->kind == OutputVar) continue;
        if (v->type == BooleanVar) {
            *booleanField(&comp->data, v) = v->start != 0.0;
        } else {
            *float64Field(&comp->data, v) = v->start;
        }
    }
    applyInitialState(comp);
}

Status checkParameters(ModelInstance *comp) {
    bool ok = true;
    size_t i;
    for (i = 0; i < nModelVariables; i++) {
        const VariableInfo *v = &modelVariables[i];
        double value;
        if (v->kind == OutputVar || v->type != Float64Var) continue;
        value = *float64Field(&comp->data, v);
        if (isfinite(value) && value >= v->min && value <= v->max) continue;
        logError(comp, "invalid %s %s = %g %s: must be finite and in %s", v->kind == InputVar ?
                 "input" : "parameter", v->name, value, v->unit, v->range);
        ok = false;
    }
    return ok ? OK : Error;
}

void refreshValues(ModelInstance *comp) {
    if (comp->state & (Instantiated | InitializationMode)) applyInitialState(comp);
    if (comp->isDirtyValues) calculateValues(comp);
}

/* der(x_i), the state locals and the event indicators of Model Exchange */
static bool glueFloat64(ModelInstance *comp, ValueReference vr, double *value) {
    if (!comp->isModelExchange) return false;
    if (vr >= DER_VR_BASE && vr < DER_VR_BASE + N_STATES) {
        double dx[N_STATES];
        getDerivatives(comp, comp->data.x, dx);
        *value = dx[vr - DER_VR_BASE];
        return true;
    }
    if (vr >= STATE_VR_BASE && vr < STATE_VR_BASE + N_STATES) {
        *value = comp->data.x[vr - STATE_VR_BASE];
        return true;
    }
#if N_EVENT_INDICATORS > 0
    if (vr >= EVENT_VR_BASE && vr < EVENT_VR_BASE + N_EVENT_INDICATORS) {
        double z[N_EVENT_INDICATORS];
        getEventIndicators(comp, z);
        *value = z[vr - EVENT_VR_BASE];
        return true;
    }
#endif
    return false;
}

Status getFloat64(ModelInstance *comp, ValueReference vr, double *value) {
    const VariableInfo *v;
    if (vr == VR_TIME) {
        *value = comp->time;
        return OK;
    }
    v = findVariable(vr);
    if (v && v->type == Float64Var) {
        *value = *float64Field(&comp->data, v);
        return OK;
    }
    if (glueFloat64(comp, vr, value)) return OK;
    logError(comp, "get: unknown Real/Float64 value reference %u", vr);
    return Error;
}

/* Only inputs and parameters are settable, fixed parameters only before the end of
 * initialization. */
static bool settable(ModelInstance *comp, const VariableInfo *v) {
    if (v->kind == OutputVar) {
        logError(comp, "set: %s (value reference %u) is an output and cannot be set", v->name,
                 v->vr);
        return false;
    }
    if (v->kind == FixedParameter && !(comp->state & (Instantiated | InitializationMode))) {
        logError(comp, "set: %s is a fixed parameter and can only be set before the end of "
                 "initialization", v->name);
        return false;
    }
    return true;
}

Status setFloat64(ModelInstance *comp, ValueReference vr, double value) {
    const VariableInfo *v = findVariable(vr);
    if (!v || v->type != Float64Var) {
        if (vr == VR_TIME) {
            logError(comp, "set: time (value reference 0) cannot be set");
        } else {
            logError(comp, "set: unknown Real/Float64 value reference %u", vr);
        }
        return Error;
    }
    if (!settable(comp, v)) return Error;
    *float64Field(&comp->data, v) = value;
    return OK;
}

Status getBoolean(ModelInstance *comp, ValueReference vr, bool *value) {
    const VariableInfo *v = findVariable(vr);
    if (!v || v->type != BooleanVar) {
        logError(comp, "get: unknown Boolean value reference %u", vr);
        return Error;
    }
    *value = *booleanField(&comp->data, v);
    return OK;
}

Status setBoolean(ModelInstance *comp, ValueReference vr, bool value) {
    const VariableInfo *v = findVariable(vr);
    if (!v || v->type != BooleanVar) {
        logError(comp, "set: unknown Boolean value reference %u", vr);
        return Error;
    }
    if (!settable(comp, v)) return Error;
    *booleanField(&comp->data, v) = value;
    return OK;
}

/* ---- continuous states and the fixed-step solver ------------------------------------------------ */

void getContinuousStates(const ModelInstance *comp, double x[]) {
    size_t i;
    for (i = 0; i < N_STATES; i++) x[i] = comp->data.x[i];
}

void setContinuousStates(ModelInstance *comp, const double x[]) {
    size_t i;
    for (i = 0; i < N_STATES; i++) comp->data.x[i] = x[i];
}

#ifndef HAS_PROJECT_STATES
void projectStates(const ModelInstance *comp, double x[]) {
    (void)comp;
    (void)x;
}
#endif

/* One classic RK4 step of size h from x (in place). */
static void rk4Step(const ModelInstance *comp, double x[], double h) {
    double k1[N_STATES], k2[N_STATES], k3[N_STATES], k4[N_STATES], xs[N_STATES];
    size_t i;
    getDerivatives(comp, x, k1);
    for (i = 0; i < N_STATES; i++) xs[i] = x[i] + 0.5 * h * k1[i];
    getDerivatives(comp, xs, k2);
    for (i = 0; i < N_STATES; i++) xs[i] = x[i] + 0.5 * h * k2[i];
    getDerivatives(comp, xs, k3);
    for (i = 0; i < N_STATES; i++) xs[i] = x[i] + h * k3[i];
    getDerivatives(comp, xs, k4);
    for (i = 0; i < N_STATES; i++) x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    projectStates(comp, x);
}

/* The most fixed RK4 substeps one communication step may take: a step longer than
 * MAX_SUBSTEPS * h_int (1000 s at the default h_int = 1 ms) is refused. It bounds the time one
 * doStep can run (docs/plant.md: 0.24 s CPU SingleTrack, 0.70 s TwoTrack at the cap) and keeps
 * the substep count far inside a long (the cast below is then defined). */
#define MAX_SUBSTEPS 1e6

bool outputsFinite(ModelInstance *comp, const char *function) {
    size_t i;
    bool ok = true;
    if (comp->isDirtyValues) calculateValues(comp);
    for (i = 0; i < nModelVariables; i++) {
        const VariableInfo *v = &modelVariables[i];
        double value;
        if (v->kind != OutputVar || v->type != Float64Var) continue;
        value = *float64Field(&comp->data, v);
        if (isfinite(value)) continue;
        logError(comp, "%s: output %s = %g %s is not finite at t = %g s (the parameters or "
                 "inputs are beyond what the model can evaluate)", function, v->name, value,
                 v->unit, comp->time);
        ok = false;
    }
    return ok;
}

bool statesArgFinite(ModelInstance *comp, const char *function, const double x[]) {
    size_t i;
    for (i = 0; i < N_STATES; i++) {
        if (!isfinite(x[i])) {
            logError(comp, "%s: state %u = %g is not finite: refused (the state is unchanged)",
                     function, (unsigned)i, x[i]);
            return false;
        }
    }
    return true;
}

Status doFixedSteps(ModelInstance *comp, double tEnd) {
    const double h_int = FIXED_SOLVER_STEP(comp);
    const double t0 = comp->time;
    const double span = tEnd - t0;
    double x[N_STATES];
    double n_full, remainder;
    long k, n;
    size_t i;

    if (!(h_int > 0.0)) {
        logError(comp, "doStep: the fixed solver step %g s must be > 0", h_int);
        return Error;
    }
    if (!(span >= 0.0) || !isfinite(span)) {
        logError(comp, "doStep: invalid communication step size %g s", span);
        return Error;
    }
    if (span == 0.0) {  /* h > 0 (the glue checks it) rounded away: no step is possible */
        logError(comp, "doStep: t + h == t = %g s (the step is below the resolution of t): no "
                 "progress", t0);
        return Error;
    }
    if (!(span <= MAX_SUBSTEPS * h_int)) {
        logError(comp, "doStep: a communication step of %g s needs %g RK4 substeps of h_int = %g "
                 "s, more than the maximum %g (at most %g s per step at this h_int)", span,
                 ceil(span / h_int), h_int, MAX_SUBSTEPS, MAX_SUBSTEPS * h_int);
        return Error;
    }
    /* Substeps at t0 + k h_int; a remainder below 1e-9 h_int is merged into the last substep so
     * that rounding never produces a vanishing extra substep. */
    n_full = floor(span / h_int);
    remainder = span - n_full * h_int;
    if (remainder <= 1e-9 * h_int && n_full >= 1.0) {
        n = (long)n_full;
    } else {
        n = (long)n_full + 1;
    }
    getContinuousStates(comp, x);
    for (k = 0; k < n; k++) {
        const double ta = t0 + (double)k * h_int;
        const double tb = (k == n - 1) ? tEnd : t0 + (double)(k + 1) * h_int;
        rk4Step(comp, x, tb - ta);
    }
    for (i = 0; i < N_STATES; i++) {
        if (!isfinite(x[i])) {
            logError(comp, "doStep: state %u became non-finite at t = %g s", (unsigned)i, tEnd);
            return Error;
        }
    }
    setContinuousStates(comp, x);
    comp->time = tEnd;
    comp->isDirtyValues = true;
    return outputsFinite(comp, "doStep") ? OK : Error;
}

/* Layout: magic[8] | uint32 size of payload | double time | int32 state | ModelData */
size_t serializedStateSize(void) {
    return 8 + sizeof(unsigned int) + sizeof(double) + sizeof(int) + sizeof(ModelData);
}

void serializeState(const ModelInstance *snapshot, unsigned char *buffer) {
    unsigned int payload = (unsigned int)sizeof(ModelData);
    int state = (int)snapshot->state;
    unsigned char *p = buffer;
    memcpy(p, SERIAL_MAGIC, 8);
    p += 8;
    memcpy(p, &payload, sizeof(payload));
    p += sizeof(payload);
    memcpy(p, &snapshot->time, sizeof(double));
    p += sizeof(double);
    memcpy(p, &state, sizeof(int));
    p += sizeof(int);
    memcpy(p, &snapshot->data, sizeof(ModelData));
}

Status deserializeState(ModelInstance *comp, const unsigned char *buffer, size_t size,
                        ModelInstance *target) {
    unsigned int payload;
    int state;
    const unsigned char *p = buffer;
    if (!buffer || size != serializedStateSize() || memcmp(p, SERIAL_MAGIC, 8) != 0) {
        logError(comp, "deserialize: the buffer (%u bytes) is not a serialized state of this "
                 "model (%u bytes expected)", (unsigned)size, (unsigned)serializedStateSize());
        return Error;
    }
    p += 8;
    memcpy(&payload, p, sizeof(payload));
    p += sizeof(payload);
    if (payload != sizeof(ModelData)) {
        logError(comp, "deserialize: model data size %u does not match %u", payload,
                 (unsigned)sizeof(ModelData));
        return Error;
    }
    memcpy(&target->time, p, sizeof(double));
    p += sizeof(double);
    memcpy(&state, p, sizeof(int));
    p += sizeof(int);
    target->state = (ModelState)state;
    memcpy(&target->data, p, sizeof(ModelData));
    target->isDirtyValues = true;
    return OK;
}

Status checkAfterSet(ModelInstance *comp, const ModelData *before, Status status) {
    if (status <= Warning && !(comp->state & (Instantiated | InitializationMode))) {
        Status check = checkParameters(comp);
        if (check > status) status = check;
    }
    if (status >= Error) {
        comp->data = *before;  /* reject the whole batch */
    }
    comp->isDirtyValues = true;
    return status;
}

/* ---- FMU-state copies ----------------------------------------------------------------------- */

ModelInstance *copyState(ModelInstance *comp, ModelInstance *reuse) {
    ModelInstance *copy = reuse ? reuse : (ModelInstance *)malloc(sizeof(ModelInstance));
    if (!copy) {
        logError(comp, "get FMU state: out of memory");
        return NULL;
    }
    *copy = *comp;
    copy->instanceName = NULL;  /* never owned by a state copy */
    return copy;
}

void restoreState(ModelInstance *comp, const ModelInstance *saved) {
    comp->time = saved->time;
    comp->state = saved->state;
    comp->data = saved->data;
    comp->isDirtyValues = true;
}

/* ---- Model Exchange ------------------------------------------------------------------------- */

void currentStates(ModelInstance *comp) {
    if (comp->state & (Instantiated | InitializationMode)) applyInitialState(comp);
}

/* true when projectStates changes x; x is projected in place */
static bool projectionChanges(const ModelInstance *comp, double x[]) {
    double before[N_STATES];
    size_t i;
    for (i = 0; i < N_STATES; i++) before[i] = x[i];
    projectStates(comp, x);
    for (i = 0; i < N_STATES; i++) {
        if (x[i] != before[i]) return true;
    }
    return false;
}

bool meStepEventDue(ModelInstance *comp) {
    double x[N_STATES];
    getContinuousStates(comp, x);
    return projectionChanges(comp, x);
}

bool meApplyProjection(ModelInstance *comp) {
    const bool changed = projectionChanges(comp, comp->data.x);
    if (changed) comp->isDirtyValues = true;
    return changed;
}

bool statesFinite(ModelInstance *comp, const char *function) {
    size_t i;
    for (i = 0; i < N_STATES; i++) {
        if (!isfinite(comp->data.x[i])) {
            logError(comp, "%s: state %u is non-finite at t = %g s", function, (unsigned)i,
                     comp->time);
            return false;
        }
    }
    return true;
}
