/*
 * cosimulation.c - model-independent parts of the FMUs: logging, instance creation, the mode
 * check, the fixed-step RK4 co-simulation loop and FMU-state serialization.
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

Status doFixedSteps(ModelInstance *comp, double tEnd) {
    const double h_int = fixedSolverStep(comp);
    const double t0 = comp->time;
    const double span = tEnd - t0;
    double x[N_STATES];
    double n_full, remainder;
    long k, n;
    size_t i;

    if (!(span >= 0.0) || !isfinite(span)) {
        logError(comp, "doStep: invalid communication step size %g s", span);
        return Error;
    }
    if (span == 0.0) return OK;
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
    return OK;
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
