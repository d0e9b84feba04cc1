/*
 * two_plants.c - a minimal C importer that loads several plant FMU binaries into one process
 * with dlopen(RTLD_NOW | RTLD_GLOBAL), as some C/C++ importers do, and runs each through the
 * FMI 2.0 or 3.0 co-simulation API: vx0 = 20 m/s, delta_cmd = 0.05 rad held, 50 steps of
 * 20 ms. Prints one line per FMU, in load order: "<r> <ay> <Fzf>" (rad/s, m/s2, N) at 1 s.
 *
 *   two_plants 2|3 <library> <token> [<library> <token> ...]
 *
 * Every FMU is loaded before any is run, so a binary that resolved an internal symbol to an
 * earlier-loaded FMU would run that FMU's model. Exit code 1 on any failure.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

#define MAX_FMUS 4
#define VR_VX0 53u
#define VR_DELTA_CMD 1u
#define N_OUT 3

static const unsigned int OUT_VR[N_OUT] = {15u, 16u, 23u};  /* r, ay, Fzf */

static void logger2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                    fmi2String category, fmi2String message, ...) {
    (void)env; (void)name; (void)category;
    fprintf(stderr, "[fmi2 status %d] %s\n", (int)status, message);
}

static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                    fmi3String message) {
    (void)env; (void)category;
    fprintf(stderr, "[fmi3 status %d] %s\n", (int)status, message);
}

static void *sym(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) {
        fprintf(stderr, "missing %s: %s\n", name, dlerror());
        exit(1);
    }
    return f;
}

#define CHECK(call) do { if ((call) > 1) { fprintf(stderr, "%s failed\n", #call); return 1; } } while (0)

static int run2(void *lib, const char *token, double out[N_OUT]) {
    fmi2CallbackFunctions cb = {logger2, calloc, free, NULL, NULL};
    fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)sym(lib, "fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)sym(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter =
        (fmi2EnterInitializationModeTYPE *)sym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exit_ =
        (fmi2ExitInitializationModeTYPE *)sym(lib, "fmi2ExitInitializationMode");
    fmi2SetRealTYPE *setReal = (fmi2SetRealTYPE *)sym(lib, "fmi2SetReal");
    fmi2GetRealTYPE *getReal = (fmi2GetRealTYPE *)sym(lib, "fmi2GetReal");
    fmi2DoStepTYPE *doStep = (fmi2DoStepTYPE *)sym(lib, "fmi2DoStep");
    fmi2FreeInstanceTYPE *freeInstance = (fmi2FreeInstanceTYPE *)sym(lib, "fmi2FreeInstance");
    const fmi2ValueReference vx0 = VR_VX0, dcmd = VR_DELTA_CMD;
    const fmi2Real v20 = 20.0, d = 0.05;
    fmi2Component c = instantiate("plant", fmi2CoSimulation, token, "", &cb, fmi2False, fmi2False);
    int k;
    if (!c) return 1;
    CHECK(setReal(c, &vx0, 1, &v20));
    CHECK(setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(enter(c));
    CHECK(exit_(c));
    CHECK(setReal(c, &dcmd, 1, &d));
    for (k = 0; k < 50; k++) CHECK(doStep(c, 0.02 * k, 0.02, fmi2True));
    CHECK(getReal(c, OUT_VR, N_OUT, out));
    freeInstance(c);
    return 0;
}

static int run3(void *lib, const char *token, double out[N_OUT]) {
    fmi3InstantiateCoSimulationTYPE *instantiate =
        (fmi3InstantiateCoSimulationTYPE *)sym(lib, "fmi3InstantiateCoSimulation");
    fmi3EnterInitializationModeTYPE *enter =
        (fmi3EnterInitializationModeTYPE *)sym(lib, "fmi3EnterInitializationMode");
    fmi3ExitInitializationModeTYPE *exit_ =
        (fmi3ExitInitializationModeTYPE *)sym(lib, "fmi3ExitInitializationMode");
    fmi3SetFloat64TYPE *setF = (fmi3SetFloat64TYPE *)sym(lib, "fmi3SetFloat64");
    fmi3GetFloat64TYPE *getF = (fmi3GetFloat64TYPE *)sym(lib, "fmi3GetFloat64");
    fmi3DoStepTYPE *doStep = (fmi3DoStepTYPE *)sym(lib, "fmi3DoStep");
    fmi3FreeInstanceTYPE *freeInstance = (fmi3FreeInstanceTYPE *)sym(lib, "fmi3FreeInstance");
    const fmi3ValueReference vx0 = VR_VX0, dcmd = VR_DELTA_CMD;
    const fmi3Float64 v20 = 20.0, d = 0.05;
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    fmi3Instance c = instantiate("plant", token, "", fmi3False, fmi3False, fmi3False, fmi3False,
                                 NULL, 0, NULL, logger3, NULL);
    int k;
    if (!c) return 1;
    CHECK(setF(c, &vx0, 1, &v20, 1));
    CHECK(enter(c, fmi3False, 0.0, 0.0, fmi3False, 0.0));
    CHECK(exit_(c));
    CHECK(setF(c, &dcmd, 1, &d, 1));
    for (k = 0; k < 50; k++) CHECK(doStep(c, 0.02 * k, 0.02, fmi3True, &event, &terminate, &early, &last));
    CHECK(getF(c, OUT_VR, N_OUT, out, N_OUT));
    freeInstance(c);
    return 0;
}

int main(int argc, char **argv) {
    void *libs[MAX_FMUS];
    int n = (argc - 2) / 2, i, version;
    if (argc < 4 || (argc - 2) % 2 != 0 || n > MAX_FMUS) {
        fprintf(stderr, "usage: %s 2|3 <library> <token> [<library> <token> ...]\n", argv[0]);
        return 1;
    }
    version = atoi(argv[1]);
    for (i = 0; i < n; i++) {  /* load every FMU first */
        libs[i] = dlopen(argv[2 + 2 * i], RTLD_NOW | RTLD_GLOBAL);
        if (!libs[i]) {
            fprintf(stderr, "dlopen %s: %s\n", argv[2 + 2 * i], dlerror());
            return 1;
        }
    }
    for (i = 0; i < n; i++) {
        double out[N_OUT];
        const int rc = version == 3 ? run3(libs[i], argv[3 + 2 * i], out)
                                    : run2(libs[i], argv[3 + 2 * i], out);
        if (rc != 0) return 1;
        printf("%.17g %.17g %.17g\n", out[0], out[1], out[2]);
    }
    return 0;
}
