/*
 * fmi3Functions.c - FMI 3.0 interface over the shared core (model.h, core.c): co-simulation
 * (doStep with the core's fixed-step RK4) and, with MODEL_EXCHANGE defined (variant.h of a
 * Model Exchange FMU), Model Exchange: the importer integrates the continuous states, watches
 * the event indicators, completedIntegratorStep reports a step event when projectStates would
 * change the state, fmi3UpdateDiscreteStates applies it. Every FMI 3.0 function is defined
 * (importers resolve them all); the ones outside the FMU's interface and its Float64 / Boolean
 * variables report an error naming the function. The plain fmi3 names are exported (no
 * FMI3_FUNCTION_PREFIX), nothing else.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "model.h"

#define COMP ((ModelInstance *)instance)

static void fmi3LogAdapter(ModelInstance *comp, Status status, const char *category,
                           const char *message) {
    fmi3LogMessageCallback cb;
    memcpy(&cb, &comp->logger, sizeof(cb));  /* object pointer -> function pointer, portably */
    if (cb) cb((fmi3InstanceEnvironment)comp->environment, (fmi3Status)status, category, message);
}

static fmi3Status notSupported(fmi3Instance instance, const char *function) {
    if (instance) logError(COMP, "%s is not supported by this FMU", function);
    return fmi3Error;
}

#define ENSURE(function, allowed)                   \
    if (!instance) return fmi3Error;                \
    if (!allowedIn(COMP, function, (allowed))) return fmi3Error

/* modes in which the model runs: co-simulation step mode, Model Exchange event / CT mode */
#define RUN_MODES (StepMode | EventMode | ContinuousTimeMode)
#define ANY_MODE (Instantiated | InitializationMode | RUN_MODES | Terminated | ErrorState)
#define SET_MODES (Instantiated | InitializationMode | RUN_MODES)

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    (void)nCategories;
    (void)categories;
    if (!instance) return fmi3Error;
    COMP->loggingOn = loggingOn ? true : false;
    return fmi3OK;
}

/* A new instance if the token is this FMU's; NULL (and the reason logged) otherwise. */
static ModelInstance *instantiate(const char *function, fmi3String instanceName,
                                  fmi3String instantiationToken, fmi3Boolean loggingOn,
                                  fmi3InstanceEnvironment instanceEnvironment,
                                  fmi3LogMessageCallback logMessage) {
    ModelInstance *comp;
    void *logger = NULL;
    memcpy(&logger, &logMessage, sizeof(logMessage));
    comp = createInstance(instanceName, FMIVersion3, instanceEnvironment, logger, fmi3LogAdapter,
                          loggingOn ? true : false);
    if (!comp) return NULL;
    if (!instantiationToken || strcmp(instantiationToken, INSTANTIATION_TOKEN) != 0) {
        logError(comp, "%s: wrong instantiationToken %s, expected %s", function,
                 instantiationToken ? instantiationToken : "(null)", INSTANTIATION_TOKEN);
        freeInstance(comp);
        return NULL;
    }
    return comp;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
#ifdef MODEL_EXCHANGE
    ModelInstance *comp;
    (void)resourcePath;
    (void)visible;
    comp = instantiate("fmi3InstantiateModelExchange", instanceName, instantiationToken,
                       loggingOn, instanceEnvironment, logMessage);
    if (comp) comp->isModelExchange = true;
    return comp;
#else
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    if (logMessage) {
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   MODEL_NAME " (this build) supports co-simulation only");
    }
    return NULL;
#endif
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    ModelInstance *comp;
    (void)resourcePath;
    (void)visible;
    (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    comp = instantiate("fmi3InstantiateCoSimulation", instanceName, instantiationToken, loggingOn,
                       instanceEnvironment, logMessage);
    if (!comp) return NULL;
    if (eventModeUsed) {
        logError(comp, "fmi3InstantiateCoSimulation: event mode is not supported "
                 "(hasEventMode is false)");
        freeInstance(comp);
        return NULL;
    }
    return comp;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName;
    (void)instantiationToken;
    (void)resourcePath;
    (void)visible;
    (void)loggingOn;
    (void)clockUpdate;
    (void)lockPreemption;
    (void)unlockPreemption;
    if (logMessage) {
        logMessage(instanceEnvironment, fmi3Error, "logStatusError",
                   MODEL_NAME " does not support scheduled execution");
    }
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { freeInstance(COMP); }

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    (void)stopTimeDefined;
    (void)stopTime;
    ENSURE("fmi3EnterInitializationMode", Instantiated);
    COMP->time = startTime;
    COMP->state = InitializationMode;
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ENSURE("fmi3ExitInitializationMode", InitializationMode);
    if (checkParameters(COMP) != OK) {
        COMP->state = ErrorState;
        return fmi3Error;
    }
    applyInitialState(COMP);
    calculateValues(COMP);
    if (!outputsFinite(COMP, "fmi3ExitInitializationMode")) {
        COMP->state = ErrorState;
        return fmi3Error;
    }
    COMP->state = COMP->isModelExchange ? EventMode : StepMode;
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
#ifdef MODEL_EXCHANGE
    ENSURE("fmi3EnterEventMode", EventMode | ContinuousTimeMode);
    if (!COMP->isModelExchange) return notSupported(instance, "fmi3EnterEventMode");
    COMP->state = EventMode;
    return fmi3OK;
#else
    return notSupported(instance, "fmi3EnterEventMode");
#endif
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ENSURE("fmi3Terminate", RUN_MODES | ErrorState);
    COMP->state = Terminated;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    if (!instance) return fmi3Error;
    COMP->state = Instantiated;
    COMP->time = 0.0;
    setStartValues(COMP);
    return fmi3OK;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Float64 values[], size_t nValues) {
    size_t i;
    ENSURE("fmi3GetFloat64", ANY_MODE);
    if (nValues != nValueReferences) {
        logError(COMP, "fmi3GetFloat64: nValues (%u) != nValueReferences (%u): all variables "
                 "are scalars", (unsigned)nValues, (unsigned)nValueReferences);
        return fmi3Error;
    }
    if (nValueReferences > 0 && (!valueReferences || !values)) return fmi3Error;
    refreshValues(COMP);
    for (i = 0; i < nValueReferences; i++) {
        if (getFloat64(COMP, valueReferences[i], &values[i]) != OK) return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Float64 values[], size_t nValues) {
    ModelData before;
    Status status = OK;
    size_t i;
    ENSURE("fmi3SetFloat64", SET_MODES);
    if (nValues != nValueReferences) {
        logError(COMP, "fmi3SetFloat64: nValues (%u) != nValueReferences (%u): all variables "
                 "are scalars", (unsigned)nValues, (unsigned)nValueReferences);
        return fmi3Error;
    }
    if (nValueReferences > 0 && (!valueReferences || !values)) return fmi3Error;
    before = COMP->data;
    for (i = 0; i < nValueReferences && status == OK; i++) {
        status = setFloat64(COMP, valueReferences[i], values[i]);
    }
    return (fmi3Status)checkAfterSet(COMP, &before, status);
}

fmi3Status fmi3GetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, fmi3Boolean values[], size_t nValues) {
    size_t i;
    ENSURE("fmi3GetBoolean", ANY_MODE);
    if (nValues != nValueReferences) return fmi3Error;
    if (nValueReferences > 0 && (!valueReferences || !values)) return fmi3Error;
    for (i = 0; i < nValueReferences; i++) {
        bool b;
        if (getBoolean(COMP, valueReferences[i], &b) != OK) return fmi3Error;
        values[i] = b ? fmi3True : fmi3False;
    }
    return fmi3OK;
}

fmi3Status fmi3SetBoolean(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                          size_t nValueReferences, const fmi3Boolean values[], size_t nValues) {
    ModelData before;
    Status status = OK;
    size_t i;
    ENSURE("fmi3SetBoolean", SET_MODES);
    if (nValues != nValueReferences) return fmi3Error;
    if (nValueReferences > 0 && (!valueReferences || !values)) return fmi3Error;
    before = COMP->data;
    for (i = 0; i < nValueReferences && status == OK; i++) {
        status = setBoolean(COMP, valueReferences[i], values[i] ? true : false);
    }
    return (fmi3Status)checkAfterSet(COMP, &before, status);
}

/* Types the model does not use: an empty request is fine, anything else is an error. */
#define NO_VARIABLES_GET(Name, T)                                                              \
    fmi3Status fmi3Get##Name(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, T values[], size_t nValues) {            \
        (void)valueReferences;                                                                 \
        (void)values;                                                                          \
        (void)nValues;                                                                         \
        if (nValueReferences == 0) return fmi3OK;                                              \
        return notSupported(instance, "fmi3Get" #Name " (the model has no such variables)");   \
    }
#define NO_VARIABLES_SET(Name, T)                                                              \
    fmi3Status fmi3Set##Name(fmi3Instance instance, const fmi3ValueReference valueReferences[], \
                             size_t nValueReferences, const T values[], size_t nValues) {      \
        (void)valueReferences;                                                                 \
        (void)values;                                                                          \
        (void)nValues;                                                                         \
        if (nValueReferences == 0) return fmi3OK;                                              \
        return notSupported(instance, "fmi3Set" #Name " (the model has no such variables)");   \
    }

NO_VARIABLES_GET(Float32, fmi3Float32)
NO_VARIABLES_GET(Int8, fmi3Int8)
NO_VARIABLES_GET(UInt8, fmi3UInt8)
NO_VARIABLES_GET(Int16, fmi3Int16)
NO_VARIABLES_GET(UInt16, fmi3UInt16)
NO_VARIABLES_GET(Int32, fmi3Int32)
NO_VARIABLES_GET(UInt32, fmi3UInt32)
NO_VARIABLES_GET(Int64, fmi3Int64)
NO_VARIABLES_GET(UInt64, fmi3UInt64)
NO_VARIABLES_GET(String, fmi3String)
NO_VARIABLES_SET(Float32, fmi3Float32)
NO_VARIABLES_SET(Int8, fmi3Int8)
NO_VARIABLES_SET(UInt8, fmi3UInt8)
NO_VARIABLES_SET(Int16, fmi3Int16)
NO_VARIABLES_SET(UInt16, fmi3UInt16)
NO_VARIABLES_SET(Int32, fmi3Int32)
NO_VARIABLES_SET(UInt32, fmi3UInt32)
NO_VARIABLES_SET(Int64, fmi3Int64)
NO_VARIABLES_SET(UInt64, fmi3UInt64)
NO_VARIABLES_SET(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, size_t valueSizes[], fmi3Binary values[],
                         size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    if (nValueReferences == 0) return fmi3OK;
    return notSupported(instance, "fmi3GetBinary (the model has no Binary variables)");
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                         size_t nValueReferences, const size_t valueSizes[],
                         const fmi3Binary values[], size_t nValues) {
    (void)valueReferences;
    (void)valueSizes;
    (void)values;
    (void)nValues;
    if (nValueReferences == 0) return fmi3OK;
    return notSupported(instance, "fmi3SetBinary (the model has no Binary variables)");
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, fmi3Clock values[]) {
    (void)valueReferences;
    (void)values;
    if (nValueReferences == 0) return fmi3OK;
    return notSupported(instance, "fmi3GetClock");
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                        size_t nValueReferences, const fmi3Clock values[]) {
    (void)valueReferences;
    (void)values;
    if (nValueReferences == 0) return fmi3OK;
    return notSupported(instance, "fmi3SetClock");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference;
    (void)nDependencies;
    return notSupported(instance, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent;
    (void)elementIndicesOfDependent;
    (void)independents;
    (void)elementIndicesOfIndependents;
    (void)dependencyKinds;
    (void)nDependencies;
    return notSupported(instance, "fmi3GetVariableDependencies");
}

/* ---- FMU state ------------------------------------------------------------------------------ */

fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ModelInstance *copy;
    ENSURE("fmi3GetFMUState", ANY_MODE);
    if (!FMUState) return fmi3Error;
    copy = copyState(COMP, (ModelInstance *)*FMUState);
    if (!copy) return fmi3Error;
    *FMUState = copy;
    return fmi3OK;
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    ENSURE("fmi3SetFMUState", ANY_MODE);
    if (!FMUState) return fmi3Error;
    restoreState(COMP, (const ModelInstance *)FMUState);
    return fmi3OK;
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    (void)instance;
    if (!FMUState) return fmi3Error;
    free(*FMUState);
    *FMUState = NULL;
    return fmi3OK;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState, size_t *size) {
    (void)FMUState;
    if (!instance || !size) return fmi3Error;
    *size = serializedStateSize();
    return fmi3OK;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    if (!instance || !FMUState || !serializedState) return fmi3Error;
    if (size < serializedStateSize()) {
        logError(COMP, "fmi3SerializeFMUState: buffer of %u bytes, %u needed", (unsigned)size,
                 (unsigned)serializedStateSize());
        return fmi3Error;
    }
    serializeState((const ModelInstance *)FMUState, (unsigned char *)serializedState);
    return fmi3OK;
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    ModelInstance *target;
    if (!instance || !FMUState) return fmi3Error;
    target = copyState(COMP, (ModelInstance *)*FMUState);
    if (!target) return fmi3Error;
    if (deserializeState(COMP, (const unsigned char *)serializedState, size, target) != OK) {
        if (!*FMUState) free(target);
        return fmi3Error;
    }
    *FMUState = target;
    return fmi3OK;
}

/* ---- not provided --------------------------------------------------------------------------- */

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns;
    (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    return notSupported(instance, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns;
    (void)seed; (void)nSeed; (void)sensitivity; (void)nSensitivity;
    return notSupported(instance, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    return notSupported(instance, "fmi3EnterConfigurationMode");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    return notSupported(instance, "fmi3ExitConfigurationMode");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals; (void)qualifiers;
    return notSupported(instance, "fmi3GetIntervalDecimal");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3UInt64 counters[],
                                   fmi3UInt64 resolutions[], fmi3IntervalQualifier qualifiers[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    (void)qualifiers;
    return notSupported(instance, "fmi3GetIntervalFraction");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return notSupported(instance, "fmi3GetShiftDecimal");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, fmi3UInt64 counters[],
                                fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return notSupported(instance, "fmi3GetShiftFraction");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                  size_t nValueReferences, const fmi3Float64 intervals[]) {
    (void)valueReferences; (void)nValueReferences; (void)intervals;
    return notSupported(instance, "fmi3SetIntervalDecimal");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return notSupported(instance, "fmi3SetIntervalFraction");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                               size_t nValueReferences, const fmi3Float64 shifts[]) {
    (void)valueReferences; (void)nValueReferences; (void)shifts;
    return notSupported(instance, "fmi3SetShiftDecimal");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                size_t nValueReferences, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)valueReferences; (void)nValueReferences; (void)counters; (void)resolutions;
    return notSupported(instance, "fmi3SetShiftFraction");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    return notSupported(instance, "fmi3EvaluateDiscreteStates");
}

/* ---- Model Exchange ---------------------------------------------------------------------- */

#ifdef MODEL_EXCHANGE

#define ME_QUERY_MODES (Instantiated | InitializationMode | EventMode | ContinuousTimeMode | \
                        Terminated | ErrorState)

/* the instance is a Model Exchange one, in one of the allowed modes */
#define ENSURE_ME(function, allowed)                                        \
    ENSURE(function, (allowed));                                            \
    if (!COMP->isModelExchange) return notSupported(instance, function)

static bool sizeIs(ModelInstance *comp, const char *function, size_t n, size_t expected) {
    if (n == expected) return true;
    logError(comp, "%s: size %u, the model has %u", function, (unsigned)n, (unsigned)expected);
    return false;
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    bool changed;
    ENSURE_ME("fmi3UpdateDiscreteStates", EventMode);
    changed = meApplyProjection(COMP);
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (nominalsOfContinuousStatesChanged) *nominalsOfContinuousStatesChanged = fmi3False;
    if (valuesOfContinuousStatesChanged) {
        *valuesOfContinuousStatesChanged = changed ? fmi3True : fmi3False;
    }
    if (nextEventTimeDefined) *nextEventTimeDefined = fmi3False;  /* no time events */
    if (nextEventTime) *nextEventTime = 0.0;
    return fmi3OK;
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    ENSURE_ME("fmi3EnterContinuousTimeMode", EventMode);
    COMP->state = ContinuousTimeMode;
    return fmi3OK;
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENSURE_ME("fmi3CompletedIntegratorStep", ContinuousTimeMode);
    if (!enterEventMode || !terminateSimulation) return fmi3Error;
    if (!statesFinite(COMP, "fmi3CompletedIntegratorStep")) {
        COMP->state = ErrorState;
        return fmi3Error;
    }
    *enterEventMode = meStepEventDue(COMP) ? fmi3True : fmi3False;
    *terminateSimulation = fmi3False;
    return fmi3OK;
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    ENSURE_ME("fmi3SetTime", EventMode | ContinuousTimeMode);
    COMP->time = time;
    COMP->isDirtyValues = true;
    return fmi3OK;
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    ENSURE_ME("fmi3SetContinuousStates", EventMode | ContinuousTimeMode);
    if (!sizeIs(COMP, "fmi3SetContinuousStates", nContinuousStates, N_STATES) ||
        !continuousStates) {
        return fmi3Error;
    }
    if (!statesArgFinite(COMP, "fmi3SetContinuousStates", continuousStates)) return fmi3Error;
    setContinuousStates(COMP, continuousStates);
    COMP->isDirtyValues = true;
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    ENSURE_ME("fmi3GetContinuousStateDerivatives", ME_QUERY_MODES);
    if (!sizeIs(COMP, "fmi3GetContinuousStateDerivatives", nContinuousStates, N_STATES) ||
        !derivatives) {
        return fmi3Error;
    }
    currentStates(COMP);
    getDerivatives(COMP, COMP->data.x, derivatives);
    return fmi3OK;
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    ENSURE_ME("fmi3GetEventIndicators", ME_QUERY_MODES);
    if (!sizeIs(COMP, "fmi3GetEventIndicators", nEventIndicators, N_EVENT_INDICATORS)) {
        return fmi3Error;
    }
#if N_EVENT_INDICATORS > 0
    if (!eventIndicators) return fmi3Error;
    currentStates(COMP);
    getEventIndicators(COMP, eventIndicators);
#else
    (void)eventIndicators;
#endif
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    ENSURE_ME("fmi3GetContinuousStates", ME_QUERY_MODES);
    if (!sizeIs(COMP, "fmi3GetContinuousStates", nContinuousStates, N_STATES) ||
        !continuousStates) {
        return fmi3Error;
    }
    currentStates(COMP);
    getContinuousStates(COMP, continuousStates);
    return fmi3OK;
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    size_t i;
    ENSURE_ME("fmi3GetNominalsOfContinuousStates", ME_QUERY_MODES);
    if (!sizeIs(COMP, "fmi3GetNominalsOfContinuousStates", nContinuousStates, N_STATES) ||
        !nominals) {
        return fmi3Error;
    }
    for (i = 0; i < nContinuousStates; i++) nominals[i] = 1.0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    if (!instance || !nEventIndicators) return fmi3Error;
    *nEventIndicators = COMP->isModelExchange ? N_EVENT_INDICATORS : 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    if (!instance || !nContinuousStates) return fmi3Error;
    /* co-simulation: internal to the core's solver, none exposed */
    *nContinuousStates = COMP->isModelExchange ? N_STATES : 0;
    return fmi3OK;
}

#else /* co-simulation only */

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged; (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined; (void)nextEventTime;
    return notSupported(instance, "fmi3UpdateDiscreteStates");
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    return notSupported(instance, "fmi3EnterContinuousTimeMode");
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    return notSupported(instance, "fmi3CompletedIntegratorStep");
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    return notSupported(instance, "fmi3SetTime");
}

fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    return notSupported(instance, "fmi3SetContinuousStates");
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    (void)derivatives; (void)nContinuousStates;
    return notSupported(instance, "fmi3GetContinuousStateDerivatives");
}

fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    (void)eventIndicators; (void)nEventIndicators;
    return notSupported(instance, "fmi3GetEventIndicators");
}

fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    (void)continuousStates; (void)nContinuousStates;
    return notSupported(instance, "fmi3GetContinuousStates");
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    (void)nominals; (void)nContinuousStates;
    return notSupported(instance, "fmi3GetNominalsOfContinuousStates");
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    if (!instance || !nEventIndicators) return fmi3Error;
    *nEventIndicators = 0;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    if (!instance || !nContinuousStates) return fmi3Error;
    *nContinuousStates = 0;  /* internal to the co-simulation solver, none exposed */
    return fmi3OK;
}

#endif /* MODEL_EXCHANGE */

/* ---- Co-Simulation ------------------------------------------------------------------------ */

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    return notSupported(instance, "fmi3EnterStepMode (event mode is not used)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3Int32 orders[],
                                    fmi3Float64 values[], size_t nValues) {
    (void)valueReferences; (void)nValueReferences; (void)orders; (void)values; (void)nValues;
    return notSupported(instance, "fmi3GetOutputDerivatives (maxOutputDerivativeOrder is 0)");
}

fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    Status status;
    (void)noSetFMUStatePriorToCurrentPoint;
    ENSURE("fmi3DoStep", StepMode);
    if (!(communicationStepSize > 0.0)) {
        logError(COMP, "fmi3DoStep: communication step size %g s must be > 0",
                 communicationStepSize);
        return fmi3Error;
    }
    COMP->time = currentCommunicationPoint;
    status = doFixedSteps(COMP, currentCommunicationPoint + communicationStepSize);
    if (status >= Error) COMP->state = ErrorState;
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = COMP->time;
    return (fmi3Status)status;
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference;
    (void)activationTime;
    return notSupported(instance, "fmi3ActivateModelPartition");
}
