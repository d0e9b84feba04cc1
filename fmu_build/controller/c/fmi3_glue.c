/*
 * fmi3_glue.c - FMI 3.0 co-simulation interface of the GCMPC_DAS controller FMU over fmu_core.
 * Only the FMI functions are exported. Model Exchange, Scheduled Execution, FMU states,
 * derivatives and clocks are not supported (the model description says so); their entry points
 * exist and report an error.
 */
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "fmu_core.h"

#define C ((FmuController *)instance)

typedef struct {
    fmi3InstanceEnvironment env;
    fmi3LogMessageCallback log;
} Env3;

static void log3(void *env, const char *name, int status, const char *category,
                 const char *message) {
    Env3 *e = (Env3 *)env;
    (void)name;
    if (e && e->log) e->log(e->env, (fmi3Status)status, category, message);
}

static fmi3Status nope(fmi3Instance instance, const char *what) {
    char msg[128];
    strcpy(msg, what);
    strcat(msg, " is not supported by GCMPC_DAS");
    if (instance) fmu_error(C, msg);
    return fmi3Error;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean on, size_t n,
                               const fmi3String cat[]) {
    (void)on; (void)n; (void)cat;
    return instance ? fmi3OK : fmi3Error;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String res,
                                          fmi3Boolean visible, fmi3Boolean logging,
                                          fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    (void)name; (void)token; (void)res; (void)visible; (void)logging;
    if (log) log(env, fmi3Error, "logStatusError", "GCMPC_DAS is co-simulation only");
    return NULL;
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String name, fmi3String token, fmi3String res, fmi3Boolean visible, fmi3Boolean logging,
    fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference required[], size_t nRequired, fmi3InstanceEnvironment env,
    fmi3LogMessageCallback log, fmi3IntermediateUpdateCallback intermediate) {
    Env3 *e;
    FmuController *c;
    (void)res; (void)visible; (void)logging; (void)earlyReturnAllowed; (void)required;
    (void)nRequired; (void)intermediate;
    if (eventModeUsed) {
        if (log) log(env, fmi3Error, "logStatusError", "GCMPC_DAS has no event mode");
        return NULL;
    }
    if (!token || strcmp(token, GCMPC_DAS_DATA.token) != 0) {
        if (log) log(env, fmi3Error, "logStatusError",
                     "instantiationToken does not match this binary");
        return NULL;
    }
    e = (Env3 *)malloc(sizeof(Env3));
    if (!e) return NULL;
    e->env = env;
    e->log = log;
    c = fmu_new(name, log3, e);
    if (!c) { free(e); return NULL; }
    return (fmi3Instance)c;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String name, fmi3String token, fmi3String res, fmi3Boolean visible, fmi3Boolean logging,
    fmi3InstanceEnvironment env, fmi3LogMessageCallback log, fmi3ClockUpdateCallback cu,
    fmi3LockPreemptionCallback lp, fmi3UnlockPreemptionCallback up) {
    (void)name; (void)token; (void)res; (void)visible; (void)logging; (void)cu; (void)lp; (void)up;
    if (log) log(env, fmi3Error, "logStatusError", "GCMPC_DAS is co-simulation only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) {
    if (!instance) return;
    free(C->log_env);
    fmu_free(C);
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean tolDef, fmi3Float64 tol,
                                       fmi3Float64 start, fmi3Boolean stopDef, fmi3Float64 stop) {
    (void)tolDef; (void)tol;
    if (!instance || !fmu_allowed(C, "fmi3EnterInitializationMode", FMU_INSTANTIATED))
        return fmi3Error;
    fmu_setup(C, start, stopDef, stop);
    fmu_enter_init(C);
    return fmi3OK;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    if (!instance || !fmu_allowed(C, "fmi3ExitInitializationMode", FMU_INITIALIZATION))
        return fmi3Error;
    fmu_exit_init(C);
    return fmi3OK;
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) { return nope(instance, "EnterEventMode"); }
fmi3Status fmi3Terminate(fmi3Instance instance) {
    if (!instance || !fmu_allowed(C, "fmi3Terminate", FMU_STEP)) return fmi3Error;
    C->state = FMU_TERMINATED;
    return fmi3OK;
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    if (!instance) return fmi3Error;
    fmu_reset(C);
    return fmi3OK;
}

/* The arrays of a Get / Set: every variable of this FMU is a scalar, so nValues must equal
 * nValueReferences, and neither array may be NULL when there is one. 1 when they fit; else a
 * logged error and 0. */
static int arrays_fit(fmi3Instance instance, const char *fn, size_t n, size_t nv,
                      const void *vr, const void *v) {
    char msg[200];
    if (!instance) return 0;
    if (nv != n) {
        snprintf(msg, sizeof msg, "%s: nValues = %lu but nValueReferences = %lu (every variable "
                 "is a scalar)", fn, (unsigned long)nv, (unsigned long)n);
        fmu_error(C, msg);
        return 0;
    }
    if (n > 0 && (!vr || !v)) {
        snprintf(msg, sizeof msg, "%s: valueReferences or values is NULL", fn);
        fmu_error(C, msg);
        return 0;
    }
    return 1;
}

fmi3Status fmi3GetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                          fmi3Float64 v[], size_t nv) {
    size_t i;
    if (!arrays_fit(instance, "fmi3GetFloat64", n, nv, vr, v)) return fmi3Error;
    for (i = 0; i < n; i++) if (fmu_get_real(C, vr[i], &v[i])) return nope(instance, "GetFloat64 of this value reference");
    return fmi3OK;
}

fmi3Status fmi3SetFloat64(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                          const fmi3Float64 v[], size_t nv) {
    size_t i;
    if (!arrays_fit(instance, "fmi3SetFloat64", n, nv, vr, v)) return fmi3Error;
    for (i = 0; i < n; i++) if (fmu_set_real(C, "fmi3SetFloat64", vr[i], v[i])) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3GetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                        fmi3Int32 v[], size_t nv) {
    size_t i;
    if (!arrays_fit(instance, "fmi3GetInt32", n, nv, vr, v)) return fmi3Error;
    for (i = 0; i < n; i++) {
        int x;
        if (fmu_get_int(C, vr[i], &x)) return nope(instance, "GetInt32 of this value reference");
        v[i] = (fmi3Int32)x;
    }
    return fmi3OK;
}

fmi3Status fmi3SetInt32(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                        const fmi3Int32 v[], size_t nv) {
    size_t i;
    if (!arrays_fit(instance, "fmi3SetInt32", n, nv, vr, v)) return fmi3Error;
    for (i = 0; i < n; i++) if (fmu_set_int(C, "fmi3SetInt32", vr[i], (int)v[i])) return fmi3Error;
    return fmi3OK;
}

fmi3Status fmi3GetString(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                         fmi3String v[], size_t nv) {
    size_t i;
    if (!arrays_fit(instance, "fmi3GetString", n, nv, vr, v)) return fmi3Error;
    for (i = 0; i < n; i++) if (fmu_get_string(C, vr[i], &v[i])) return nope(instance, "GetString of this value reference");
    return fmi3OK;
}

#define NO_GET(Name, T)                                                                        \
    fmi3Status fmi3Get##Name(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,   \
                             T v[], size_t nv) {                                               \
        (void)vr; (void)v; (void)nv;                                                           \
        return n == 0 ? fmi3OK : nope(instance, "fmi3Get" #Name);                              \
    }
#define NO_SET(Name, T)                                                                        \
    fmi3Status fmi3Set##Name(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,   \
                             const T v[], size_t nv) {                                         \
        (void)vr; (void)v; (void)nv;                                                           \
        return n == 0 ? fmi3OK : nope(instance, "fmi3Set" #Name);                              \
    }
NO_GET(Float32, fmi3Float32)
NO_GET(Int8, fmi3Int8)
NO_GET(UInt8, fmi3UInt8)
NO_GET(Int16, fmi3Int16)
NO_GET(UInt16, fmi3UInt16)
NO_GET(UInt32, fmi3UInt32)
NO_GET(Int64, fmi3Int64)
NO_GET(UInt64, fmi3UInt64)
NO_GET(Boolean, fmi3Boolean)
NO_SET(Float32, fmi3Float32)
NO_SET(Int8, fmi3Int8)
NO_SET(UInt8, fmi3UInt8)
NO_SET(Int16, fmi3Int16)
NO_SET(UInt16, fmi3UInt16)
NO_SET(UInt32, fmi3UInt32)
NO_SET(Int64, fmi3Int64)
NO_SET(UInt64, fmi3UInt64)
NO_SET(Boolean, fmi3Boolean)
NO_SET(String, fmi3String)

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                         size_t sizes[], fmi3Binary v[], size_t nv) {
    (void)vr; (void)sizes; (void)v; (void)nv;
    return n == 0 ? fmi3OK : nope(instance, "GetBinary");
}
fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                         const size_t sizes[], const fmi3Binary v[], size_t nv) {
    (void)vr; (void)sizes; (void)v; (void)nv;
    return n == 0 ? fmi3OK : nope(instance, "SetBinary");
}
fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Clock v[]) {
    (void)vr; (void)v;
    return n == 0 ? fmi3OK : nope(instance, "GetClock");
}
fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Clock v[]) {
    (void)vr; (void)v;
    return n == 0 ? fmi3OK : nope(instance, "SetClock");
}
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance, fmi3ValueReference vr, size_t *n) {
    (void)vr; (void)n; return nope(instance, "GetNumberOfVariableDependencies");
}
fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference d, size_t ed[],
                                       fmi3ValueReference ind[], size_t ei[],
                                       fmi3DependencyKind k[], size_t n) {
    (void)d; (void)ed; (void)ind; (void)ei; (void)k; (void)n;
    return nope(instance, "GetVariableDependencies");
}
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *s) { (void)s; return nope(instance, "GetFMUState"); }
fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState s) { (void)s; return nope(instance, "SetFMUState"); }
fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *s) { (void)s; return nope(instance, "FreeFMUState"); }
fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState s, size_t *n) { (void)s; (void)n; return nope(instance, "SerializedFMUStateSize"); }
fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState s, fmi3Byte b[], size_t n) { (void)s; (void)b; (void)n; return nope(instance, "SerializeFMUState"); }
fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte b[], size_t n, fmi3FMUState *s) { (void)s; (void)b; (void)n; return nope(instance, "DeserializeFMUState"); }
fmi3Status fmi3GetDirectionalDerivative(fmi3Instance instance, const fmi3ValueReference u[], size_t nu,
                                        const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[],
                                        size_t ns, fmi3Float64 se[], size_t nse) {
    (void)u; (void)nu; (void)k; (void)nk; (void)s; (void)ns; (void)se; (void)nse;
    return nope(instance, "GetDirectionalDerivative");
}
fmi3Status fmi3GetAdjointDerivative(fmi3Instance instance, const fmi3ValueReference u[], size_t nu,
                                    const fmi3ValueReference k[], size_t nk, const fmi3Float64 s[],
                                    size_t ns, fmi3Float64 se[], size_t nse) {
    (void)u; (void)nu; (void)k; (void)nk; (void)s; (void)ns; (void)se; (void)nse;
    return nope(instance, "GetAdjointDerivative");
}
fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) { return nope(instance, "EnterConfigurationMode"); }
fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) { return nope(instance, "ExitConfigurationMode"); }
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                  fmi3Float64 iv[], fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)iv; (void)q; return nope(instance, "GetIntervalDecimal");
}
fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                   fmi3UInt64 c[], fmi3UInt64 r[], fmi3IntervalQualifier q[]) {
    (void)vr; (void)n; (void)c; (void)r; (void)q; return nope(instance, "GetIntervalFraction");
}
fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, fmi3Float64 s[]) {
    (void)vr; (void)n; (void)s; return nope(instance, "GetShiftDecimal");
}
fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                fmi3UInt64 c[], fmi3UInt64 r[]) {
    (void)vr; (void)n; (void)c; (void)r; return nope(instance, "GetShiftFraction");
}
fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Float64 iv[]) {
    (void)vr; (void)n; (void)iv; return nope(instance, "SetIntervalDecimal");
}
fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                   const fmi3UInt64 c[], const fmi3UInt64 r[]) {
    (void)vr; (void)n; (void)c; (void)r; return nope(instance, "SetIntervalFraction");
}
fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t n, const fmi3Float64 s[]) {
    (void)vr; (void)n; (void)s; return nope(instance, "SetShiftDecimal");
}
fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                const fmi3UInt64 c[], const fmi3UInt64 r[]) {
    (void)vr; (void)n; (void)c; (void)r; return nope(instance, "SetShiftFraction");
}
fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) { return nope(instance, "EvaluateDiscreteStates"); }
fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *a, fmi3Boolean *b,
                                    fmi3Boolean *c, fmi3Boolean *d, fmi3Boolean *e, fmi3Float64 *f) {
    (void)a; (void)b; (void)c; (void)d; (void)e; (void)f;
    return nope(instance, "UpdateDiscreteStates");
}
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) { return nope(instance, "EnterContinuousTimeMode"); }
fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance, fmi3Boolean a, fmi3Boolean *b, fmi3Boolean *c) {
    (void)a; (void)b; (void)c; return nope(instance, "CompletedIntegratorStep");
}
fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 t) { (void)t; return nope(instance, "SetTime"); }
fmi3Status fmi3SetContinuousStates(fmi3Instance instance, const fmi3Float64 x[], size_t n) { (void)x; (void)n; return nope(instance, "SetContinuousStates"); }
fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance instance, fmi3Float64 x[], size_t n) { (void)x; (void)n; return nope(instance, "GetContinuousStateDerivatives"); }
fmi3Status fmi3GetEventIndicators(fmi3Instance instance, fmi3Float64 x[], size_t n) { (void)x; (void)n; return nope(instance, "GetEventIndicators"); }
fmi3Status fmi3GetContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t n) { (void)x; (void)n; return nope(instance, "GetContinuousStates"); }
fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance instance, fmi3Float64 x[], size_t n) { (void)x; (void)n; return nope(instance, "GetNominalsOfContinuousStates"); }
fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *n) {
    if (!instance) return fmi3Error;
    *n = 0;
    return fmi3OK;
}
fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *n) {
    if (!instance) return fmi3Error;
    *n = 0;
    return fmi3OK;
}
/* Step Mode is entered from Event Mode only (FMI 3.0, co-simulation with eventModeUsed), and
 * this FMU has no Event Mode (hasEventMode = false, an instantiation with eventModeUsed is
 * refused): ExitInitializationMode enters Step Mode itself, so EnterStepMode is an illegal call
 * in every state. */
fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    if (instance) fmu_allowed(C, "fmi3EnterStepMode (no Event Mode: ExitInitializationMode "
                                 "enters Step Mode)", 0);
    return fmi3Error;
}
fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[], size_t n,
                                    const fmi3Int32 o[], fmi3Float64 v[], size_t nv) {
    (void)vr; (void)n; (void)o; (void)v; (void)nv;
    return nope(instance, "GetOutputDerivatives");
}
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet,
                      fmi3Boolean *eventNeeded, fmi3Boolean *terminate, fmi3Boolean *early,
                      fmi3Float64 *last) {
    (void)noSet;
    if (!instance || !fmu_allowed(C, "fmi3DoStep", FMU_STEP)) return fmi3Error;
    if (eventNeeded) *eventNeeded = fmi3False;
    if (terminate) *terminate = fmi3False;
    if (early) *early = fmi3False;
    if (fmu_do_step(C, t, h) != 0) return fmi3Error;
    if (last) *last = C->time;
    return fmi3OK;
}
fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference c, fmi3Float64 t) {
    (void)c; (void)t; return nope(instance, "ActivateModelPartition");
}
