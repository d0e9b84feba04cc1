/*
 * setup_failure.c - the failed DAQP set-up paths of the C code under LeakSanitizer
 * (tests/test_controller_fmu_leaks.py builds it with -fsanitize=address against the FMU's
 * sources and c/daqp_model.c).
 *
 * 1. libgcmpc_das: a copy of the exported data whose design DESIGN has a general row with
 *    blower > bupper, so that DAQP refuses its set-up (setup_daqp_main < 0): gcmpc_das_prepare
 *    reports it, a step on that design gives the saturated fallback with reason solver-failed
 *    (the refused set-up is not tried again, also after gcmpc_das_reset), gcmpc_das_free.
 * 2. daqp_model.c (the Python backend's C DAQP): dm_setup of the same refused problem returns
 *    NULL with DAQP's flag.
 * Prints "design D designs N prepare P setups S status T reason R steps_setups U dm_flag F
 * dm_model M" (S: the set-ups gcmpc_das_prepare did; U: those of two steps around a reset);
 * LeakSanitizer fails the
 * process at exit if a block of either path was not freed.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "gcmpc_das.h"
#include "gcmpc_das_data.h"

typedef struct dm_model dm_model;
dm_model *dm_setup(int n, int m, int ms, const double *H, const double *f, const double *A,
                   const double *bup, const double *blo, const int *sense, int *flag);
void dm_free(dm_model *p);

int main(int argc, char **argv) {
    const gcmpc_das_data *src = gcmpc_das_exported_data();
    gcmpc_das_data data = *src;
    gcmpc_das_design *designs;
    gcmpc_das_input in;
    gcmpc_das_output out;
    gcmpc_das *s;
    double *blo, *bup;
    int d = -1, i, mt, prep, flag = 0;
    dm_model *dm;
    long setups, steps_setups;
    if (argc < 5) {
        fprintf(stderr, "usage: %s VX VY R DELTA (a state whose design is refused)\n", argv[0]);
        return 2;
    }
    in.vx = atof(argv[1]);
    in.vy = atof(argv[2]);
    in.r = atof(argv[3]);
    in.delta_driver = atof(argv[4]);
    /* the design of that state: one step of an unmodified instance */
    s = gcmpc_das_new(src);
    if (!s) return 1;
    gcmpc_das_step(s, &in, &out);
    d = out.design;
    gcmpc_das_free(s);
    if (d < 0) return 3;
    designs = (gcmpc_das_design *)malloc(sizeof(gcmpc_das_design) * (size_t)src->n_designs);
    memcpy(designs, src->designs, sizeof(gcmpc_das_design) * (size_t)src->n_designs);
    mt = designs[d].nx + designs[d].mr;
    blo = (double *)malloc(sizeof(double) * (size_t)mt);
    memcpy(blo, designs[d].blo, sizeof(double) * (size_t)mt);
    blo[designs[d].nx] = 1.0; /* the first general row: 1 <= A_0 x <= 0 (bupper 0 at set-up) */
    designs[d].blo = blo;
    data.designs = designs;

    s = gcmpc_das_new(&data);
    if (!s) return 1;
    /* no step deadline: this build (-O0, AddressSanitizer) is slow, and the reason asked for
       is the refused set-up's, not the budget's */
    gcmpc_das_set_deadline(s, 0.0, GCMPC_DAS_CLOCK_CPU);
    prep = gcmpc_das_prepare(s);
    setups = gcmpc_das_workspace_setups(s);
    gcmpc_das_step(s, &in, &out);
    gcmpc_das_reset(s); /* keeps the refusal, as it keeps the workspaces */
    gcmpc_das_step(s, &in, &out);
    steps_setups = gcmpc_das_workspace_setups(s) - setups; /* set-ups the two steps did */
    gcmpc_das_free(s);

    bup = (double *)calloc((size_t)mt, sizeof(double));
    for (i = 0; i < designs[d].nx; i++) bup[i] = src->daqp_inf;
    dm = dm_setup(designs[d].nx, mt, designs[d].nx, designs[d].H, designs[d].f0, designs[d].A,
                  bup, blo, designs[d].sense, &flag);
    printf("design %d designs %d prepare %d setups %ld status %d reason %d steps_setups %ld "
           "dm_flag %d dm_model %d\n", d, src->n_designs, prep, setups, out.status, out.reason,
           steps_setups, flag, dm != NULL);
    if (dm) dm_free(dm);
    free(bup);
    free(blo);
    free(designs);
    return 0;
}
