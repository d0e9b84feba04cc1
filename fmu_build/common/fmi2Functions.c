/*
 * fmi2Functions.c - FMI 2.0 interface over the shared core (model.h, core.c).
 *
 * Co-simulation always (doStep integrates with the fixed-step RK4 of core.c). With
 * MODEL_EXCHANGE defined (variant.h of a Model Exchange FMU) the same file also provides Model
 * Exchange: the importer integrates the continuous states (getDerivatives,
 * set/getContinuousStates), watches the model's event indicators, and completedIntegratorStep
 * reports a step event when the model's projectStates would change the state (a speed that
 * went below zero); the event is applied in fmi2NewDiscreteStates
 * (valuesOfContinuousStatesChanged). There are no time events. Without MODEL_EXCHANGE the Model
 * Exchange entry points exist but report an error. Only the FMI functions are exported.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"

#define COMP ((ModelInstance *)c)

/* modes in which the model runs: co-simulation step mode, Model Exchange event / CT mode */
#define RUN_MODES (StepMode | EventMode | ContinuousTimeMode)
#define ANY_MODE (Instantiated | InitializationMode | RUN_MODES | Terminated | ErrorState)

static void fmi2LogAdapter(ModelInstance *comp, Status status, const char *category,
                           const char *message) {
    const fmi2CallbackFunctions *cb = (const fmi2CallbackFunctions *)comp->logger;
    if (cb && cb->logger) {
        /* The message is passed as the format: importers such as fmpy do not read the
         * variadic arguments. Our messages never contain '%' (see modelLog). */
        cb->logger(cb->componentEnvironment, comp->instanceName, (fmi2Status)status, category,
                   message);
    }
}

static fmi2Status notSupported(fmi2Component c, const char *function) {
    if (c) logError(COMP, "%s is not supported by this co-simulation FMU", function);
    return fmi2Error;
}

#define ENSURE(c, function, allowed)            \
    if (!(c)) return fmi2Error;                  \
    if (!allowedIn(COMP, function, (allowed))) return fmi2Error

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    (void)nCategories;
    (void)categories;
    if (!c) return fmi2Error;
    COMP->loggingOn = loggingOn ? true : false;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    ModelInstance *comp;
    fmi2CallbackFunctions *stored;
    (void)fmuResourceLocation;
    (void)visible;
    if (!functions || !functions->logger) return NULL;
    /* FMI 2 only promises the pointer to the callbacks, so keep a copy with the instance */
    stored = (fmi2CallbackFunctions *)malloc(sizeof(fmi2CallbackFunctions));
    if (!stored) return NULL;
    *stored = *functions;
    comp = createInstance(instanceName, FMIVersion2, functions->componentEnvironment, stored,
                          fmi2LogAdapter, loggingOn ? true : false);
    if (!comp) {
        free(stored);
        return NULL;
    }
#ifdef MODEL_EXCHANGE
    comp->isModelExchange = (fmuType == fmi2ModelExchange);
#else
    if (fmuType != fmi2CoSimulation) {
        logError(comp, "fmi2Instantiate: %s supports co-simulation only", MODEL_NAME);
        freeInstance(comp);
        free(stored);
        return NULL;
    }
#endif
    if (!fmuGUID || strcmp(fmuGUID, INSTANTIATION_TOKEN) != 0) {
        logError(comp, "fmi2Instantiate: wrong GUID %s, expected %s", fmuGUID ? fmuGUID : "(null)",
                 INSTANTIATION_TOKEN);
        freeInstance(comp);
        free(stored);
        return NULL;
    }
    return comp;
}

void fmi2FreeInstance(fmi2Component c) {
    void *stored;
    if (!c) return;
    stored = COMP->logger;
    freeInstance(COMP);
    free(stored);
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    ENSURE(c, "fmi2SetupExperiment", Instantiated);
    COMP->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENSURE(c, "fmi2EnterInitializationMode", Instantiated);
    COMP->state = InitializationMode;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENSURE(c, "fmi2ExitInitializationMode", InitializationMode);
    if (checkParameters(COMP) != OK) {
        COMP->state = ErrorState;
        return fmi2Error;
    }
    applyInitialState(COMP);
    calculateValues(COMP);
    if (!outputsFinite(COMP, "fmi2ExitInitializationMode")) {
        COMP->state = ErrorState;
        return fmi2Error;
    }
    COMP->state = COMP->isModelExchange ? EventMode : StepMode;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENSURE(c, "fmi2Terminate", RUN_MODES | ErrorState);
    COMP->state = Terminated;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    if (!c) return fmi2Error;
    COMP->state = Instantiated;
    COMP->time = 0.0;
    setStartValues(COMP);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    size_t i;
    ENSURE(c, "fmi2GetReal", ANY_MODE);
    if (nvr > 0 && (!vr || !value)) return fmi2Error;
    refreshValues(COMP);  /* outputs are computed lazily; during initialization from the
                           * initial-state parameters */
    for (i = 0; i < nvr; i++) {
        if (getFloat64(COMP, vr[i], &value[i]) != OK) return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return notSupported(c, "fmi2GetInteger (the model has no Integer variables)");
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    size_t i;
    ENSURE(c, "fmi2GetBoolean", ANY_MODE);
    if (nvr > 0 && (!vr || !value)) return fmi2Error;
    for (i = 0; i < nvr; i++) {
        bool b;
        if (getBoolean(COMP, vr[i], &b) != OK) return fmi2Error;
        value[i] = b ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return notSupported(c, "fmi2GetString (the model has no String variables)");
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    ModelData before;
    Status status = OK;
    size_t i;
    ENSURE(c, "fmi2SetReal", Instantiated | InitializationMode | RUN_MODES);
    if (nvr > 0 && (!vr || !value)) return fmi2Error;
    before = COMP->data;
    for (i = 0; i < nvr && status == OK; i++) status = setFloat64(COMP, vr[i], value[i]);
    return (fmi2Status)checkAfterSet(COMP, &before, status);
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return notSupported(c, "fmi2SetInteger (the model has no Integer variables)");
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    ModelData before;
    Status status = OK;
    size_t i;
    ENSURE(c, "fmi2SetBoolean", Instantiated | InitializationMode | RUN_MODES);
    if (nvr > 0 && (!vr || !value)) return fmi2Error;
    before = COMP->data;
    for (i = 0; i < nvr && status == OK; i++) status = setBoolean(COMP, vr[i], value[i] != fmi2False);
    return (fmi2Status)checkAfterSet(COMP, &before, status);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    (void)vr;
    (void)value;
    if (nvr == 0) return fmi2OK;
    return notSupported(c, "fmi2SetString (the model has no String variables)");
}

/* ---- FMU state: a heap copy of the instance ---------------------------------------------- */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ModelInstance *copy;
    ENSURE(c, "fmi2GetFMUstate", ANY_MODE);
    if (!FMUstate) return fmi2Error;
    copy = copyState(COMP, (ModelInstance *)*FMUstate);
    if (!copy) return fmi2Error;
    *FMUstate = copy;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ENSURE(c, "fmi2SetFMUstate", ANY_MODE);
    if (!FMUstate) return fmi2Error;
    restoreState(COMP, (const ModelInstance *)FMUstate);
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)c;
    if (!FMUstate) return fmi2Error;
    free(*FMUstate);
    *FMUstate = NULL;
    return fmi2OK;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    if (!c || !size) return fmi2Error;
    *size = serializedStateSize();
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size) {
    if (!c || !FMUstate || !serializedState) return fmi2Error;
    if (size < serializedStateSize()) {
        logError(COMP, "fmi2SerializeFMUstate: buffer of %u bytes, %u needed", (unsigned)size,
                 (unsigned)serializedStateSize());
        return fmi2Error;
    }
    serializeState((const ModelInstance *)FMUstate, (unsigned char *)serializedState);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    ModelInstance *target;
    if (!c || !FMUstate) return fmi2Error;
    target = copyState(COMP, (ModelInstance *)*FMUstate);
    if (!target) return fmi2Error;
    if (deserializeState(COMP, (const unsigned char *)serializedState, size, target) != OK) {
        if (!*FMUstate) free(target);
        return fmi2Error;
    }
    *FMUstate = target;
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    return notSupported(c, "fmi2GetDirectionalDerivative");
}

/* ---- Model Exchange ---------------------------------------------------------------------- */

#ifdef MODEL_EXCHANGE

#define ME_QUERY_MODES (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | \
                        Terminated | ErrorState)

static bool sizeIs(ModelInstance *comp, const char *function, size_t n, size_t expected) {
    if (n == expected) return true;
    logError(comp, "%s: size %u, the model has %u", function, (unsigned)n, (unsigned)expected);
    return false;
}

fmi2Status fmi2EnterEventMode(fmi2Component c) {
    ENSURE(c, "fmi2EnterEventMode", EventMode | ContinuousTimeMode);
    COMP->state = EventMode;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    bool changed;
    ENSURE(c, "fmi2NewDiscreteStates", EventMode);
    if (!eventInfo) return fmi2Error;
    changed = meApplyProjection(COMP);
    eventInfo->newDiscreteStatesNeeded = fmi2False;
    eventInfo->terminateSimulation = fmi2False;
    eventInfo->nominalsOfContinuousStatesChanged = fmi2False;
    eventInfo->valuesOfContinuousStatesChanged = changed ? fmi2True : fmi2False;
    eventInfo->nextEventTimeDefined = fmi2False;  /* the models have no time events */
    eventInfo->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    ENSURE(c, "fmi2EnterContinuousTimeMode", EventMode);
    COMP->state = ContinuousTimeMode;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENSURE(c, "fmi2CompletedIntegratorStep", ContinuousTimeMode);
    if (!enterEventMode || !terminateSimulation) return fmi2Error;
    if (!statesFinite(COMP, "fmi2CompletedIntegratorStep")) {
        COMP->state = ErrorState;
        return fmi2Error;
    }
    *enterEventMode = meStepEventDue(COMP) ? fmi2True : fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    ENSURE(c, "fmi2SetTime", InitializationMode | EventMode | ContinuousTimeMode);
    COMP->time = time;
    COMP->isDirtyValues = true;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    ENSURE(c, "fmi2SetContinuousStates", EventMode | ContinuousTimeMode);
    if (!sizeIs(COMP, "fmi2SetContinuousStates", nx, N_STATES) || !x) return fmi2Error;
    if (!statesArgFinite(COMP, "fmi2SetContinuousStates", x)) return fmi2Error;
    setContinuousStates(COMP, x);
    COMP->isDirtyValues = true;
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    ENSURE(c, "fmi2GetDerivatives", ME_QUERY_MODES);
    if (!sizeIs(COMP, "fmi2GetDerivatives", nx, N_STATES) || !derivatives) return fmi2Error;
    currentStates(COMP);
    getDerivatives(COMP, COMP->data.x, derivatives);
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    ENSURE(c, "fmi2GetEventIndicators", ME_QUERY_MODES);
    if (!sizeIs(COMP, "fmi2GetEventIndicators", ni, N_EVENT_INDICATORS)) return fmi2Error;
#if N_EVENT_INDICATORS > 0
    if (!eventIndicators) return fmi2Error;
    currentStates(COMP);
    getEventIndicators(COMP, eventIndicators);
#else
    (void)eventIndicators;
#endif
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    ENSURE(c, "fmi2GetContinuousStates", ME_QUERY_MODES);
    if (!sizeIs(COMP, "fmi2GetContinuousStates", nx, N_STATES) || !x) return fmi2Error;
    currentStates(COMP);
    getContinuousStates(COMP, x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    size_t i;
    ENSURE(c, "fmi2GetNominalsOfContinuousStates", ME_QUERY_MODES);
    if (!sizeIs(COMP, "fmi2GetNominalsOfContinuousStates", nx, N_STATES) || !x_nominal) {
        return fmi2Error;
    }
    for (i = 0; i < nx; i++) x_nominal[i] = 1.0;
    return fmi2OK;
}

#else /* co-simulation only */

fmi2Status fmi2EnterEventMode(fmi2Component c) { return notSupported(c, "fmi2EnterEventMode"); }

fmi2Status fmi2NewDiscreteStates(fmi2Component c, fmi2EventInfo *eventInfo) {
    (void)eventInfo;
    return notSupported(c, "fmi2NewDiscreteStates");
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component c) {
    return notSupported(c, "fmi2EnterContinuousTimeMode");
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component c, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    (void)enterEventMode;
    (void)terminateSimulation;
    return notSupported(c, "fmi2CompletedIntegratorStep");
}

fmi2Status fmi2SetTime(fmi2Component c, fmi2Real time) {
    (void)time;
    return notSupported(c, "fmi2SetTime");
}

fmi2Status fmi2SetContinuousStates(fmi2Component c, const fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return notSupported(c, "fmi2SetContinuousStates");
}

fmi2Status fmi2GetDerivatives(fmi2Component c, fmi2Real derivatives[], size_t nx) {
    (void)derivatives;
    (void)nx;
    return notSupported(c, "fmi2GetDerivatives");
}

fmi2Status fmi2GetEventIndicators(fmi2Component c, fmi2Real eventIndicators[], size_t ni) {
    (void)eventIndicators;
    (void)ni;
    return notSupported(c, "fmi2GetEventIndicators");
}

fmi2Status fmi2GetContinuousStates(fmi2Component c, fmi2Real x[], size_t nx) {
    (void)x;
    (void)nx;
    return notSupported(c, "fmi2GetContinuousStates");
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component c, fmi2Real x_nominal[], size_t nx) {
    (void)x_nominal;
    (void)nx;
    return notSupported(c, "fmi2GetNominalsOfContinuousStates");
}

#endif /* MODEL_EXCHANGE */

/* ---- Co-Simulation ------------------------------------------------------------------------- */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return notSupported(c, "fmi2SetRealInputDerivatives (canInterpolateInputs is false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return notSupported(c, "fmi2GetRealOutputDerivatives (maxOutputDerivativeOrder is 0)");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Status status;
    (void)noSetFMUStatePriorToCurrentPoint;
    ENSURE(c, "fmi2DoStep", StepMode);
    if (!(communicationStepSize > 0.0)) {
        logError(COMP, "fmi2DoStep: communication step size %g s must be > 0",
                 communicationStepSize);
        return fmi2Error;
    }
    COMP->time = currentCommunicationPoint;
    status = doFixedSteps(COMP, currentCommunicationPoint + communicationStepSize);
    if (status >= Error) COMP->state = ErrorState;
    return (fmi2Status)status;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return notSupported(c, "fmi2CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s;
    (void)value;
    return notSupported(c, "fmi2GetStatus (doStep never returns fmi2Pending)");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    if (!c || !value) return fmi2Error;
    if (s == fmi2LastSuccessfulTime) {
        *value = COMP->time;
        return fmi2OK;
    }
    return notSupported(c, "fmi2GetRealStatus for this status kind");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    return notSupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    if (!c || !value) return fmi2Error;
    if (s == fmi2Terminated) {
        *value = fmi2False;
        return fmi2OK;
    }
    return notSupported(c, "fmi2GetBooleanStatus for this status kind");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    return notSupported(c, "fmi2GetStringStatus");
}
