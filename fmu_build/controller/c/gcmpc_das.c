/*
 * gcmpc_das.c - the per-step algorithm of the GCMPC DAS (gcmpc_fmu/das.py GCMPCController.step
 * with its library calls gcmpc_fmu/gcmpc/mpc.py GCMPC.solve / fallback, formulation.py
 * Formulation.update and backend_daqp.py DaqpBackend.solve), line for line over the exported
 * data (gcmpc_das_data.h). The Python backup solver (Clarabel) has no C counterpart: a failed
 * DAQP solve takes the saturated fallback, as the Python controller with backup=None.
 */
#if !defined(_POSIX_C_SOURCE)
#define _POSIX_C_SOURCE 200809L
#endif
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "api.h"
#include "utils.h" /* daqp_update_ldp */
#include "gcmpc_das.h"

#define NX0 6 /* augmented state [vy_ref, r_ref, delta_ref, vy, r, 1] */
#define SENSE_ACTIVE 1
#define SENSE_LOWER 2
#define SENSE_IMMUTABLE 4 /* DAQP: never added to the working set (the row screening) */
#define SENSE_SOFT 8
#define SENSE_SLACK_FIXED 32 /* DAQP: a soft row in the working set with its slack at zero */

typedef struct {
    DAQPWorkspace *work; /* NULL: not set up (the Python backend's model is None) */
    DAQPProblem qp;
    double *f, *bup, *x, *lam, *o_rows, *s, *vf, *phi, *tmp;
    double *start_x;   /* the variables the handed-over working set was the optimum of */
    int *base_sense, *start, *setup_sense;
    /* the row screening (DaqpBackend._screen): the rows of this solve marked DAQP_IMMUTABLE
     * (workspace indices), their count; ax: A_i x at the last solution for the envelope and
     * epigraph rows (the a-posteriori check, the soft residuals, the next solve's reference) */
    int *scr, nscr;
    double *ax, *vref;
    double *mu_save; /* DAQP's M u buffer, set aside (work->Mu = NULL: products of unmarked
                      * rows only); put back before the workspace is freed */
    /* each row's nonzero columns [lo, hi) of A's envelope rows, Cw, coef_rs and Yv (gcmpc_das_new,
     * from the data; A: all mr rows): their products skip the exact zeros outside (dot_span) */
    int *span_A, *span_Cw, *span_cr, *span_Yv;
    int lam_ok;        /* the last solve succeeded: lam is its working set */
    int start_pending; /* a working set handed over from another design */
    int start_x_ok;    /* start_x holds them */
    int restart;       /* set up, but the next solve starts from the base working set (reset) */
    int refused;       /* DAQP refused its set-up: not tried again (GCMPCController.setup_refused;
                        * kept by gcmpc_das_reset) */
} design_rt;

struct gcmpc_das {
    const gcmpc_das_data *D;
    design_rt *rt;
    double xref[2];
    int has_u_prev;
    double u_prev;
    int has_delta_prev;
    double delta_prev;
    int last; /* design of the previous solve (-1: none) */
    double deadline;
    int clock;
    double time_limit; /* DAQP's own time limit [s] (0: none), from the deadline and clock */
    long setups;       /* DAQP workspaces set up (allocated, factorized) since gcmpc_das_new */
    long cold_restarts; /* failed warm solves re-solved from the base working set (reset: 0) */
};

/* one solve's answer (the Python Solution's fields the controller reads) */
typedef struct {
    double u, cost_bound, slack, du_slack;
    int status, reason, iterations;
} solution;

/* ---- helpers mirroring numpy / Python ----------------------------------------------------- */

static double now(const gcmpc_das *s) {
    struct timespec ts;
    clock_gettime(s->clock == GCMPC_DAS_CLOCK_WALL ? CLOCK_MONOTONIC : CLOCK_THREAD_CPUTIME_ID,
                  &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* numpy.interp for a scalar x on increasing xp */
static double interp(double x, const double *xp, const double *fp, int n) {
    int lo, hi;
    if (x < xp[0]) return fp[0];
    if (x > xp[n - 1]) return fp[n - 1];
    if (x == xp[n - 1]) return fp[n - 1];
    lo = 0;
    hi = n - 1; /* xp[lo] <= x < xp[hi] */
    while (hi - lo > 1) {
        int mid = lo + (hi - lo) / 2;
        if (xp[mid] <= x) lo = mid; else hi = mid;
    }
    if (xp[lo] == x) return fp[lo];
    {
        double slope = (fp[lo + 1] - fp[lo]) / (xp[lo + 1] - xp[lo]);
        double r = slope * (x - xp[lo]) + fp[lo];
        if (isnan(r)) {
            r = slope * (x - xp[lo + 1]) + fp[lo + 1];
            if (isnan(r) && fp[lo] == fp[lo + 1]) r = fp[lo];
        }
        return r;
    }
}

static double clampd(double x, double lo, double hi) { /* Python min(max(x, lo), hi) */
    double y = (lo > x) ? lo : x;
    return (hi < y) ? hi : y;
}

/* gcmpc_fmu.schedule.nearest_index (bisect_left, ties to the lower index) */
static int nearest_index(const double *g, int n, double x) {
    int lo = 0, hi = n;
    while (lo < hi) {
        int mid = (lo + hi) / 2;
        if (g[mid] < x) lo = mid + 1; else hi = mid;
    }
    if (lo == 0) return 0;
    if (lo == n) return n - 1;
    return (g[lo] - x < x - g[lo - 1]) ? lo : lo - 1;
}

static double dot(const double *a, const double *b, int n) {
    double acc = 0.0;
    int i;
    for (i = 0; i < n; i++) acc += a[i] * b[i];
    return acc;
}

/* dot over the columns [sp[0], sp[1]) of a row whose other entries are exact zeros: the same
 * sum as dot(a, b, n), bit for bit, for finite b (the sequential sum from +0.0 is never -0, so
 * a +-0 term changes nothing); the callers use dot for a b that may not be finite */
static double dot_span(const double *a, const double *b, const int *sp) {
    double acc = 0.0;
    int i;
    for (i = sp[0]; i < sp[1]; i++) acc += a[i] * b[i];
    return acc;
}

static int all_finite(const double *x, int n) {
    int i;
    for (i = 0; i < n; i++) if (!isfinite(x[i])) return 0;
    return 1;
}

/* the spans of dot_span of the rows x cols matrix M into sp (2 ints per row) */
static void row_spans(const double *M, int rows, int cols, int *sp) {
    int i;
    for (i = 0; i < rows; i++) {
        const double *m = M + (size_t)i * cols;
        int lo = 0, hi = cols;
        while (lo < cols && m[lo] == 0.0) lo++;
        while (hi > lo && m[hi - 1] == 0.0) hi--;
        sp[2 * i] = lo;
        sp[2 * i + 1] = hi;
    }
}

static double F_bar(const gcmpc_das_data *D, double alpha) {
    return interp(alpha, D->tire_alpha, D->tire_F_bar, D->n_tire);
}

static double inverse_F_bar(const gcmpc_das_data *D, double F) {
    double a = fabs(F);
    double mag = interp(a < D->F_bar_max ? a : D->F_bar_max, D->inv_force, D->inv_alpha, D->n_inv);
    double sg = (F > 0) ? 1.0 : ((F < 0) ? -1.0 : 0.0);
    return -sg * mag;
}

static double rate_step(const gcmpc_das *s, double vx) {
    const gcmpc_das_data *D = s->D;
    double lim;
    if (!D->rate_on) return INFINITY;
    if (!isfinite(vx)) {
        int i;
        lim = D->rate_max[0];
        for (i = 1; i < D->n_rate; i++) if (D->rate_max[i] < lim) lim = D->rate_max[i];
    } else {
        lim = interp(fabs(vx), D->rate_vx, D->rate_max, D->n_rate);
    }
    return D->rate_fraction * lim * D->Ts;
}

static double r_max_at(const gcmpc_das_design *g, const gcmpc_das_data *D, double vx) {
    double base = g->mu_min * D->g / vx;
    if (g->r_factor != 1.0) base *= g->r_factor;
    return base;
}

/* EnvelopeConstraints.o_at(vx, dv): the normalized bounds valid over [vx - dv, vx + dv]: the
 * slip rows at the low end (max(vx - dv, vx / 2)), the yaw rows at the high end, the window rows
 * at the end where their bound is smallest */
static void o_at(const gcmpc_das_design *g, const gcmpc_das_data *D, double vx, double *o) {
    double v_lo = vx, v_hi = vx, sl, rm, u = g->Fyf_max / D->force_scale, raw[8];
    int i;
    if (D->dv > 0.0) {
        v_lo = vx - D->dv;
        if (!(v_lo >= 0.5 * vx)) v_lo = 0.5 * vx;
        v_hi = vx + D->dv;
    }
    sl = v_lo * tan(g->alpha_r_max);
    rm = r_max_at(g, D, v_hi);
    raw[0] = sl; raw[1] = sl; raw[2] = rm; raw[3] = rm; raw[4] = u; raw[5] = u;
    if (g->window_on) {
        double th = tan(g->win_hi), tl = -tan(g->win_lo);
        raw[6] = (th >= 0.0 ? v_lo : v_hi) * th;
        raw[7] = (tl >= 0.0 ? v_lo : v_hi) * tl;
    }
    for (i = 0; i < g->nr; i++) o[i] = raw[i] / g->row_scale[i];
}

/* beta_f = atan((vy + a r) / vx) [rad] at the fraction `at` of the step towards the design
 * model's nominal next state under the force u (GCMPCController._beta_mid) */
static double beta_at(const gcmpc_das_data *D, const gcmpc_das_design *g, const double *x0,
                      double u, double vx, double at) {
    double vy1 = dot(g->F3, x0, g->n) + g->G3 * u, r1 = dot(g->F4, x0, g->n) + g->G4 * u;
    double vy = x0[3] + at * (vy1 - x0[3]), r = x0[4] + at * (r1 - x0[4]);
    return atan((vy + D->a * r) / vx);
}

/* the front slip's reference under the planned force u [scaled]: the measured beta_f ("start")
 * or atan((c0 + c1 u) / vx), the mid-step prediction (GCMPCController._mid_coefficients) */
typedef struct { int mid; double beta_f, c0, c1, vx; } beta_ref_fn;

static double beta_of(const beta_ref_fn *b, double u) {
    return b->mid ? atan((b->c0 + b->c1 * u) / b->vx) : b->beta_f;
}

/* _force_bound's end: the force [scaled] whose angle is delta_e, the fixed point
 * u = F_bar(beta(u) - delta_e) cos(delta_e) / s_F ("start": F_bar(beta_f - delta_e) / s_F) */
static double force_end(const gcmpc_das_data *D, const beta_ref_fn *b, double delta_e,
                        double u_start, double *slip) {
    double k = (b->mid ? cos(delta_e) : 1.0) / D->force_scale, a_inv = D->alpha_inv_max;
    double a = beta_of(b, u_start) - delta_e, f = 0.0;
    int it, n = b->mid ? 5 : 1;
    for (it = 0; it < n; it++) {
        double a_next;
        int done;
        f = F_bar(D, clampd(a, -a_inv, a_inv)) * k;
        a_next = beta_of(b, f) - delta_e;
        done = fabs(a_next - a) < 1e-10;
        a = a_next;
        if (done) break;
    }
    *slip = a;
    return f;
}

/* ---- life cycle -------------------------------------------------------------------------- */

static void free_work(design_rt *r) {
    if (r->work) {
        if (r->mu_save) r->work->Mu = r->mu_save;
        r->mu_save = NULL;
        free_daqp_workspace(r->work);
        free_daqp_ldp(r->work);
        free(r->work);
        r->work = NULL;
    }
}

void gcmpc_das_free(gcmpc_das *s) {
    int d;
    if (!s) return;
    if (s->rt) {
        for (d = 0; d < s->D->n_designs; d++) {
            design_rt *r = &s->rt[d];
            free_work(r);
            free(r->f); free(r->bup); free(r->x); free(r->lam); free(r->o_rows); free(r->s);
            free(r->vf); free(r->phi); free(r->tmp); free(r->start_x);
            free(r->base_sense); free(r->start); free(r->setup_sense);
            free(r->scr); free(r->ax); free(r->vref);
            free(r->span_A); free(r->span_Cw); free(r->span_cr); free(r->span_Yv);
        }
        free(s->rt);
    }
    free(s);
}

gcmpc_das *gcmpc_das_new(const gcmpc_das_data *data) {
    gcmpc_das *s;
    int d, i;
    /* the screening's settings as DaqpBackend validates them (export: the same check) */
    if (data->screen_keep < 0 || !(data->screen_slack >= 0.0) || !isfinite(data->screen_slack))
        return NULL;
    for (d = 0; d < data->n_designs; d++) { /* screen_rows keeps a block's rows in 64 bits */
        const gcmpc_das_design *g = &data->designs[d];
        if (data->screen_keep > 0 && g->nt && g->nsig / g->nt > 64) return NULL;
    }
    s = (gcmpc_das *)calloc(1, sizeof(gcmpc_das));
    if (!s) return NULL;
    s->D = data;
    s->rt = (design_rt *)calloc((size_t)data->n_designs, sizeof(design_rt));
    if (!s->rt) { free(s); return NULL; }
    for (d = 0; d < data->n_designs; d++) {
        const gcmpc_das_design *g = &data->designs[d];
        design_rt *r = &s->rt[d];
        int mt = g->nx + g->mr;
        r->f = (double *)malloc(sizeof(double) * (size_t)g->nx);
        r->bup = (double *)malloc(sizeof(double) * (size_t)mt);
        r->x = (double *)calloc((size_t)g->nx, sizeof(double));
        r->start_x = (double *)calloc((size_t)g->nx, sizeof(double));
        r->lam = (double *)calloc((size_t)mt, sizeof(double));
        r->o_rows = (double *)calloc((size_t)g->nrows + 1, sizeof(double));
        r->s = (double *)calloc((size_t)g->nrows + 1, sizeof(double));
        r->vf = (double *)calloc((size_t)g->nv, sizeof(double));
        r->phi = (double *)calloc((size_t)g->N, sizeof(double));
        r->tmp = (double *)calloc((size_t)g->nrows + (size_t)g->N + 8, sizeof(double));
        r->base_sense = (int *)malloc(sizeof(int) * (size_t)mt);
        r->start = (int *)malloc(sizeof(int) * (size_t)mt);
        r->setup_sense = (int *)malloc(sizeof(int) * (size_t)mt);
        r->scr = (int *)malloc(sizeof(int) * ((size_t)mt + 1));
        r->ax = (double *)calloc((size_t)g->mr + 1, sizeof(double));
        r->vref = (double *)calloc((size_t)g->mr + 1, sizeof(double));
        r->span_A = (int *)malloc(sizeof(int) * 2 * ((size_t)g->mr + 1));
        r->span_Cw = (int *)malloc(sizeof(int) * 2 * ((size_t)g->nrows + 1));
        r->span_cr = (int *)malloc(sizeof(int) * 2 * ((size_t)g->nrows + 1));
        r->span_Yv = (int *)malloc(sizeof(int) * 2 * ((size_t)g->N * (size_t)g->q + 1));
        if (!r->f || !r->bup || !r->x || !r->start_x || !r->lam || !r->o_rows || !r->s || !r->vf
            || !r->phi || !r->tmp || !r->base_sense || !r->start || !r->setup_sense || !r->span_A
            || !r->span_Cw || !r->span_cr || !r->span_Yv || !r->scr || !r->ax || !r->vref) {
            gcmpc_das_free(s);
            return NULL;
        }
        row_spans(g->A, g->mr, g->nx, r->span_A);
        row_spans(g->Cw, g->nrows, g->nv, r->span_Cw);
        row_spans(g->coef_rs, g->nrows, g->N, r->span_cr);
        row_spans(g->Yv, g->N * g->q, g->nv, r->span_Yv);
        memcpy(r->f, g->f0, sizeof(double) * (size_t)g->nx);
        for (i = 0; i < g->nx; i++) r->bup[i] = data->daqp_inf;
        for (i = g->nx; i < mt; i++) r->bup[i] = 0.0;
        memcpy(r->base_sense, g->sense, sizeof(int) * (size_t)mt);
    }
    gcmpc_das_reset(s);
    gcmpc_das_set_deadline(s, data->deadline_on ? data->deadline : 0.0, GCMPC_DAS_CLOCK_CPU);
    return s;
}

void gcmpc_das_reset(gcmpc_das *s) {
    int d;
    for (d = 0; d < s->D->n_designs; d++) { /* the workspaces stay; their working sets go */
        design_rt *r = &s->rt[d];
        r->lam_ok = 0;
        r->start_pending = 0;
        r->start_x_ok = 0;
        r->restart = r->work != NULL;
    }
    s->xref[0] = s->xref[1] = 0.0;
    s->has_u_prev = 0;
    s->u_prev = 0.0;
    s->has_delta_prev = 0;
    s->delta_prev = 0.0;
    s->last = -1;
    s->cold_restarts = 0;
}

void gcmpc_das_set_deadline(gcmpc_das *s, double seconds, int clock) {
    int d;
    s->deadline = (isfinite(seconds) && seconds > 0) ? seconds : 0.0;
    s->clock = clock == GCMPC_DAS_CLOCK_WALL ? GCMPC_DAS_CLOCK_WALL : GCMPC_DAS_CLOCK_CPU;
    /* the Python rule (DasSettings.library_settings): DAQP's time limit a fraction of the
     * deadline, per clock; applied to the workspaces already set up too */
    s->time_limit = s->deadline * (s->clock == GCMPC_DAS_CLOCK_WALL ? s->D->time_limit_wall
                                                                   : s->D->time_limit_cpu);
    for (d = 0; d < s->D->n_designs; d++)
        if (s->rt[d].work) s->rt[d].work->settings->time_limit = s->time_limit;
}

double gcmpc_das_restart_limit(const gcmpc_das *s, double t0, double t) {
    double lim;
    if (!(s->deadline > 0)) return s->time_limit; /* no deadline: always, as configured */
    if (!(t < t0 + (1.0 - s->D->restart_room) * s->deadline)) return -1.0;
    lim = t0 + s->D->solvers_end * s->deadline - t;
    if (!(lim >= s->D->time_limit_floor)) lim = s->D->time_limit_floor;
    if (s->time_limit > 0 && s->time_limit < lim) lim = s->time_limit;
    return lim;
}

double gcmpc_das_pivot_tol(const gcmpc_das *s, int design) {
    if (design < 0 || design >= s->D->n_designs || !s->rt[design].work) return NAN;
    return s->rt[design].work->settings->pivot_tol;
}

const char *gcmpc_das_schedule_key(const gcmpc_das *s) { return s->D->schedule_key; }
const char *gcmpc_das_data_sha256(const gcmpc_das *s) { return s->D->data_sha256; }
const gcmpc_das_data *gcmpc_das_exported_data(void) { return &GCMPC_DAS_DATA; }

/* ---- the library's solve (mpc.py) ------------------------------------------------------ */

/* GCMPC._phi: phi_k = ||Yx_k x0 + Yv_k vf|| */
static void phi_of(const gcmpc_das_design *g, const design_rt *r, const double *x0,
                   const double *vf, double *phi) {
    int k, j, fin = all_finite(vf, g->nv);
    for (k = 0; k < g->N; k++) {
        double acc = 0.0;
        if (g->q == 0) { phi[k] = 0.0; continue; }
        for (j = 0; j < g->q; j++) {
            int row = k * g->q + j;
            double y = dot(g->Yx + (size_t)row * g->n, x0, g->n);
            y += fin ? dot_span(g->Yv + (size_t)row * g->nv, vf, r->span_Yv + 2 * row)
                     : dot(g->Yv + (size_t)row * g->nv, vf, g->nv);
            y *= y;
            acc = (j == 0) ? y : acc + y;
        }
        phi[k] = sqrt(acc);
    }
}

/* GCMPC._cost_bound: x0'P0x0 + ||cost_coef phi + wn||^2 [+ du_weight du^2] */
static double cost_bound(const gcmpc_das_data *D, const gcmpc_das_design *g, const double *x0,
                         const double *wn, const double *phi, int has_du, double du) {
    double J = 0.0, ee = 0.0, tmp[NX0];
    int i, k;
    for (i = 0; i < g->n; i++) { /* (x0 @ P0)_i */
        double acc = 0.0;
        for (k = 0; k < g->n; k++) acc += x0[k] * g->P0[(size_t)k * g->n + i];
        tmp[i] = acc;
    }
    J = dot(tmp, x0, g->n);
    for (k = 0; k < g->N; k++) {
        double e = dot(g->cost_coef + (size_t)k * g->N, phi, g->N) + wn[k];
        ee += e * e;
    }
    J += ee;
    if (has_du && D->du_weight > 0) J += D->du_weight * (du * du);
    return J;
}

/* GCMPC._fallback: the saturated feedback -K0 x0 (projected on the rate box and the input
 * rows) with its cost bound */
static void fallback(const gcmpc_das *s, const gcmpc_das_design *g, design_rt *r,
                     const double *x0, const double *o, int has_up, double up, int has_dm,
                     double dm, int status, int reason, int iters, solution *sol) {
    const gcmpc_das_data *D = s->D;
    double kx = dot(g->K0, x0, g->n);
    double u = -kx;
    double *v = r->vf, *wn = r->tmp, *phi = r->phi;
    int k, i;
    if (has_dm && has_up) u = clampd(u, up - dm, up + dm);
    if (g->n_in > 0) { /* GCMPC.saturate, one input: the interval of the input rows */
        double hi = INFINITY, lo = -INFINITY;
        for (i = 0; i < g->n_in; i++) {
            double a = g->in_a[i], b = o[g->in_rows[i]];
            if (a > 0 && b / a < hi) hi = b / a;
            if (a < 0 && b / a > lo) lo = b / a;
        }
        u = (lo > hi) ? 0.5 * (lo + hi) : clampd(u, lo, hi);
    }
    if (!isfinite(u)) u = has_up ? up : 0.0;
    for (k = 0; k < g->nv; k++) v[k] = 0.0;
    v[0] = u + kx;
    for (k = 0; k < g->nv; k++) wn[k] = fabs(v[k] / g->T_diag[k]);
    phi_of(g, r, x0, v, phi);
    sol->u = u;
    sol->status = status;
    sol->reason = reason;
    sol->iterations = iters;
    sol->cost_bound = cost_bound(D, g, x0, wn, phi, has_up, (-kx + v[0]) - up);
    sol->slack = 0.0;
    sol->du_slack = 0.0;
    if (has_up && has_dm) {
        double ex = fabs(u - up) - dm;
        if (isfinite(ex)) sol->du_slack = ex > 0.0 ? ex : 0.0;
    }
}

/* DaqpBackend._setup: a design's DAQP workspace over its problem from the working set `sense`
 * (the base one); its first solve passes the working set it starts from once the soft weights
 * are in (DAQP reads them to start a soft row in its slack state): that solve is then the same
 * whether the set-up ran in gcmpc_das_prepare or in the step. 0, or -100 (out of memory) /
 * -101 (DAQP refused the problem) */
static int setup_work(gcmpc_das *s, const gcmpc_das_design *g, design_rt *r, const int *sense) {
    const gcmpc_das_data *D = s->D;
    int mt = g->nx + g->mr;
    DAQPSettings *settings;
    if (r->refused) return -101; /* refused before: the same data is refused every time */
    memcpy(r->setup_sense, sense, sizeof(int) * (size_t)mt);
    r->work = (DAQPWorkspace *)calloc(1, sizeof(DAQPWorkspace));
    if (!r->work) return -100;
    s->setups++;
    allocate_daqp_settings(r->work);
    settings = r->work->settings; /* DAQP drops (not frees) a caller's block on a failed set-up */
    r->qp.n = g->nx;
    r->qp.m = mt;
    r->qp.ms = g->nx;
    r->qp.H = (c_float *)g->H;
    r->qp.f = r->f;
    r->qp.A = (c_float *)g->A;
    r->qp.bupper = r->bup;
    r->qp.blower = (c_float *)g->blo;
    r->qp.sense = r->setup_sense;
    r->qp.break_points = NULL;
    r->qp.nh = 0;
    r->qp.problem_type = 0;
    if (setup_daqp_main(&r->qp, r->work, NULL, 0) < 0) {
        /* the Python backend raises here; the library turns that into "solver-failed" */
        free(settings);
        free(r->work);
        r->work = NULL;
        r->refused = 1; /* a property of the problem's data: the same refusal every time */
        return -101;
    }
    if (g->soft) daqp_set_soft_weights(r->work, NULL, (c_float *)g->rho, NULL,
                                       (c_float *)g->wsoft);
    if (D->iter_limit > 0) r->work->settings->iter_limit = D->iter_limit;
    /* the Python backend's pivot tolerance: 0 turns DAQP's recursive reordering of the working
     * set off, so that an iteration is one row added or removed (backend_daqp.PIVOT_TOL) */
    r->work->settings->pivot_tol = D->pivot_tol;
    /* with the row screening DAQP's search for the most violated row forms M_i u for the
     * unmarked rows only (daqp_add_infeasible without the Mu buffer: the same sequential sums
     * as daqp_compute_Mu's, bit for bit), not for all rows before the scan */
    if (D->screen_keep > 0 && r->work->Mu) {
        r->mu_save = r->work->Mu;
        r->work->Mu = NULL;
    }
    if (s->time_limit > 0) r->work->settings->time_limit = s->time_limit;
    r->restart = 1; /* the first solve passes its working set, the soft weights in */
    return 0;
}

int gcmpc_das_prepare(gcmpc_das *s) {
    int d, bad = 0;
    for (d = 0; d < s->D->n_designs; d++) {
        design_rt *r = &s->rt[d];
        if (r->work) continue;
        if (setup_work(s, &s->D->designs[d], r, r->base_sense) < 0) bad++;
    }
    return bad ? -1 : 0;
}

long gcmpc_das_workspace_setups(const gcmpc_das *s) { return s->setups; }

long gcmpc_das_cold_restarts(const gcmpc_das *s) { return s->cold_restarts; }

void gcmpc_das_xref(const gcmpc_das *s, double xref[2]) {
    xref[0] = s->xref[0];
    xref[1] = s->xref[1];
}

/* DaqpBackend._epigraph_rows: each 1-norm epigraph block (the nsig / nt sign rows of one t_a)
 * with a row in the working set `sense` reduced to its row with the largest value A_i x - b_i
 * at the handed-over x (the first of equal ones) */
static void epigraph_rows(const gcmpc_das_design *g, const design_rt *r, int *sense) {
    const double *b = r->bup + g->nx;
    int a, j, nsg, i0, fin = all_finite(r->start_x, g->nx);
    if (!g->nt || !g->nsig) return;
    nsg = g->nsig / g->nt;
    for (a = 0; a < g->nt; a++) {
        int on = 0, best = 0;
        double vbest = 0.0;
        i0 = g->nrows + a * nsg; /* row of A / b */
        for (j = 0; j < nsg; j++) on |= sense[g->nx + i0 + j] & SENSE_ACTIVE;
        if (!on) continue;
        for (j = 0; j < nsg; j++) {
            const double *a_i = g->A + (size_t)(i0 + j) * g->nx;
            double v = (fin ? dot_span(a_i, r->start_x, r->span_A + 2 * (i0 + j))
                            : dot(a_i, r->start_x, g->nx)) - b[i0 + j];
            sense[g->nx + i0 + j] &= ~(SENSE_ACTIVE | SENSE_LOWER);
            if (j == 0 || v > vbest) { vbest = v; best = j; }
        }
        sense[g->nx + i0 + best] |= SENSE_ACTIVE;
    }
}

/* DaqpBackend._screen: mark DAQP_IMMUTABLE (DAQP never adds such a row to its working set)
 * the rows that are far from active at the reference point, from the values vref_i =
 * A_i xref - b_i (this step's b): an envelope row with vref_i < -screen_slack, and in each
 * epigraph block (nsig / nt rows) the rows not among its screen_keep largest (the first of
 * equal ones first); never a row in the working set DAQP starts from. The marked rows in
 * r->scr (workspace indices). */
static void screen_rows(const gcmpc_das_data *D, const gcmpc_das_design *g, design_rt *r) {
    int *ws = r->work->sense;
    const double *v = r->vref;
    int a, j, k, nsg, keep = D->screen_keep;
    for (j = 0; j < g->nrows; j++) {
        int id = g->nx + j;
        if (v[j] < -D->screen_slack && !(ws[id] & (SENSE_ACTIVE | SENSE_IMMUTABLE))) {
            ws[id] |= SENSE_IMMUTABLE;
            r->scr[r->nscr++] = id;
        }
    }
    if (!g->nt || !g->nsig) return;
    nsg = g->nsig / g->nt;
    if (keep >= nsg) return;
    for (a = 0; a < g->nt; a++) {
        const double *vb = v + g->nrows + a * nsg;
        int *wb = ws + g->nx + g->nrows + a * nsg;
        unsigned long long top = 0; /* the block's keep largest (nsg <= 64, checked at new) */
        for (k = 0; k < keep; k++) { /* the largest not taken yet, the first of equal ones */
            int best = -1;
            for (j = 0; j < nsg; j++)
                if (!(top >> j & 1ULL) && (best < 0 || vb[j] > vb[best])) best = j;
            top |= 1ULL << best;
        }
        for (j = 0; j < nsg; j++) {
            if ((top >> j & 1ULL) || (wb[j] & (SENSE_ACTIVE | SENSE_IMMUTABLE))) continue;
            wb[j] |= SENSE_IMMUTABLE;
            r->scr[r->nscr++] = g->nx + g->nrows + a * nsg + j;
        }
    }
}

/* A_i x for the envelope and epigraph rows at the solution r->x (ns rows: the envelope ones
 * only without the screening) */
static void rows_at_x(const gcmpc_das_design *g, design_rt *r, int ns) {
    int i;
    for (i = 0; i < ns; i++) r->ax[i] = dot_span(g->A + (size_t)i * g->nx, r->x, r->span_A + 2 * i);
}

/* DaqpBackend.solve after Formulation.update; returns the DAQP exit flag; *warm: the solve
 * started from a working set other than the base one (kept from the last solve or handed over).
 * With the row screening (D->screen_keep > 0): the rows far from active at a reference point
 * (the handed-over x at a switch, else the last solution of a kept working set; none after a
 * set-up, a reset or for a cold restart) are marked before DAQP's solve (screen_rows); at an
 * optimum each marked row is evaluated there, and one violated beyond DAQP's primal tolerance
 * is unmarked and DAQP solves again from its working set, until none is (a relaxation's
 * optimum that satisfies every row is the full QP's optimum), within the one iteration limit
 * (each solve gets what is left of it). The marks are cleared before it returns. */
static int daqp_run(gcmpc_das *s, const gcmpc_das_design *g, design_rt *r, int *iters,
                    int *warm) {
    const gcmpc_das_data *D = s->D;
    DAQPResult res;
    int i, flag, mt = g->nx + g->mr, na = g->nrows + g->nsig, ref = 0;
    const double *b = r->bup + g->nx;
    if (!r->work) { /* a new model (DaqpBackend._setup); a refused one is not tried again */
        int e = setup_work(s, g, r, r->base_sense);
        if (e < 0) {
            r->start_pending = 0;
            return e;
        }
    }
    *warm = r->start_pending || !r->restart;
    if (D->screen_keep > 0) { /* the reference values, before the hand-over is consumed */
        if (r->start_pending && r->start_x_ok) {
            if (all_finite(r->start_x, g->nx)) {
                for (i = 0; i < na; i++)
                    r->vref[i] = dot_span(g->A + (size_t)i * g->nx, r->start_x,
                                          r->span_A + 2 * i) - b[i];
                ref = 1;
            }
        } else if (!r->start_pending && !r->restart && r->lam_ok && all_finite(r->x, g->nx)) {
            for (i = 0; i < na; i++) r->vref[i] = r->ax[i] - b[i];
            ref = 1;
        }
    }
    if (r->start_pending || r->restart) { /* the handed-over or the base working set */
        memcpy(r->setup_sense, r->start_pending ? r->start : r->base_sense,
               sizeof(int) * (size_t)mt);
        if (r->start_pending && r->start_x_ok) epigraph_rows(g, r, r->setup_sense);
        r->start_x_ok = 0;
        r->start_pending = 0;
        r->restart = 0;
        r->qp.sense = r->setup_sense;
        daqp_update_ldp(DAQP_UPDATE_v | DAQP_UPDATE_d | DAQP_UPDATE_sense, r->work, &r->qp);
    } else {
        daqp_update_ldp(DAQP_UPDATE_v | DAQP_UPDATE_d, r->work, &r->qp);
    }
    r->nscr = 0;
    if (ref) screen_rows(D, g, r);
    memset(&res, 0, sizeof(res));
    res.x = r->x;
    res.lam = r->lam;
    daqp_solve(&res, r->work);
    flag = res.exitflag;
    *iters = res.iter;
    if (flag == 1 || flag == 2) rows_at_x(g, r, D->screen_keep > 0 ? na : g->nrows);
    if (r->nscr) {
        int limit = r->work->settings->iter_limit;
        double tlim = r->work->settings->time_limit, spent = res.solve_time; /* [s], 0: none */
        while ((flag == 1 || flag == 2) && all_finite(r->x, g->nx)) {
            int k, kept = 0, viol = 0;
            double tol = r->work->settings->primal_tol;
            for (k = 0; k < r->nscr; k++) {
                int id = r->scr[k];
                if (r->ax[id - g->nx] - b[id - g->nx] > tol) {
                    r->work->sense[id] &= ~SENSE_IMMUTABLE;
                    viol++;
                } else {
                    r->scr[kept++] = id;
                }
            }
            r->nscr = kept;
            if (!viol) break;
            /* DAQP's loop runs while iter < iter_limit: what is left of the one limit */
            r->work->settings->iter_limit = limit - *iters > 1 ? limit - *iters : 1;
            /* and of the one time limit, at least the floor of a cut limit (Python alike) */
            if (tlim > 0)
                r->work->settings->time_limit = tlim - spent > D->time_limit_floor
                                                ? tlim - spent : D->time_limit_floor;
            memset(&res, 0, sizeof(res));
            res.x = r->x;
            res.lam = r->lam;
            daqp_solve(&res, r->work);
            flag = res.exitflag;
            *iters += res.iter;
            spent += res.solve_time;
            if (flag == 1 || flag == 2) rows_at_x(g, r, na);
        }
        r->work->settings->iter_limit = limit;
        r->work->settings->time_limit = tlim;
        for (i = 0; i < r->nscr; i++) r->work->sense[r->scr[i]] &= ~SENSE_IMMUTABLE;
        r->nscr = 0;
    }
    r->lam_ok = (flag == 1 || flag == 2);
    return flag;
}

static void solve(gcmpc_das *s, const gcmpc_das_design *g, design_rt *r, const double *x0,
                  const double *o, int has_up, double up, int has_dm, double dm,
                  double t0, solution *sol) {
    const gcmpc_das_data *D = s->D;
    double *b = r->bup + g->nx; /* [b_env; b_sig; b_du] */
    double *w, *sres = r->s, *vf = r->vf, *phi = r->phi, *wn = r->tmp;
    int i, k, flag, iters = 0, warm = 0, nrows = g->nrows, nv = g->nv, nt = g->nt, fin;
    double worst = -INFINITY, u, sd = 0.0, du_ex = 0.0, smax = 0.0, lim;
    /* Formulation.update */
    for (i = 0; i < nrows; i++) {
        int ri = g->rows_i[i];
        double oi = ri < g->nr ? o[ri] : g->o_extra[ri - g->nr];
        double bi;
        r->o_rows[i] = oi;
        bi = oi * g->rs[i];
        bi -= dot(g->Cx + (size_t)i * g->n, x0, g->n);
        bi += g->b0[i];
        b[i] = bi < D->o_clip ? bi : D->o_clip;
    }
    for (i = 0; i < g->nsig; i++)
        b[nrows + i] = dot(g->neg_SX + (size_t)i * g->n, x0, g->n) + g->b0[nrows + i];
    if (!has_up) r->f[0] = 0.0;
    else if (D->du_weight > 0) r->f[0] = g->du_lin_coef * (up + dot(g->K0, x0, g->n));
    {
        double *bd = b + nrows + g->nsig;
        int on = has_up && has_dm;
        for (i = 0; i < g->ndu; i++) {
            if (!on) { bd[i] = D->o_clip; continue; }
            bd[i] = dm * g->inv_tn[i];
            bd[i] -= dot(g->Dg + (size_t)i * g->n, x0, g->n);
            bd[i] += g->Dp[i] * up;
            bd[i] += g->b0[nrows + g->nsig + i];
            if (!(bd[i] < D->o_clip)) bd[i] = D->o_clip;
        }
    }
    flag = daqp_run(s, g, r, &iters, &warm);
    if (warm && (flag == -2 || flag == -4)
        && (lim = gcmpc_das_restart_limit(s, t0, now(s))) >= 0.0) {
        /* GCMPC.solve's cold restart (DaqpBackend.cold_restart): a warm start that cycled or
         * hit the iteration limit, the same problem once more from the base working set, on
         * the Python rule (time_limits.second_solve_limit): started only before the deadline
         * less the reserve, its DAQP limit cut to end at the solvers' end */
        int more = 0;
        s->cold_restarts++;
        r->restart = 1;
        r->work->settings->time_limit = lim;
        flag = daqp_run(s, g, r, &more, &warm);
        r->work->settings->time_limit = s->time_limit;
        iters += more;
    }
    if (flag == -100 || flag == -101) {
        fallback(s, g, r, x0, o, has_up, up, has_dm, dm, D->status_fallback,
                 GCMPC_DAS_REASON_SOLVER_FAILED, 0, sol);
        return;
    }
    if (flag == 1 || flag == 2) {
        for (i = 0; i < g->nx; i++) if (!isfinite(r->x[i])) { flag = -99; break; }
    }
    if (flag == -1) {
        fallback(s, g, r, x0, o, has_up, up, has_dm, dm, D->status_infeasible,
                 GCMPC_DAS_REASON_INFEASIBLE, iters, sol);
        return;
    }
    if (!(flag == 1 || flag == 2)) {
        int reason = flag == -4 ? GCMPC_DAS_REASON_ITERATION_LIMIT
                   : flag == -7 ? GCMPC_DAS_REASON_TIME_LIMIT : GCMPC_DAS_REASON_SOLVER_FAILED;
        fallback(s, g, r, x0, o, has_up, up, has_dm, dm, D->status_fallback, reason, iters, sol);
        return;
    }
    /* Formulation.solved + the native slacks */
    w = r->x;
    if (g->nsd) sd = r->x[nv + nt] > 0.0 ? r->x[nv + nt] : 0.0;
    if (g->soft) {
        for (i = 0; i < nrows; i++) {
            double v = r->ax[i] - b[i]; /* A_i x from daqp_run (rows_at_x) */
            sres[i] = v > 0.0 ? v : 0.0;
        }
    }
    /* GCMPC._finish */
    for (k = 0; k < nv; k++) vf[k] = g->T_diag[k] * w[k];
    phi_of(g, r, x0, vf, phi);
    fin = all_finite(phi, g->N); /* w = x: finite (above) */
    for (i = 0; i < nrows; i++) {
        double v = dot_span(g->Cw + (size_t)i * nv, w, r->span_Cw + 2 * i);
        v += fin ? dot_span(g->coef_rs + (size_t)i * g->N, phi, r->span_cr + 2 * i)
                 : dot(g->coef_rs + (size_t)i * g->N, phi, g->N);
        v -= b[i];
        if (g->soft) v -= sres[i];
        if (v > worst) worst = v;
    }
    if (nrows && worst > D->feas_tol) {
        fallback(s, g, r, x0, o, has_up, up, has_dm, dm, D->status_fallback,
                 GCMPC_DAS_REASON_CHECK_FAILED, iters, sol);
        return;
    }
    u = vf[0] - dot(g->K0, x0, g->n);
    if (!has_dm) sd = 0.0;
    if (has_dm) {
        double ex = fabs(u - up) - dm, nviol;
        du_ex = (ex == ex) ? (ex > 0.0 ? ex : 0.0) : 0.0;
        nviol = isfinite(ex) ? ex / g->tn0 - sd : 0.0;
        if (nviol > D->feas_tol) {
            fallback(s, g, r, x0, o, has_up, up, has_dm, dm, D->status_fallback,
                     GCMPC_DAS_REASON_CHECK_FAILED, iters, sol);
            return;
        }
    }
    if (g->soft && nrows) {
        smax = sres[0];
        for (i = 1; i < nrows; i++) if (sres[i] > smax) smax = sres[i];
    }
    if (sd > smax) smax = sd;
    sol->status = smax > D->feas_tol ? D->status_soft : D->status_optimal;
    sol->slack = 0.0;
    if (sol->status == D->status_soft) { /* GCMPC._slack_fraction */
        double out = 0.0;
        if (g->soft && nrows) {
            for (i = 0; i < nrows; i++) {
                double bound = fabs(r->o_rows[i]), frac;
                if (!(bound > 0)) bound = 1.0;
                frac = sres[i] / g->rs[i] / bound;
                if (!isfinite(bound)) frac = 0.0;
                if (i == 0 || frac > out) out = frac;
            }
        }
        if (du_ex > 0 && has_dm) {
            double q = dm > 0 ? du_ex / dm : du_ex;
            if (q > out) out = q;
        }
        sol->slack = out;
    }
    for (k = 0; k < nv; k++) wn[k] = fabs(w[k]);
    sol->cost_bound = cost_bound(D, g, x0, wn, phi, has_up, u - up);
    sol->u = u;
    sol->reason = GCMPC_DAS_REASON_NONE;
    sol->iterations = iters;
    sol->du_slack = du_ex;
}

/* ---- the controller's step (das.py) ----------------------------------------------------- */

static int invalid(gcmpc_das *s, double vx, double dd, double t0, gcmpc_das_output *out) {
    const gcmpc_das_data *D = s->D;
    int ok_dd = isfinite(dd) && fabs(dd) <= D->max_abs_delta;
    double delta = ok_dd ? dd : (s->has_delta_prev ? s->delta_prev : 0.0);
    if (s->has_delta_prev && D->rate_on) {
        double h = rate_step(s, isfinite(vx) ? vx : INFINITY);
        delta = clampd(delta, s->delta_prev - h, s->delta_prev + h);
    }
    delta = clampd(delta, -D->angle_max, D->angle_max);
    s->delta_prev = delta;
    s->has_delta_prev = 1;
    s->has_u_prev = 0;
    out->delta = delta;
    out->status = D->status_fallback;
    out->reason = GCMPC_DAS_REASON_INVALID_MEASUREMENT;
    out->solve_time = now(s) - t0;
    return out->status;
}

int gcmpc_das_step(gcmpc_das *s, const gcmpc_das_input *in, gcmpc_das_output *out) {
    const gcmpc_das_data *D = s->D;
    double t0 = now(s);
    double vx = in->vx, vy = in->vy, r = in->r, dd = in->delta_driver;
    double x0[NX0], o[8], alpha_r, beta_f, s_F = D->force_scale, h, u_ref = 0.0, du_max = 0.0;
    double Fyf, alpha_f, delta, deadline, beta_ref;
    int has_ref, has_dm = 0, di, nj = D->n_alpha, branch_moved = 0;
    beta_ref_fn bf;
    const gcmpc_das_design *g;
    design_rt *rt;
    solution sol;
    out->delta = 0.0;
    out->Fyf_des = out->r_max = out->alpha_r_max = out->Fyf_max = out->cost_bound = NAN;
    out->slack = 0.0;
    out->reason = GCMPC_DAS_REASON_NONE;
    out->iterations = 0;
    out->design = -1;
    if (!(fabs(vx) <= D->max_abs_vx && fabs(vy) <= D->max_abs_vy && fabs(r) <= D->max_abs_r
          && fabs(dd) <= D->max_abs_delta)) /* also false for NaN */
        return invalid(s, vx, dd, t0, out);
    if (vx < D->vx_min) { /* the driver, inside the rack's range and the rate guard */
        s->xref[0] = vy;
        s->xref[1] = r;
        s->has_u_prev = 0;
        delta = clampd(dd, -D->angle_max, D->angle_max);
        if (s->has_delta_prev) { /* from the last command (both inside the range) */
            h = rate_step(s, vx); /* [rad per step], INFINITY without a rate guard */
            delta = clampd(delta, s->delta_prev - h, s->delta_prev + h);
        }
        s->delta_prev = delta;
        s->has_delta_prev = 1;
        out->delta = delta;
        out->status = D->status_passthrough_low_speed;
        out->solve_time = now(s) - t0;
        return out->status;
    }
    deadline = s->deadline > 0 ? t0 + s->deadline : INFINITY;
    x0[0] = s->xref[0]; x0[1] = s->xref[1]; x0[2] = dd; x0[3] = vy; x0[4] = r; x0[5] = 1.0;
    alpha_r = atan((vy - D->b * r) / vx);
    beta_f = atan((vy + D->a * r) / vx);
    h = s->has_delta_prev ? rate_step(s, vx) : INFINITY;
    di = D->nearest[nearest_index(D->vx_grid, D->n_vx, vx) * nj
                    + nearest_index(D->alpha_grid, nj, alpha_r)];
    g = &D->designs[di];
    rt = &s->rt[di];
    bf.mid = D->front_mid;
    bf.beta_f = beta_f;
    bf.vx = vx;
    bf.c0 = bf.c1 = 0.0;
    if (bf.mid) { /* vy + a r at mid-step = c0 + c1 u, half way to the nominal next state */
        double vy1 = dot(g->F3, x0, g->n), r1 = dot(g->F4, x0, g->n);
        bf.c0 = 0.5 * (x0[3] + vy1) + D->a * 0.5 * (x0[4] + r1);
        bf.c1 = 0.5 * g->G3 + D->a * 0.5 * g->G4;
    }
    has_ref = s->has_u_prev;
    u_ref = s->u_prev;
    if (isfinite(h)) { /* _force_bound: the rate as a force interval */
        double a_inv = D->alpha_inv_max, dp = s->delta_prev, up, f_lo, f_hi, a_lo, a_hi, sl;
        up = s->has_u_prev ? s->u_prev : force_end(D, &bf, dp, 0.0, &sl);
        f_hi = force_end(D, &bf, dp + h, up, &a_lo);
        f_lo = force_end(D, &bf, dp - h, up, &a_hi);
        if (a_lo > a_inv || a_hi < -a_inv) {
            u_ref = force_end(D, &bf, dp, up, &sl);
            du_max = 0.0;
        } else {
            double m1, m2;
            if (!(a_hi < a_inv)) f_lo = -INFINITY;
            if (!(a_lo > -a_inv)) f_hi = INFINITY;
            u_ref = clampd(up, f_lo, f_hi);
            m1 = u_ref - f_lo;
            m2 = f_hi - u_ref;
            du_max = (m2 < m1) ? m2 : m1;
            if (!(du_max > 0.0)) du_max = 0.0;
        }
        has_ref = 1;
        has_dm = !(du_max == INFINITY); /* an infinite bound is no bound */
    }
    if (s->last >= 0 && s->last != di) { /* a schedule switch: warm start from the last design */
        design_rt *src = &s->rt[s->last];
        const gcmpc_das_design *gs = &D->designs[s->last];
        int mt = g->nx + g->mr, i;
        if (src->lam_ok && gs->nx + gs->mr == mt) {
            for (i = 0; i < mt; i++) { /* DaqpBackend.active_set */
                int sn = src->base_sense[i];
                double l = src->lam[i];
                if (l > 0) sn |= SENSE_ACTIVE;
                if (l < 0) sn |= SENSE_ACTIVE | SENSE_LOWER;
                /* a soft row whose |multiplier| is within its weight has no slack */
                if (gs->soft && (sn & SENSE_SOFT) && l != 0 && fabs(l) <= gs->wsoft[i])
                    sn |= SENSE_SLACK_FIXED;
                rt->start[i] = sn;
            }
            rt->start_pending = 1;
            rt->start_x_ok = gs->nx == g->nx; /* DaqpBackend.warm_start: x of this size only */
            if (rt->start_x_ok) memcpy(rt->start_x, src->x, sizeof(double) * (size_t)g->nx);
        }
    }
    s->last = di;
    o_at(g, D, vx, o);
    if (now(s) >= deadline) {
        fallback(s, g, rt, x0, o, has_ref, u_ref, has_dm, du_max, D->status_fallback,
                 GCMPC_DAS_REASON_DEADLINE, 0, &sol);
    } else {
        solve(s, g, rt, x0, o, has_ref, u_ref, has_dm, du_max, t0, &sol);
        if (now(s) > deadline)
            fallback(s, g, rt, x0, o, has_ref, u_ref, has_dm, du_max, D->status_fallback,
                     GCMPC_DAS_REASON_DEADLINE, sol.iterations, &sol);
    }
    if (!isfinite(sol.u)) { sol.u = 0.0; sol.status = D->status_fallback; }
    Fyf = sol.u * s_F;
    out->r_max = r_max_at(g, D, vx);
    out->alpha_r_max = g->alpha_r_max;
    out->Fyf_max = g->Fyf_max;
    Fyf = clampd(Fyf, -g->Fyf_max, g->Fyf_max);
    beta_ref = beta_f;
    if (bf.mid) { /* the slip at mid-step of the planned force, the body force F cos(delta) */
        double beta_end, lo_b, hi_b, a_inv = D->alpha_inv_max;
        int it;
        beta_ref = beta_of(&bf, Fyf / s_F);
        delta = beta_ref - inverse_F_bar(D, Fyf);
        for (it = 0; it < 4; it++) { /* delta = beta - F_bar^-1(Fyf / cos(delta)) */
            double cd = cos(delta), d_next;
            int done;
            alpha_f = inverse_F_bar(D, Fyf / (cd > 0.5 ? cd : 0.5));
            d_next = beta_ref - alpha_f;
            done = fabs(d_next - delta) < 1e-10;
            delta = d_next;
            if (done) break;
        }
        /* the slips at the step's start and end inside the monotone branch too */
        beta_end = beta_at(D, g, x0, Fyf / s_F, vx, 1.0);
        lo_b = (beta_f > beta_end ? beta_f : beta_end) - a_inv;
        hi_b = (beta_f < beta_end ? beta_f : beta_end) + a_inv;
        if (lo_b <= hi_b && !(lo_b <= delta && delta <= hi_b)) {
            delta = clampd(delta, lo_b, hi_b);
            branch_moved = 1;
        }
    } else {
        alpha_f = inverse_F_bar(D, Fyf);
        delta = beta_ref - alpha_f;
    }
    {
        double Fyf_planned = Fyf;
        if (isfinite(h)) { /* last guard: the angle rate itself */
            double lo = s->delta_prev - h, hi = s->delta_prev + h;
            if (delta < lo || delta > hi) {
                double m1 = lo - delta, m2 = delta - hi, moved = m1 > m2 ? m1 : m2;
                delta = clampd(delta, lo, hi);
                if (moved > 1e-6) /* GCMPCController.GUARD_TOL: the force at the applied slip */
                    Fyf = clampd(F_bar(D, beta_ref - delta) * (bf.mid ? cos(delta) : 1.0),
                                 -g->Fyf_max, g->Fyf_max);
            }
        }
        if (branch_moved && Fyf == Fyf_planned) /* the force of the slip kept on the branch */
            Fyf = clampd(F_bar(D, beta_ref - delta) * cos(delta), -g->Fyf_max, g->Fyf_max);
    }
    delta = clampd(delta, -D->angle_max, D->angle_max);
    s->delta_prev = delta;
    s->has_delta_prev = 1;
    s->u_prev = Fyf / s_F;
    s->has_u_prev = 1;
    { /* the driver-intent model at the speed clamped to the schedule's range, 1 cm/s table */
        double vr = vx < D->vx_ref_max ? vx : D->vx_ref_max;
        long k = lround(vr * 100.0) - D->ref_k0;
        const double *m;
        double x1, x2;
        if (k < 0) k = 0;
        if (k >= D->n_ref) k = D->n_ref - 1;
        m = D->ref_table + 6 * k;
        x1 = m[0] * s->xref[0] + m[1] * s->xref[1];
        x2 = m[2] * s->xref[0] + m[3] * s->xref[1];
        s->xref[0] = x1 + m[4] * dd;
        s->xref[1] = x2 + m[5] * dd;
    }
    out->delta = delta;
    out->Fyf_des = Fyf;
    out->status = sol.status;
    out->reason = sol.reason;
    out->slack = sol.slack > 0.0 ? sol.slack : 0.0;
    out->cost_bound = (sol.cost_bound > 0.0 ? sol.cost_bound : 0.0) * D->cost_scale;
    out->iterations = sol.iterations;
    out->design = di;
    out->solve_time = now(s) - t0;
    return out->status;
}
