/*
 * model.h - the interface between the shared FMI glue (fmi2Functions.c, fmi3Functions.c,
 * cosimulation.c) and one model (models/<Model>/model.c + config.h).
 *
 * The glue knows nothing about the physics: it owns the instance life cycle, the mode machine,
 * logging, FMU-state copies, the fixed-step RK4 co-simulation loop and (compiled with
 * -DMODEL_EXCHANGE) the Model Exchange interface over the same model functions. A model supplies its data
 * (ModelData in config.h), its value references and the functions declared at the end of this
 * file. Plain C99, no globals: every value lives in the ModelInstance.
 */
#ifndef GCMPC_FMU_MODEL_H
#define GCMPC_FMU_MODEL_H

#include <stdbool.h>
#include <stddef.h>

#include "config.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef enum { OK = 0, Warning, Discard, Error, Fatal } Status;

/* Modes as bit flags so that a function can list the modes it is allowed in. */
typedef enum {
    StartAndEnd        = 1 << 0,
    Instantiated       = 1 << 1,
    InitializationMode = 1 << 2,
    StepMode           = 1 << 3,
    Terminated         = 1 << 4,
    ErrorState         = 1 << 5,
    /* Model Exchange only */
    EventMode          = 1 << 6,
    ContinuousTimeMode = 1 << 7
} ModelState;

/* Model Exchange: event indicators a model provides (config.h may define N_EVENT_INDICATORS and
 * then implements getEventIndicators); the glue answers der(x_i) at DER_VR_BASE + i and x_i at
 * STATE_VR_BASE + i itself (for states that are no model variable). */
#ifndef N_EVENT_INDICATORS
#define N_EVENT_INDICATORS 0
#endif
#define DER_VR_BASE 1000u
#define STATE_VR_BASE 2000u

typedef enum { FMIVersion2 = 2, FMIVersion3 = 3 } FMIVersion;

typedef struct ModelInstance ModelInstance;

/* Adapter from the generic logger to the FMI-version specific callback (set by the glue). */
typedef void (*LogAdapter)(ModelInstance *comp, Status status, const char *category,
                           const char *message);

struct ModelInstance {
    /* owned by the glue */
    char       *instanceName;
    FMIVersion  fmiVersion;
    ModelState  state;
    double      time;            /* s, simulation time of the last communication point */
    bool        loggingOn;
    bool        isDirtyValues;   /* outputs must be recomputed before the next get */
    void       *environment;     /* fmi2ComponentEnvironment / fmi3InstanceEnvironment */
    void       *logger;          /* the FMI callback, cast by the adapter */
    LogAdapter  logAdapter;
    bool        isModelExchange; /* instantiated as Model Exchange (the importer integrates) */
    /* owned by the model (config.h) */
    ModelData   data;
};

/* ---- provided by common/cosimulation.c ---------------------------------------------------- */

/* printf-style logging through the FMI callback. Errors and warnings are always passed on,
 * other categories only when debug logging is on. */
void modelLog(ModelInstance *comp, Status status, const char *category, const char *fmt, ...);
#define logError(comp, ...) modelLog((comp), Error, "logStatusError", __VA_ARGS__)

/* true when comp is in one of the modes in `allowed`; logs an error naming `function` if not */
bool allowedIn(ModelInstance *comp, const char *function, int allowed);

ModelInstance *createInstance(const char *instanceName, FMIVersion version, void *environment,
                              void *logger, LogAdapter adapter, bool loggingOn);
void freeInstance(ModelInstance *comp);

/* Integrate from comp->time to tEnd with RK4 at the model's fixed step; the last substep is
 * shortened so the result lands exactly on tEnd. */
Status doFixedSteps(ModelInstance *comp, double tEnd);

/* Serialized FMU state: a fixed header followed by time, mode and ModelData. */
size_t serializedStateSize(void);
void   serializeState(const ModelInstance *snapshot, unsigned char *buffer);
Status deserializeState(ModelInstance *comp, const unsigned char *buffer, size_t size,
                        ModelInstance *target);

/* Called after a batch of sets with the ModelData from before the batch and the status of the
 * sets. Outside instantiation / initialization (where the check waits for the exit of
 * initialization mode) the parameters and inputs are re-checked; on any Error the old ModelData is
 * restored, so that a rejected value never reaches the model. */
Status checkAfterSet(ModelInstance *comp, const ModelData *before, Status status);

/* ---- provided by models/<Model>/model.c ----------------------------------------------------- */

void   setStartValues(ModelInstance *comp);
/* Check every parameter and input, log the first offending one by name, return Error if any. */
Status checkParameters(ModelInstance *comp);
/* Copy the initial-state parameters into the continuous states (exit of initialization). */
void   applyInitialState(ModelInstance *comp);
/* Recompute the outputs from states, inputs and parameters. */
void   calculateValues(ModelInstance *comp);

Status getFloat64(ModelInstance *comp, ValueReference vr, double *value);
Status setFloat64(ModelInstance *comp, ValueReference vr, double value);
Status getBoolean(ModelInstance *comp, ValueReference vr, bool *value);
Status setBoolean(ModelInstance *comp, ValueReference vr, bool value);

/* Continuous states for the fixed-step solver (N_STATES from config.h). */
void   getContinuousStates(const ModelInstance *comp, double x[]);
void   setContinuousStates(ModelInstance *comp, const double x[]);
/* dx/dt at state x with the inputs held in comp (x may differ from the stored state). */
void   getDerivatives(const ModelInstance *comp, const double x[], double dx[]);
/* Enforce state constraints after a completed substep (e.g. a speed that cannot go negative). */
void   projectStates(const ModelInstance *comp, double x[]);
/* The internal fixed solver step [s] (> 0, checked by checkParameters). */
double fixedSolverStep(const ModelInstance *comp);

#if N_EVENT_INDICATORS > 0
/* Model Exchange: the event indicators z[0 .. N_EVENT_INDICATORS-1] at the stored state; a sign
 * change of one of them is a state event (a kink or switch of the right-hand side). */
void   getEventIndicators(const ModelInstance *comp, double z[]);
#endif

#ifdef __cplusplus
}
#endif

#endif /* GCMPC_FMU_MODEL_H */
