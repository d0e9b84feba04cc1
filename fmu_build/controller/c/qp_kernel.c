/*
 * qp_kernel.c - one call per solve of the Python library's DAQP path (the DaqpBackend option
 * "kernel", gcmpc_fmu.gcmpc.backend_daqp.QpKernel): what Formulation.update_loaded (Z z, the
 * clip, f[:m], the rate rows), DaqpBackend.solve (the update from the kept or a handed-over
 * working set, the epigraph reduction, the row screening, the solve, _check_screened's loop
 * with the one iteration / time limit) and the numeric part of GCMPC._finish (the output
 * product, phi, the margins product, the soft slacks, the a-posteriori check, the rate check,
 * the largest slack, the slack fraction, the cost bound) compute, over a "plan" registered once
 * per design: pointers to the design's numpy arrays (the Python object keeps them alive; their
 * sizes are checked at registration) and to the model of daqp_model.c.
 *
 * The same floats as the Python path: the matrix-vector and dot products call the BLAS that
 * numpy calls (its cblas_dgemv / cblas_ddot, handed over at registration, with numpy's
 * arguments; plain loops when none was found: then the products may differ from numpy's in
 * the last bits), the row sums of phi are numpy's pairwise sum, every other operation is the
 * same IEEE operation in the same order (NaN handling as numpy's / Python's). Python keeps
 * what is not numeric (the statuses, the reasons, the Solution, the fallbacks).
 */
#ifdef QK_PYTHON /* (Python's header first, as it asks: the module at the end) */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#endif
#if defined(QK_PROFILE) && !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 200809L /* clock_gettime */
#endif
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "daqp_model.h"

#ifdef QK_PROFILE /* per-section wall times of the last qk_solve (qk_prof): measurements only */
#include <time.h>
static double qk_prof_t[8];
static double qk_now(void) { struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts); return ts.tv_sec + 1e-9 * ts.tv_nsec; }
#define PROF(k) do { double t_ = qk_now(); qk_prof_t[k] += t_ - prof_t0; prof_t0 = t_; } while (0)
DM_API void qk_prof(double *out) { int i; for (i = 0; i < 8; i++) { out[i] = qk_prof_t[i]; } }
#else
#define PROF(k) do { } while (0)
#endif

#define QK_ACTIVE 1
#define QK_LOWER 2
#define QK_IMMUTABLE 4

/* qk_solve's return codes (backend_daqp.QK_*) */
#define QK_OK 0
#define QK_NOT_FINITE 1 /* the input vector is not finite: nothing done (Python's path) */
#define QK_SCREENED 2   /* min b_env < -lim: updated, not solved (the backup solves) */
#define QK_FAILED 3     /* DAQP's flag not 1 / 2, or x not finite */
#define QK_CHECK_ROWS 4 /* the a-posteriori check of the rows failed: sc[0] the worst row */
#define QK_CHECK_RATE 5 /* the rate check failed: sc[1] the excess */

/* qk_solve's flags */
#define QK_HAS_U 1
#define QK_HAS_DM 2
#define QK_SENSE 4        /* start from the working set start[] */
#define QK_EPIGRAPH 8     /* ... its epigraph blocks reduced at start_x[] */
#define QK_REF 16         /* screen the rows at ref[] (when finite) */
#define QK_REF_STARTX 32  /* ... the reference point is start_x[] */
#define QK_SCREEN_CHECK 64 /* QK_SCREENED when the smallest b_env < -lim */
#define QK_REF_LAST 128   /* screen at the last solve's x (the plan's x[], when finite) */

/* numpy's BLAS (scipy-openblas, 64-bit integers): cblas_dgemv, cblas_ddot */
typedef void (*qk_gemv_fn)(int, int, int64_t, int64_t, double, const double *, int64_t,
                           const double *, int64_t, double, double *, int64_t);
typedef double (*qk_dot_fn)(int64_t, const double *, int64_t, const double *, int64_t);
#define CBLAS_ROW_MAJOR 101
#define CBLAS_NO_TRANS 111
#define CBLAS_TRANS 112

enum { IV_N, IV_M, IV_NH, IV_Q, IV_NV, IV_NT, IV_NX, IV_NSD, IV_NROWS, IV_NSIG, IV_NDU, IV_NO,
       IV_SOFT, IV_SCREENS, IV_KEEP, IV_COUNT };
enum { DV_FEAS_TOL, DV_DU_WEIGHT, DV_O_CLIP, DV_SCREEN_SLACK, DV_PRIMAL_TOL, DV_TIME_FLOOR,
       DV_TN0, DV_COUNT };
enum { P_ZM, P_Z, P_ZB, P_B, P_F, P_POST, P_XZ, P_PO, P_MC, P_P0, P_A, P_BUP, P_ROWS_I, P_RS,
       P_TN, P_X, P_LAM, P_PHI, P_S, P_U, P_START, P_START_X, P_REF, P_SC, P_IO, P_COUNT };

typedef struct {
    dm_model *dm;
    qk_gemv_fn gemv;
    qk_dot_fn dot;
    int n, m, N, q, nv, nt, nx, nsd, nrows, nsig, ndu, n_o, soft, screens, keep;
    int n_od; /* o's part of the input vector (the design's rows; qk_set_nod), <= n_o */
    int nb, nz, npost, mt, na;
    double feas_tol, du_weight, o_clip, screen_slack, primal_tol, time_floor, tn0;
    const double *Zm, *Post, *mc, *P0, *A, *rs, *tn;
    const int *rows_i, *start;
    double *z, *zb, *b, *f, *xz, *post, *bup, *x, *lam, *phi, *s, *u, *start_x, *ref, *sc;
    int *io;
    /* own temporaries */
    double *me, *yy, *e, *tmp, *ax;
    double *axr;    /* A[:na] x at the plan's x[] (the check's product), when axr_valid */
    int axr_valid;
    int *scr;
    unsigned char *taken;
} qk_plan;

/* ---- products as numpy computes them -------------------------------------------------- */

static double dot_loop(const double *a, const double *b, int n) {
    double acc = 0.0;
    int i;
    for (i = 0; i < n; i++) acc += a[i] * b[i];
    return acc;
}

/* y = A x (A rows x cols, row-major): numpy's ndarray.dot / @ of a C-contiguous matrix */
static void mv(const qk_plan *P, const double *A, int rows, int cols, const double *x,
               double *y) {
    int i;
    if (P->gemv && rows > 1 && cols > 1) {
        P->gemv(CBLAS_ROW_MAJOR, CBLAS_NO_TRANS, rows, cols, 1.0, A, cols, x, 1, 0.0, y, 1);
        return;
    }
    for (i = 0; i < rows; i++) y[i] = dot_loop(A + (size_t)i * cols, x, cols);
}

/* y = x A (x of size rows): numpy's vector.dot(matrix) */
static void vm(const qk_plan *P, const double *A, int rows, int cols, const double *x,
               double *y) {
    int i, j;
    if (P->gemv && rows > 1 && cols > 1) {
        P->gemv(CBLAS_ROW_MAJOR, CBLAS_TRANS, rows, cols, 1.0, A, cols, x, 1, 0.0, y, 1);
        return;
    }
    for (j = 0; j < cols; j++) {
        double acc = 0.0;
        for (i = 0; i < rows; i++) acc += x[i] * A[(size_t)i * cols + j];
        y[j] = acc;
    }
}

static double vdot(const qk_plan *P, const double *a, const double *b, int n) {
    if (P->dot && n > 1) return P->dot(n, a, 1, b, 1);
    return dot_loop(a, b, n);
}

/* numpy's pairwise sum (DOUBLE_pairwise_sum, blocks of 128, 8 accumulators) */
static double pw_sum(const double *a, int n) {
    if (n < 8) {
        double res = -0.0;
        int i;
        for (i = 0; i < n; i++) res += a[i];
        return res;
    } else if (n <= 128) {
        double r[8], res;
        int i, j;
        for (j = 0; j < 8; j++) r[j] = a[j];
        for (i = 8; i < n - (n % 8); i += 8)
            for (j = 0; j < 8; j++) r[j] += a[i + j];
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++) res += a[i];
        return res;
    } else {
        int n2 = n / 2;
        n2 -= n2 % 8;
        return pw_sum(a, n2) + pw_sum(a + n2, n - n2);
    }
}

/* np.add.reduce of one row (the identity 0 plus the pairwise sum) */
static double row_sum(const double *a, int n) { return 0.0 + pw_sum(a, n); }

static int all_finite(const double *x, int n) {
    int i;
    for (i = 0; i < n; i++) if (!isfinite(x[i])) return 0;
    return 1;
}

/* np.maximum.reduce: NaN if any entry is NaN */
static double max_reduce(const double *a, int n) {
    double r = a[0];
    int i;
    for (i = 0; i < n; i++) {
        if (a[i] != a[i]) return a[i];
        if (a[i] > r) r = a[i];
    }
    return r;
}

/* the order of np.argsort(-v, kind="stable"): a before b (NaN last, ties by index) */
static int before(double a, double b) { return a > b || (b != b && a == a); }

/* ---- life cycle ----------------------------------------------------------------------- */

DM_API void qk_free(qk_plan *P) {
    if (!P) return;
    free(P->me); free(P->yy); free(P->e); free(P->tmp); free(P->ax); free(P->axr);
    free(P->scr);
    free(P->taken);
    free(P);
}

/* the plan over the model dm: iv[IV_COUNT] sizes and switches, dv[DV_COUNT] constants, pv[i]
 * the arrays (P_*), psz[i] their numbers of elements (checked against the sizes); gemv / dot
 * numpy's BLAS or NULL. *err: 0, or -(1 + i) for the array i of a wrong size, -100 out of
 * memory, -101 a model of other sizes, -102 wrong counts */
DM_API qk_plan *qk_new(dm_model *dm, const int *iv, int niv, const double *dv, int ndv,
                       void **pv, const int64_t *psz, int npv, qk_gemv_fn gemv, qk_dot_fn dot,
                       int *err) {
    qk_plan *P;
    int64_t want[P_COUNT];
    int i, nsg;
    *err = 0;
    if (niv != IV_COUNT || ndv != DV_COUNT || npv != P_COUNT) { *err = -102; return NULL; }
    P = (qk_plan *)calloc(1, sizeof(qk_plan));
    if (!P) { *err = -100; return NULL; }
    P->dm = dm; P->gemv = gemv; P->dot = dot;
    P->n = iv[IV_N]; P->m = iv[IV_M]; P->N = iv[IV_NH]; P->q = iv[IV_Q]; P->nv = iv[IV_NV];
    P->nt = iv[IV_NT]; P->nx = iv[IV_NX]; P->nsd = iv[IV_NSD]; P->nrows = iv[IV_NROWS];
    P->nsig = iv[IV_NSIG]; P->ndu = iv[IV_NDU]; P->n_o = iv[IV_NO]; P->soft = iv[IV_SOFT];
    P->screens = iv[IV_SCREENS]; P->keep = iv[IV_KEEP];
    P->n_od = P->n_o;
    P->feas_tol = dv[DV_FEAS_TOL]; P->du_weight = dv[DV_DU_WEIGHT]; P->o_clip = dv[DV_O_CLIP];
    P->screen_slack = dv[DV_SCREEN_SLACK]; P->primal_tol = dv[DV_PRIMAL_TOL];
    P->time_floor = dv[DV_TIME_FLOOR]; P->tn0 = dv[DV_TN0];
    P->nb = P->nrows + P->nsig + P->ndu;
    P->nz = P->n + P->n_o + 2 * P->m + 1;
    P->npost = 2 * P->nrows + P->N * P->q + P->m;
    P->mt = P->nx + P->nb;
    P->na = P->nrows + P->nsig;
    if (P->n < 1 || P->m < 1 || P->N < 1 || P->nv != P->N * P->m || P->q < 0 || P->nt < 0
        || P->nsd < 0 || P->nsd > 2 || P->nx != P->nv + P->nt + P->nsd || P->nrows < 0
        || P->nsig < 0 || P->ndu < 2 * P->m || P->n_o < 0 || P->keep < 0
        || (P->nt && P->nsig % P->nt) || dm->qp.n != P->nx || dm->qp.m != P->mt
        || dm->qp.ms != P->nx) {
        free(P); *err = -101; return NULL;
    }
    want[P_ZM] = (int64_t)(P->nb + P->m) * P->nz;
    want[P_Z] = P->nz;
    want[P_ZB] = P->nb + P->m;
    want[P_B] = P->nb;
    want[P_F] = P->nx;
    want[P_POST] = (int64_t)P->npost * (P->nx + P->n);
    want[P_XZ] = P->nx + P->n;
    want[P_PO] = P->npost;
    want[P_MC] = (int64_t)(P->nrows + P->N) * P->N;
    want[P_P0] = (int64_t)P->n * P->n;
    want[P_A] = (int64_t)P->nb * P->nx;
    want[P_BUP] = P->mt;
    want[P_ROWS_I] = P->nrows;
    want[P_RS] = P->nrows;
    want[P_TN] = P->ndu;
    want[P_X] = P->nx;
    want[P_LAM] = P->mt;
    want[P_PHI] = P->N;
    want[P_S] = P->nrows;
    want[P_U] = P->m;
    want[P_START] = P->mt;
    want[P_START_X] = P->nx;
    want[P_REF] = P->nx;
    want[P_SC] = 8;
    want[P_IO] = 8;
    for (i = 0; i < P_COUNT; i++)
        if (psz[i] != want[i] || !pv[i]) { free(P); *err = -(1 + i); return NULL; }
    P->Zm = pv[P_ZM]; P->z = pv[P_Z]; P->zb = pv[P_ZB]; P->b = pv[P_B]; P->f = pv[P_F];
    P->Post = pv[P_POST]; P->xz = pv[P_XZ]; P->post = pv[P_PO]; P->mc = pv[P_MC];
    P->P0 = pv[P_P0]; P->A = pv[P_A]; P->bup = pv[P_BUP]; P->rows_i = pv[P_ROWS_I];
    P->rs = pv[P_RS]; P->tn = pv[P_TN]; P->x = pv[P_X]; P->lam = pv[P_LAM];
    P->phi = pv[P_PHI]; P->s = pv[P_S]; P->u = pv[P_U]; P->start = pv[P_START];
    P->start_x = pv[P_START_X]; P->ref = pv[P_REF]; P->sc = pv[P_SC]; P->io = pv[P_IO];
    for (i = 0; i < P->nrows; i++)
        if (P->rows_i[i] < 0 || P->rows_i[i] >= P->n_o) { free(P); *err = -(1 + P_ROWS_I); return NULL; }
    nsg = P->nt ? P->nsig / P->nt : 0;
    P->me = (double *)malloc(sizeof(double) * (size_t)(P->nrows + P->N));
    P->yy = (double *)malloc(sizeof(double) * (size_t)(P->N * P->q + 1));
    P->e = (double *)malloc(sizeof(double) * (size_t)(P->N + P->m));
    P->tmp = (double *)malloc(sizeof(double) * (size_t)(P->n + P->m));
    P->ax = (double *)malloc(sizeof(double) * (size_t)(P->na + 1));
    P->axr = (double *)malloc(sizeof(double) * (size_t)(P->na + 1));
    P->scr = (int *)malloc(sizeof(int) * (size_t)(P->mt + 1));
    P->taken = (unsigned char *)malloc((size_t)nsg + 1);
    if (!P->me || !P->yy || !P->e || !P->tmp || !P->ax || !P->axr || !P->scr || !P->taken) {
        qk_free(P); *err = -100; return NULL;
    }
    return P;
}

/* o's part of the input vector (the design's rows; the extra rows' bounds after it are
 * constant): the size _qp_kernel.solve checks o against; 0, or -1 if out of range */
DM_API int qk_set_nod(qk_plan *P, int n_od) {
    if (n_od < 0 || n_od > P->n_o) return -1;
    P->n_od = n_od;
    return 0;
}

/* ---- DaqpBackend.solve's parts -------------------------------------------------------- */

/* _epigraph_rows: each epigraph block of the working set `sense` (workspace indices) with a
 * row in it reduced to its row of the largest A_i x - b_i at start_x (np.argmax: the first of
 * equal ones, a NaN first) */
static void epigraph_rows(qk_plan *P, int *sense) {
    int a, j, nsg, r0 = P->nrows, nx = P->nx;
    double *res = P->ax; /* (a temporary here) */
    if (!P->nt || !P->nsig) return;
    nsg = P->nsig / P->nt;
    mv(P, P->A + (size_t)r0 * nx, P->nsig, nx, P->start_x, res);
    for (j = 0; j < P->nsig; j++) res[j] -= P->b[r0 + j];
    for (a = 0; a < P->nt; a++) {
        int on = 0, best = 0;
        int *blk = sense + nx + r0 + a * nsg;
        const double *v = res + a * nsg;
        for (j = 0; j < nsg; j++) on |= blk[j] & QK_ACTIVE;
        if (!on) continue;
        for (j = 1; j < nsg; j++) {
            if (v[best] != v[best]) break;
            if (v[j] != v[j] || v[j] > v[best]) best = j;
        }
        for (j = 0; j < nsg; j++) blk[j] &= ~(QK_ACTIVE | QK_LOWER);
        blk[best] |= QK_ACTIVE;
    }
}

/* _screen_rows + model.screen: mark DAQP_IMMUTABLE the envelope rows with A_i ref - b_i <
 * -screen_slack and in each epigraph block the rows after its keep largest, but those in the
 * working set DAQP starts from (or marked already); their workspace indices in P->scr. ar:
 * A[:na] ref (the product numpy forms, computed by the caller or kept from the last check) */
static int screen_rows(qk_plan *P, const double *ar) {
    int *ws = P->dm->work.sense;
    double *v = P->ax;
    int i, a, j, k, ns = 0, nx = P->nx, nr = P->nrows, nsg;
    for (i = 0; i < P->na; i++) v[i] = ar[i] - P->b[i];
    for (i = 0; i < nr; i++) {
        int id = nx + i;
        if (v[i] < -P->screen_slack && !(ws[id] & (QK_ACTIVE | QK_IMMUTABLE))) {
            ws[id] |= QK_IMMUTABLE;
            P->scr[ns++] = id;
        }
    }
    if (!P->nt || !P->nsig) return ns;
    nsg = P->nsig / P->nt;
    if (P->keep >= nsg) return ns;
    for (a = 0; a < P->nt; a++) {
        const double *vb = v + nr + a * nsg;
        int i0 = nx + nr + a * nsg;
        memset(P->taken, 0, (size_t)nsg);
        for (k = 0; k < P->keep; k++) {
            int best = -1;
            for (j = 0; j < nsg; j++)
                if (!P->taken[j] && (best < 0 || before(vb[j], vb[best]))) best = j;
            P->taken[best] = 1;
        }
        for (j = 0; j < nsg; j++) {
            int id = i0 + j;
            if (P->taken[j] || (ws[id] & (QK_ACTIVE | QK_IMMUTABLE))) continue;
            ws[id] |= QK_IMMUTABLE;
            P->scr[ns++] = id;
        }
    }
    return ns;
}

static int daqp_once(qk_plan *P, int *iter, double *t) {
    DAQPResult res;
    memset(&res, 0, sizeof(res));
    res.x = P->x;
    res.lam = P->lam;
    daqp_solve(&res, &P->dm->work);
    *iter = res.iter;
    *t = res.solve_time;
    return res.exitflag;
}

/* ---- the solve -------------------------------------------------------------------------- */

/* One solve from the input vector z that Python wrote (x0, o_ext, u_prev, du_max, 1), start[] /
 * start_x[] / ref[] as the flags say, lim the backup's screening bound (QK_SCREEN_CHECK). On
 * return (QK_FAILED and after): io = [DAQP's flag, iterations, rows left out at the end, DAQP
 * solves, status soft]; sc = [worst row, rate excess, slack fraction, cost bound, solve time,
 * plan slack (NaN: none)]; x, lam DAQP's; phi, s, u of the solution (QK_OK). */
DM_API int qk_solve(qk_plan *P, int flags, double lim) {
    dm_model *dm = P->dm;
    DAQPSettings *st = dm->work.settings;
    const int has_u = flags & QK_HAS_U, has_dm = flags & QK_HAS_DM;
    int i, k, flag, it, it1, nscr = 0, solves = 1, mask = DAQP_UPDATE_v | DAQP_UPDATE_d;
    int n = P->n, m = P->m, N = P->N, nx = P->nx, nr = P->nrows, nb = P->nb, nv = P->nv;
    double t, t1, *b = P->b, *x = P->x;
    const double *z = P->z, *x0 = P->z, *up = P->z + n + P->n_o, *dmx = up + m;
    double sd = 0.0, du_ex = 0.0, smax, worst;

#ifdef QK_PROFILE
    double prof_t0 = qk_now();
    memset(qk_prof_t, 0, sizeof(qk_prof_t));
#endif
    /* Formulation.load's test and update_loaded */
    if (!isfinite(vdot(P, z, z, P->nz))) return QK_NOT_FINITE;
    mv(P, P->Zm, nb + m, P->nz, z, P->zb);
    for (i = 0; i < nb; i++) b[i] = P->zb[i] > P->o_clip ? P->o_clip : P->zb[i]; /* np.minimum */
    if (!has_u) for (i = 0; i < m; i++) P->f[i] = 0.0;
    else if (P->du_weight > 0) for (i = 0; i < m; i++) P->f[i] = P->zb[nb + i];
    if (!(has_u && has_dm)) for (i = nr + P->nsig; i < nb; i++) b[i] = P->o_clip;
    if ((flags & QK_SCREEN_CHECK) && nr) { /* GCMPC._solve_on: form.b_env.min() < -lim */
        double lo = b[0]; /* np.min: NaN if any is NaN (then not screened) */
        for (i = 0; i < nr; i++) {
            if (b[i] != b[i]) { lo = b[i]; break; }
            if (b[i] < lo) lo = b[i];
        }
        if (lo < -lim) return QK_SCREENED;
    }
    /* DaqpBackend.solve: the bounds, the working set, the update */
    memcpy(P->bup + nx, b, sizeof(double) * (size_t)nb);
    memcpy(dm->f, P->f, sizeof(double) * (size_t)nx);
    memcpy(dm->bup + nx, b, sizeof(double) * (size_t)nb);
    if (flags & QK_SENSE) {
        memcpy(dm->sense, P->start, sizeof(int) * (size_t)P->mt);
        if (flags & QK_EPIGRAPH) epigraph_rows(P, dm->sense);
        mask |= DAQP_UPDATE_sense;
    }
    dm->qp.sense = dm->sense;
    PROF(0);
    daqp_update_ldp(mask, &dm->work, &dm->qp);
    PROF(1);
    if (flags & QK_REF_LAST) { /* the last solution: its product kept from the check */
        if (P->axr_valid) {
            nscr = screen_rows(P, P->axr);
        } else if (all_finite(x, nx)) {
            mv(P, P->A, P->na, nx, x, P->axr);
            nscr = screen_rows(P, P->axr);
        }
    } else if (flags & QK_REF) {
        const double *ref = (flags & QK_REF_STARTX) ? P->start_x : P->ref;
        if (all_finite(ref, nx)) {
            mv(P, P->A, P->na, nx, ref, P->axr);
            nscr = screen_rows(P, P->axr);
        }
    }
    PROF(2);
    P->axr_valid = 0; /* (x[] changes) */
    flag = daqp_once(P, &it, &t);
    PROF(3);
    P->io[2] = 0;
    if (nscr) { /* _check_screened */
        int limit = 0, limit_set = 0;
        double tlim = 0.0;
        while ((flag == 1 || flag == 2) && all_finite(x, nx)) {
            int kept = 0, viol = 0;
            mv(P, P->A, P->na, nx, x, P->axr);
            for (k = 0; k < nscr; k++) {
                int id = P->scr[k];
                if (P->axr[id - nx] - b[id - nx] > P->primal_tol) {
                    dm->work.sense[id] &= ~QK_IMMUTABLE;
                    viol++;
                } else {
                    P->scr[kept++] = id;
                }
            }
            nscr = kept;
            if (!viol) {
                P->axr_valid = 1; /* the product at the final x: the next screening's */
                break;
            }
            if (!limit_set) {
                limit = st->iter_limit;
                tlim = st->time_limit;
                limit_set = 1;
            }
            st->iter_limit = limit - it > 1 ? limit - it : 1;
            if (tlim > 0.0) {
                double left = tlim - t;
                st->time_limit = P->time_floor > left ? P->time_floor : left;
            }
            P->axr_valid = 0;
            flag = daqp_once(P, &it1, &t1);
            it += it1;
            t += t1;
            solves++;
        }
        if (limit_set) {
            st->iter_limit = limit;
            st->time_limit = tlim;
        }
        for (k = 0; k < nscr; k++) dm->work.sense[P->scr[k]] &= ~QK_IMMUTABLE;
        P->io[2] = nscr;
    }
    P->io[0] = flag;
    P->io[1] = it;
    P->io[3] = solves;
    P->io[4] = 0;
    P->sc[4] = t;
    P->sc[5] = NAN;
    PROF(4);
    if (!(flag == 1 || flag == 2) || !all_finite(x, nx)) return QK_FAILED;

    /* GCMPC._finish: Post [x; x0] = [Cw w; A_env x; y; u0] */
    memcpy(P->xz, x, sizeof(double) * (size_t)nx);
    memcpy(P->xz + nx, x0, sizeof(double) * (size_t)n);
    mv(P, P->Post, P->npost, nx + n, P->xz, P->post);
    {
        const double *cw = P->post, *aenv = P->post + nr, *y = P->post + 2 * nr;
        const double *u0 = P->post + 2 * nr + N * P->q, *w = x;
        double *s = P->s, *me = P->me, *e = P->e;
        if (P->q) { /* phi_k = ||y_k||: the squares, numpy's row sums, the square root */
            for (i = 0; i < N * P->q; i++) P->yy[i] = y[i] * y[i];
            for (k = 0; k < N; k++) P->phi[k] = sqrt(row_sum(P->yy + (size_t)k * P->q, P->q));
        } else {
            for (k = 0; k < N; k++) P->phi[k] = 0.0;
        }
        mv(P, P->mc, nr + N, N, P->phi, me);
        if (P->soft) /* the native soft rows' slacks: np.maximum(A_env x - b_env, 0) */
            for (i = 0; i < nr; i++) {
                double v = aenv[i] - b[i];
                s[i] = (v >= 0.0 || v != v) ? v : 0.0;
            }
        if (nr) { /* the a-posteriori check: Cw w + rs coef phi - b_env [- s] <= feas_tol */
            worst = 0.0;
            for (i = 0; i < nr; i++) {
                double v = cw[i] + me[i];
                v -= b[i];
                if (P->soft) v -= s[i];
                if (i == 0 || v > worst || v != v) worst = v;
                if (v != v) break;
            }
            P->sc[0] = worst;
            if (!(worst <= P->feas_tol)) return QK_CHECK_ROWS;
        }
        for (i = 0; i < m; i++) P->u[i] = u0[i];
        if (P->nsd && has_dm) sd = (0.0 > x[nv + P->nt]) ? 0.0 : x[nv + P->nt];
        if (has_dm) { /* the rate rows, normalized as in the formulation */
            double nviol;
            if (m == 1) {
                double ex = fabs(P->u[0] - up[0]) - dmx[0];
                du_ex = (ex == ex) ? ((0.0 > ex) ? 0.0 : ex) : 0.0;
                nviol = isfinite(ex) ? ex / P->tn0 - sd : 0.0;
            } else {
                int any = 0;
                double mx = 0.0, mq = 0.0;
                for (i = 0; i < m; i++) {
                    double ex = fabs(P->u[i] - up[i]) - dmx[i];
                    if (!isfinite(ex)) continue;
                    if (!any || ex > mx) mx = ex;
                    if (!any || ex / P->tn[i] > mq) mq = ex / P->tn[i];
                    any = 1;
                }
                du_ex = any ? ((0.0 > mx) ? 0.0 : mx) : 0.0;
                nviol = any ? mq - sd : 0.0;
            }
            P->sc[1] = du_ex;
            if (nviol > P->feas_tol) return QK_CHECK_RATE;
        }
        smax = (P->soft && nr) ? max_reduce(s, nr) : 0.0;
        if (sd > smax) smax = sd;
        P->io[4] = smax > P->feas_tol;
        P->sc[2] = 0.0;
        if (P->io[4]) { /* GCMPC._slack_fraction */
            double out = 0.0;
            if (P->soft && nr) {
                for (i = 0; i < nr; i++) {
                    double bound = fabs(z[n + P->rows_i[i]]), frac;
                    if (!(bound > 0)) bound = 1.0;
                    frac = s[i] / P->rs[i] / bound;
                    if (!isfinite(bound)) frac = 0.0;
                    if (i == 0 || frac > out || frac != frac) out = frac;
                    if (frac != frac) break;
                }
            }
            if (du_ex > 0 && has_dm) {
                double d = dmx[0], qq;
                for (i = 1; i < m; i++) if (dmx[i] < d) d = dmx[i];
                qq = d > 0 ? du_ex / d : du_ex;
                if (qq > out) out = qq;
            }
            P->sc[2] = out;
        }
        /* the cost bound: x0' P0 x0 + ||cost_coef phi + ||w_k|| ||^2 [+ du_weight du'du] */
        for (k = 0; k < N; k++) {
            if (m == 1) {
                e[k] = me[nr + k] + fabs(w[k]);
            } else {
                for (i = 0; i < m; i++) P->tmp[i] = w[k * m + i] * w[k * m + i];
                e[k] = me[nr + k] + sqrt(row_sum(P->tmp, m));
            }
        }
        vm(P, P->P0, n, n, x0, P->tmp);
        {
            double cb = vdot(P, P->tmp, x0, n) + vdot(P, e, e, N);
            if (has_u && P->du_weight > 0) {
                if (m == 1) {
                    double du0 = P->u[0] - up[0];
                    cb += P->du_weight * (du0 * du0);
                } else {
                    for (i = 0; i < m; i++) P->tmp[i] = P->u[i] - up[i];
                    cb += P->du_weight * (0.0 + vdot(P, P->tmp, P->tmp, m));
                }
            }
            P->sc[3] = cb;
        }
        if (P->nsd == 2) {
            double v = x[nv + P->nt + 1];
            P->sc[5] = (0.0 > v) ? 0.0 : v;
        }
    }
    PROF(5);
    return QK_OK;
}

#ifdef QK_PYTHON
/* ---- the per-solve call as a Python function (module _qp_kernel) ------------------------
 * solve(plan, flags, lim, x0, o, u_prev, du_max): the input vector's parts written from the
 * four arrays (1-D float64, as Python checked them; u_prev / du_max None: zeros, and
 * QK_HAS_U / QK_HAS_DM not set), then qk_solve (the GIL released, as ctypes does); its code.
 * What ctypes' call and Python's four slice writes did (daqp_c.py compiles this part where
 * Python's headers are found; DaqpBackend falls back to them otherwise). */
/* src (1-D, float64) into dst[0:n] (n: the part's size) */
static int qk_py_put(PyObject *src, double *dst, Py_ssize_t n) {
    Py_buffer b;
    Py_ssize_t i, len, st;
    if (PyObject_GetBuffer(src, &b, PyBUF_STRIDES | PyBUF_FORMAT) < 0) return -1;
    len = b.ndim == 1 ? b.shape[0] : -1;
    if (b.ndim != 1 || b.itemsize != 8 || !b.format || strcmp(b.format, "d") != 0
        || len != n) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "qp_kernel: an input of another size or type");
        return -1;
    }
    st = b.strides[0];
    if (st == 8) memcpy(dst, b.buf, sizeof(double) * (size_t)len);
    else for (i = 0; i < len; i++) dst[i] = *(const double *)((const char *)b.buf + i * st);
    PyBuffer_Release(&b);
    return 0;
}

static PyObject *qk_py_solve(PyObject *self, PyObject *const *a, Py_ssize_t na) {
    qk_plan *P;
    int flags, code, i;
    double lim, *up;
    (void)self;
    if (na != 7) {
        PyErr_SetString(PyExc_TypeError, "solve(plan, flags, lim, x0, o, u_prev, du_max)");
        return NULL;
    }
    P = (qk_plan *)PyLong_AsVoidPtr(a[0]);
    flags = (int)PyLong_AsLong(a[1]);
    lim = PyFloat_AsDouble(a[2]);
    if (PyErr_Occurred()) return NULL;
    if (!P) {
        PyErr_SetString(PyExc_ValueError, "qp_kernel.solve: no plan (NULL)");
        return NULL;
    }
    up = P->z + P->n + P->n_o;
    if (qk_py_put(a[3], P->z, P->n) || qk_py_put(a[4], P->z + P->n, P->n_od)) return NULL;
    if (a[5] == Py_None) {
        for (i = 0; i < P->m; i++) up[i] = 0.0;
    } else {
        if (qk_py_put(a[5], up, P->m)) return NULL;
        flags |= QK_HAS_U;
    }
    if (a[6] == Py_None) {
        for (i = 0; i < P->m; i++) up[P->m + i] = 0.0;
    } else {
        if (qk_py_put(a[6], up + P->m, P->m)) return NULL;
        flags |= QK_HAS_DM;
    }
    Py_BEGIN_ALLOW_THREADS
    code = qk_solve(P, flags, lim);
    Py_END_ALLOW_THREADS
    return PyLong_FromLong(code);
}

static PyMethodDef qk_py_methods[] = {
    {"solve", (PyCFunction)(void (*)(void))qk_py_solve, METH_FASTCALL,
     "solve(plan, flags, lim, x0, o, u_prev, du_max) -> qk_solve's code"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef qk_py_module = {PyModuleDef_HEAD_INIT, "_qp_kernel", NULL, -1,
                                          qk_py_methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__qp_kernel(void) { return PyModule_Create(&qk_py_module); }
#endif
