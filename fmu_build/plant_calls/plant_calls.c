/* One co-simulation step of a plant FMU in one call: set the inputs, doStep, get the outputs,
 * through the FMU's own functions (pointers taken from its loaded library by the caller).
 * testbench/plant_cs.py calls it once per communication step instead of three ctypes calls.
 *
 * Return value: the FMI status of SetReal / SetFloat64 in bits 0-3, of DoStep in bits 4-7, of
 * GetReal / GetFloat64 in bits 8-11 (0 = OK, 1 = Warning, 2 = Discard, 3 = Error, 4 = Fatal;
 * a call after one that returned more than Warning is not made and reads 0), bit 12 when the
 * FMI 3 FMU asked to terminate (the outputs are then not read). 0: every call returned OK. */
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define API __attribute__((visibility("default")))

typedef void (*any_fn)(void); /* a function pointer of any type (cast to its own to call) */
typedef int (*set2_fn)(void *, const uint32_t *, size_t, const double *);
typedef int (*get2_fn)(void *, const uint32_t *, size_t, double *);
typedef int (*step2_fn)(void *, double, double, int);
typedef int (*set3_fn)(void *, const uint32_t *, size_t, const double *, size_t);
typedef int (*get3_fn)(void *, const uint32_t *, size_t, double *, size_t);
typedef int (*step3_fn)(void *, double, double, bool, bool *, bool *, bool *, double *);

/* filled once by the caller (field order = testbench.plant_cs._FusedArgs) */
typedef struct {
    any_fn set, step, get; /* fmi2SetReal / fmi2DoStep / fmi2GetReal or the fmi3 ones */
    void *instance;
    const uint32_t *in_vr;
    const double *in_values;
    size_t n_in;
    const uint32_t *out_vr;
    double *out_values;
    size_t n_out;
    bool *event, *terminate, *early; /* FMI 3 doStep's out arguments */
    double *last;                    /* [s] FMI 3 lastSuccessfulTime */
} plant_calls;

static int status(int s) { return s < 0 ? 15 : (s > 15 ? 15 : s); }

/* FMI 2: fmi2SetReal, fmi2DoStep(t, h, noSetFMUStatePriorToCurrentPoint = true), fmi2GetReal;
 * t, h in s */
API int plant_calls_step2(const plant_calls *c, double t, double h) {
    int s = status(((set2_fn)c->set)(c->instance, c->in_vr, c->n_in, c->in_values));
    if (s > 1) return s;
    int d = status(((step2_fn)c->step)(c->instance, t, h, 1));
    if (d > 1) return s | d << 4;
    int g = status(((get2_fn)c->get)(c->instance, c->out_vr, c->n_out, c->out_values));
    return s | d << 4 | g << 8;
}

/* FMI 3: fmi3SetFloat64, fmi3DoStep(t, h, noSetFMUStatePriorToCurrentPoint = true, ...),
 * fmi3GetFloat64; t, h in s */
API int plant_calls_step3(const plant_calls *c, double t, double h) {
    int s = status(((set3_fn)c->set)(c->instance, c->in_vr, c->n_in, c->in_values, c->n_in));
    if (s > 1) return s;
    int d = status(((step3_fn)c->step)(c->instance, t, h, true, c->event, c->terminate,
                                       c->early, c->last));
    if (d > 1) return s | d << 4;
    if (*c->terminate) return s | d << 4 | 1 << 12;
    int g = status(((get3_fn)c->get)(c->instance, c->out_vr, c->n_out, c->out_values,
                                     c->n_out));
    return s | d << 4 | g << 8;
}
