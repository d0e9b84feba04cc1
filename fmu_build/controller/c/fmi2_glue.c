/*
 * fmi2_glue.c - FMI 2.0 co-simulation interface of the GCMPC_DAS controller FMU over fmu_core.
 * Only the FMI functions are exported (the FMI headers give them default visibility; the build
 * hides everything else). No FMU state copies, no directional derivatives (capability flags
 * false in the model description).
 */
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmu_core.h"

#define C ((FmuController *)c)

typedef struct {
    const fmi2CallbackFunctions *cb;
} Env;

static void log_fmi2(void *env, const char *name, int status, const char *category,
                     const char *message) {
    const fmi2CallbackFunctions *cb = (const fmi2CallbackFunctions *)env;
    if (cb && cb->logger)
        cb->logger(cb->componentEnvironment, name, (fmi2Status)status, category, message);
}

static fmi2Status unsupported(fmi2Component c, const char *what) {
    char msg[128];
    strcpy(msg, what);
    strcat(msg, " is not supported by GCMPC_DAS");
    if (c) fmu_error(C, msg);
    return fmi2Error;
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {
    (void)on; (void)n; (void)cat;
    return c ? fmi2OK : fmi2Error;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String location, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging) {
    FmuController *c;
    (void)location; (void)visible; (void)logging;
    if (type != fmi2CoSimulation) {
        if (cb && cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error,
                                         "logStatusError", "GCMPC_DAS is co-simulation only");
        return NULL;
    }
    if (!guid || strcmp(guid, GCMPC_DAS_DATA.token) != 0) {
        if (cb && cb->logger) cb->logger(cb->componentEnvironment, name, fmi2Error,
                                         "logStatusError", "GUID does not match this binary");
        return NULL;
    }
    c = fmu_new(name, log_fmi2, (void *)cb);
    return (fmi2Component)c;
}

void fmi2FreeInstance(fmi2Component c) { fmu_free(C); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stopDef, fmi2Real stop) {
    (void)tolDef; (void)tol;
    if (!c || !fmu_allowed(C, "fmi2SetupExperiment", FMU_INSTANTIATED)) return fmi2Error;
    fmu_setup(C, start, stopDef, stop);
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    if (!c || !fmu_allowed(C, "fmi2EnterInitializationMode", FMU_INSTANTIATED)) return fmi2Error;
    fmu_enter_init(C);
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    if (!c || !fmu_allowed(C, "fmi2ExitInitializationMode", FMU_INITIALIZATION))
        return fmi2Error;
    fmu_exit_init(C);
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    if (!c || !fmu_allowed(C, "fmi2Terminate", FMU_STEP)) return fmi2Error;
    C->state = FMU_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    if (!c) return fmi2Error;
    fmu_reset(C);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]) {
    size_t i;
    if (!c) return fmi2Error;
    for (i = 0; i < n; i++) if (fmu_get_real(C, vr[i], &v[i])) return unsupported(c, "GetReal of this value reference");
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Integer v[]) {
    size_t i;
    if (!c) return fmi2Error;
    for (i = 0; i < n; i++) if (fmu_get_int(C, vr[i], &v[i])) return unsupported(c, "GetInteger of this value reference");
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          fmi2Boolean v[]) {
    (void)vr; (void)v;
    return n ? unsupported(c, "GetBoolean") : fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[]) {
    size_t i;
    if (!c) return fmi2Error;
    for (i = 0; i < n; i++) if (fmu_get_string(C, vr[i], &v[i])) return unsupported(c, "GetString of this value reference");
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) {
    size_t i;
    if (!c) return fmi2Error;
    for (i = 0; i < n; i++) if (fmu_set_real(C, "fmi2SetReal", vr[i], v[i])) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Integer v[]) {
    size_t i;
    if (!c) return fmi2Error;
    for (i = 0; i < n; i++) if (fmu_set_int(C, "fmi2SetInteger", vr[i], v[i])) return fmi2Error;
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                          const fmi2Boolean v[]) {
    (void)vr; (void)v;
    return n ? unsupported(c, "SetBoolean") : fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[]) {
    (void)vr; (void)v;
    return n ? unsupported(c, "SetString") : fmi2OK;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "GetFMUstate"); }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)s; return unsupported(c, "SetFMUstate"); }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)s; return unsupported(c, "FreeFMUstate"); }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)s; (void)n; return unsupported(c, "SerializedFMUstateSize"); }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { (void)s; (void)b; (void)n; return unsupported(c, "SerializeFMUstate"); }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { (void)s; (void)b; (void)n; return unsupported(c, "DeSerializeFMUstate"); }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return unsupported(c, "GetDirectionalDerivative");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer o[], const fmi2Real v[]) {
    (void)vr; (void)n; (void)o; (void)v;
    return unsupported(c, "SetRealInputDerivatives");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer o[], fmi2Real v[]) {
    (void)vr; (void)n; (void)o; (void)v;
    return unsupported(c, "GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSetPrior) {
    (void)noSetPrior;
    if (!c || !fmu_allowed(C, "fmi2DoStep", FMU_STEP)) return fmi2Error;
    return fmu_do_step(C, t, h) == 0 ? fmi2OK : fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { (void)k; (void)v; return unsupported(c, "GetStatus"); }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) {
    if (c && k == fmi2LastSuccessfulTime) { *v = C->time; return fmi2OK; }
    return unsupported(c, "GetRealStatus");
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { (void)k; (void)v; return unsupported(c, "GetIntegerStatus"); }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) { (void)k; (void)v; return unsupported(c, "GetBooleanStatus"); }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { (void)k; (void)v; return unsupported(c, "GetStringStatus"); }
