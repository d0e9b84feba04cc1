/*
 * daqp_model.c - DAQP of our build (the sdist, the flags of libgcmpc_das) behind a small API
 * shaped like the Python package's daqp.Model (setup, soft_weights, settings, update, solve),
 * for gcmpc_fmu.gcmpc.backend_daqp.CDaqpModel through ctypes: the Python controller then runs
 * the same DAQP machine code as the C controller (fmu_build.controller.daqp_c). The calls are
 * those of gcmpc_das.c (setup_daqp_main from the base working set, daqp_set_soft_weights,
 * daqp_update_ldp with v | d [| sense], daqp_solve). The model owns copies of every array.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "daqp_model.h"

static void dm_free_arrays(dm_model *p) {
    free(p->H); free(p->f); free(p->A); free(p->bup); free(p->blo); free(p->sense);
}

DM_API void dm_free(dm_model *p) {
    if (!p) return;
    if (p->mu_save) p->work.Mu = p->mu_save;
    free_daqp_workspace(&p->work);
    free_daqp_ldp(&p->work);
    dm_free_arrays(p);
    free(p);
}

static void *dup(const void *src, size_t bytes) {
    void *d = malloc(bytes ? bytes : 1);
    if (d && bytes) memcpy(d, src, bytes);
    return d;
}

/* a model of the QP (n variables, m rows of which the first ms simple bounds; H n x n, A
 * (m - ms) x n row-major); *flag: setup_daqp_main's (< 0: refused, NULL returned) */
DM_API dm_model *dm_setup(int n, int m, int ms, const double *H, const double *f,
                          const double *A, const double *bup, const double *blo,
                          const int *sense, int *flag) {
    dm_model *p = (dm_model *)calloc(1, sizeof(dm_model));
    DAQPSettings *settings;
    size_t d = sizeof(double);
    if (!p) { *flag = -100; return NULL; }
    p->H = dup(H, d * (size_t)n * (size_t)n);
    p->f = dup(f, d * (size_t)n);
    p->A = dup(A, d * (size_t)(m - ms) * (size_t)n);
    p->bup = dup(bup, d * (size_t)m);
    p->blo = dup(blo, d * (size_t)m);
    p->sense = dup(sense, sizeof(int) * (size_t)m);
    if (!p->H || !p->f || !p->A || !p->bup || !p->blo || !p->sense) {
        dm_free_arrays(p); free(p); *flag = -100; return NULL;
    }
    allocate_daqp_settings(&p->work);
    settings = p->work.settings; /* DAQP drops (not frees) a caller's block on a failed set-up */
    p->qp.n = n; p->qp.m = m; p->qp.ms = ms;
    p->qp.H = p->H; p->qp.f = p->f; p->qp.A = p->A;
    p->qp.bupper = p->bup; p->qp.blower = p->blo; p->qp.sense = p->sense;
    p->qp.break_points = NULL; p->qp.nh = 0; p->qp.problem_type = 0;
    *flag = setup_daqp_main(&p->qp, &p->work, NULL, 0);
    if (*flag < 0) {
        free(settings);
        free_daqp_workspace(&p->work);
        free_daqp_ldp(&p->work);
        dm_free_arrays(p);
        free(p);
        return NULL;
    }
    return p;
}

DM_API void dm_soft_weights(dm_model *p, const double *rho_u, const double *w_u) {
    daqp_set_soft_weights(&p->work, NULL, (c_float *)rho_u, NULL, (c_float *)w_u);
}

/* one DAQP setting by its Python name, as the workspace holds it (NaN: not handled here) */
DM_API double dm_get(const dm_model *p, const char *name) {
    const DAQPSettings *s = p->work.settings;
    if (!strcmp(name, "iter_limit")) return s->iter_limit;
    if (!strcmp(name, "time_limit")) return s->time_limit;
    if (!strcmp(name, "pivot_tol")) return s->pivot_tol;
    if (!strcmp(name, "cycle_tol")) return s->cycle_tol;
    if (!strcmp(name, "primal_tol")) return s->primal_tol;
    if (!strcmp(name, "dual_tol")) return s->dual_tol;
    if (!strcmp(name, "zero_tol")) return s->zero_tol;
    if (!strcmp(name, "progress_tol")) return s->progress_tol;
    if (!strcmp(name, "refactor_tol")) return s->refactor_tol;
    if (!strcmp(name, "eps_prox")) return s->eps_prox;
    return NAN;
}

/* one DAQP setting by its Python name; 0, or -1 for a name not handled here */
DM_API int dm_set(dm_model *p, const char *name, double v) {
    DAQPSettings *s = p->work.settings;
    if (!strcmp(name, "iter_limit")) s->iter_limit = (int)v;
    else if (!strcmp(name, "time_limit")) s->time_limit = v;
    else if (!strcmp(name, "pivot_tol")) s->pivot_tol = v;
    else if (!strcmp(name, "cycle_tol")) s->cycle_tol = (int)v;
    else if (!strcmp(name, "primal_tol")) s->primal_tol = v;
    else if (!strcmp(name, "dual_tol")) s->dual_tol = v;
    else if (!strcmp(name, "zero_tol")) s->zero_tol = v;
    else if (!strcmp(name, "progress_tol")) s->progress_tol = v;
    else if (!strcmp(name, "refactor_tol")) s->refactor_tol = v;
    else if (!strcmp(name, "eps_prox")) s->eps_prox = v;
    else return -1;
    return 0;
}

/* the new linear cost and upper bounds, and the working set to start from (sense, or NULL:
 * DAQP's own); daqp_update_ldp's flag */
DM_API int dm_update(dm_model *p, const double *f, const double *bup, const int *sense) {
    int mask = DAQP_UPDATE_v | DAQP_UPDATE_d;
    memcpy(p->f, f, sizeof(double) * (size_t)p->qp.n);
    memcpy(p->bup, bup, sizeof(double) * (size_t)p->qp.m);
    if (sense) {
        memcpy(p->sense, sense, sizeof(int) * (size_t)p->qp.m);
        mask |= DAQP_UPDATE_sense;
    }
    p->qp.sense = p->sense;
    return daqp_update_ldp(mask, &p->work, &p->qp);
}

/* solve: x (n), lam (m); the exit flag; *iter, *fval, *solve_time [s] */
DM_API int dm_solve(dm_model *p, double *x, double *lam, int *iter, double *fval,
                    double *solve_time) {
    DAQPResult res;
    memset(&res, 0, sizeof(res));
    res.x = x;
    res.lam = lam;
    daqp_solve(&res, &p->work);
    *iter = res.iter;
    *fval = res.fval;
    *solve_time = res.solve_time;
    return res.exitflag;
}

/* the row screening of gcmpc_das.c (DaqpBackend._screen): DAQP's search for the most violated
 * row forms M_i u for the rows it scans only (work.Mu set aside: the same sums, bit for bit) */
DM_API void dm_rowwise_mu(dm_model *p) {
    if (p->work.Mu) {
        p->mu_save = p->work.Mu;
        p->work.Mu = NULL;
    }
}

/* mark DAQP_IMMUTABLE (4: never added to the working set) the rows `rows` (workspace indices)
 * that are not in the working set DAQP starts from (nor marked already); rows keeps the marked
 * ones, in order; their count */
DM_API int dm_screen(dm_model *p, int *rows, int n) {
    int i, kept = 0;
    for (i = 0; i < n; i++) {
        int id = rows[i];
        if (id < 0 || id >= p->work.m || (p->work.sense[id] & (DAQP_ACTIVE | DAQP_IMMUTABLE)))
            continue;
        p->work.sense[id] |= DAQP_IMMUTABLE;
        rows[kept++] = id;
    }
    return kept;
}

/* clear the mark of the rows `rows` */
DM_API void dm_unscreen(dm_model *p, const int *rows, int n) {
    int i;
    for (i = 0; i < n; i++)
        if (rows[i] >= 0 && rows[i] < p->work.m) p->work.sense[rows[i]] &= ~DAQP_IMMUTABLE;
}
