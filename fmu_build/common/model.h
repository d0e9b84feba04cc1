/*
 * model.h - the interface between the shared C core (core.c, and the FMI glue
 * fmi2Functions.c / fmi3Functions.c over it) and one model (models/<Model>/: config.h, model.c,
 * the generated variables.c).
 *
 * The core knows nothing about the physics: it owns the instance life cycle, the mode machine,
 * logging, get/set through the model's variable table (variables.c, generated from
 * variables.toml), the range checks of inputs and parameters (the same table), start values,
 * FMU-state copies, the continuous-state copy, the fixed-step RK4 co-simulation loop and the
 * Model Exchange helpers. A model supplies ModelData (config.h, with the continuous states in
 * `double x[N_STATES]`), its variable table and the functions declared at the end of this file.
 * Defaults the core provides unless config.h says otherwise (as #defines):
 *   FIXED_SOLVER_STEP(comp)  the co-simulation RK4 step [s], default (comp)->data.h_int
 *   HAS_PROJECT_STATES       the model provides projectStates (default: no projection)
 *   N_EVENT_INDICATORS       Model Exchange event indicators (default 0; the model then provides
 *                            getEventIndicators)
 * Which FMI version, interface and instantiation token the sources build is in variant.h,
 * which fmu_build writes into each FMU's sources/.
 *
 * Plain C99, no globals except the constant variable table. Every symbol declared here is
 * hidden: a shared library exports the FMI functions only (the FMI headers declare those with
 * default visibility), so two FMUs loaded into one process with RTLD_GLOBAL never bind to each
 * other's internals.
 */
#ifndef GCMPC_FMU_MODEL_H
#define GCMPC_FMU_MODEL_H

#include <stdbool.h>
#include <stddef.h>

#include "variant.h"

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

typedef unsigned int ValueReference;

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

#ifndef N_EVENT_INDICATORS
#define N_EVENT_INDICATORS 0
#endif
#ifndef FIXED_SOLVER_STEP
#define FIXED_SOLVER_STEP(comp) ((comp)->data.h_int)
#endif

/* Value references the core answers itself: time, and in Model Exchange der(x_i), the states
 * that are no model variable and (FMI 3) the event indicators. */
#define VR_TIME 0u
#define DER_VR_BASE 1000u
#define STATE_VR_BASE 2000u
#define EVENT_VR_BASE 3000u

typedef enum { FMIVersion2 = 2, FMIVersion3 = 3 } FMIVersion;

typedef struct ModelInstance ModelInstance;

/* Adapter from the generic logger to the FMI-version specific callback (set by the glue). */
typedef void (*LogAdapter)(ModelInstance *comp, Status status, const char *category,
                           const char *message);

struct ModelInstance {
    /* owned by the core and the glue */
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

/* ---- the variable table (variables.c, generated from variables.toml) ------------------------ */

typedef enum { Float64Var, BooleanVar } VariableType;
typedef enum { InputVar, OutputVar, TunableParameter, FixedParameter } VariableKind;

typedef struct {
    ValueReference vr;
    VariableType   type;
    VariableKind   kind;
    size_t         offset;  /* offsetof(ModelData, <field>): a double or a bool */
    double         start;   /* inputs and parameters (a Boolean's as 0 / 1) */
    double         min;     /* enforced closed range of inputs and parameters, the same */
    double         max;     /* numbers the description declares as min / max */
    const char    *name;
    const char    *unit;
    const char    *range;   /* as documented, e.g. "(0, 1]" */
} VariableInfo;

extern const VariableInfo modelVariables[];  /* sorted by value reference */
extern const size_t nModelVariables;

/* ---- provided by common/core.c ------------------------------------------------------------ */

/* printf-style logging through the FMI callback. Errors and warnings are always passed on,
 * other categories only when debug logging is on. */
void modelLog(ModelInstance *comp, Status status, const char *category, const char *fmt, ...);
#define logError(comp, ...) modelLog((comp), Error, "logStatusError", __VA_ARGS__)

/* true when comp is in one of the modes in `allowed`; logs an error naming `function` if not */
bool allowedIn(ModelInstance *comp, const char *function, int allowed);

ModelInstance *createInstance(const char *instanceName, FMIVersion version, void *environment,
                              void *logger, LogAdapter adapter, bool loggingOn);
void freeInstance(ModelInstance *comp);
/* Start values of every input and parameter from the table, then the initial state. */
void setStartValues(ModelInstance *comp);
/* Check every input and parameter against its range; log each offending one by name. */
Status checkParameters(ModelInstance *comp);
/* The initial state during instantiation / initialization, fresh outputs. */
void refreshValues(ModelInstance *comp);

/* get / set by value reference through the table (and the core's own references) */
Status getFloat64(ModelInstance *comp, ValueReference vr, double *value);
Status setFloat64(ModelInstance *comp, ValueReference vr, double value);
Status getBoolean(ModelInstance *comp, ValueReference vr, bool *value);
Status setBoolean(ModelInstance *comp, ValueReference vr, bool value);

/* Called after a batch of sets with the ModelData from before the batch and the status of the
 * sets. Outside instantiation / initialization (where the check waits for the exit of
 * initialization mode) the parameters and inputs are re-checked; on any Error the old ModelData is
 * restored, so that a rejected value never reaches the model. */
Status checkAfterSet(ModelInstance *comp, const ModelData *before, Status status);

/* Continuous states x[0 .. N_STATES-1] (ModelData.x). */
void getContinuousStates(const ModelInstance *comp, double x[]);
void setContinuousStates(ModelInstance *comp, const double x[]);

/* Integrate from comp->time to tEnd with RK4 at FIXED_SOLVER_STEP; the last substep is
 * shortened so the result lands exactly on tEnd. Error (logged) when tEnd == comp->time (no
 * progress), when the step needs more than MAX_SUBSTEPS (core.c: 1e6) substeps, or when a state
 * or an output is non-finite after it. */
Status doFixedSteps(ModelInstance *comp, double tEnd);

/* Serialized FMU state: a fixed header followed by time, mode and ModelData. */
size_t serializedStateSize(void);
void   serializeState(const ModelInstance *snapshot, unsigned char *buffer);
Status deserializeState(ModelInstance *comp, const unsigned char *buffer, size_t size,
                        ModelInstance *target);
/* FMU-state copies (heap copies of the instance) for both FMI versions. */
ModelInstance *copyState(ModelInstance *comp, ModelInstance *reuse);
void restoreState(ModelInstance *comp, const ModelInstance *saved);

/* Model Exchange: the initial state during initialization, the integrated one afterwards. */
void currentStates(ModelInstance *comp);
/* Model Exchange event handling: true when projectStates would change the stored state
 * (completedIntegratorStep: a step event is due); meApplyProjection applies it in event mode. */
bool meStepEventDue(ModelInstance *comp);
bool meApplyProjection(ModelInstance *comp);
/* false and an error when a continuous state is non-finite */
bool statesFinite(ModelInstance *comp, const char *function);
/* false and an error naming each one when a Real output (computed now if stale) is non-finite */
bool outputsFinite(ModelInstance *comp, const char *function);
/* false and an error when one of x[0 .. N_STATES-1] (states handed in by a master) is
 * non-finite */
bool statesArgFinite(ModelInstance *comp, const char *function, const double x[]);

/* ---- provided by the model (models/<Model>/model.c, or a shared source of common/) ---------- */

/* Copy the initial-state parameters into the continuous states (exit of initialization). */
void   applyInitialState(ModelInstance *comp);
/* Recompute the outputs from states, inputs and parameters. */
void   calculateValues(ModelInstance *comp);
/* dx/dt at state x with the inputs held in comp (x may differ from the stored state). */
void   getDerivatives(const ModelInstance *comp, const double x[], double dx[]);
/* Enforce state constraints after a completed substep (e.g. a speed that cannot go negative);
 * the core's default (without HAS_PROJECT_STATES) changes nothing. */
void   projectStates(const ModelInstance *comp, double x[]);
#if N_EVENT_INDICATORS > 0
/* Model Exchange: the event indicators z[0 .. N_EVENT_INDICATORS-1] at the stored state; a sign
 * change of one of them is a state event (a kink or switch of the right-hand side). */
void   getEventIndicators(const ModelInstance *comp, double z[]);
#endif

#ifdef __cplusplus
}
#endif

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif /* GCMPC_FMU_MODEL_H */
