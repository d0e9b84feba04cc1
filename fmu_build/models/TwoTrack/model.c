/*
 * model.c - TwoTrack: a two-track (four-wheel) vehicle, higher fidelity than the controller's
 * single-track model (docs/plants.md derives the equations and documents the parameters).
 *
 * Frames and signs: ISO 8855 vehicle axes (x forward, y left, z up), yaw rate r and road-wheel
 * angle delta positive to the left, global pose (X, Y, psi). SI units throughout. Wheels
 * fl (a, +tf/2), fr (a, -tf/2), rl (-b, +tr/2), rr (-b, -tr/2) in body axes; both front wheels
 * steer by delta (parallel steer, no Ackermann).
 *
 *   wheel slip:  alpha_w = atan((vy + r x_w) / max(vx - r y_w, vx_min)) - delta_w
 *   loads:       Fz_fl,fr = (m g b/L - m ax h/L)/2 -/+ lambda_f m ay h / tf
 *                Fz_rl,rr = (m g a/L + m ax h/L)/2 -/+ (1 - lambda_f) m ay h / tr   (>= 0)
 *                with ax, ay the body accelerations they produce (fixed-point iteration)
 *   tire:        Fy = -D sin(C atan(B alpha - E (B alpha - atan(B alpha))))   (Magic Formula)
 *                D = pD mu mu_s Fz (1 + pDz dfz),  dfz = (Fz - Fz0)/Fz0,  Fz0 = static wheel load
 *                C = 2 - (2/pi) asin(min(1, sin(pC pi/2) Rmu_s))
 *                B = pB (1 + pBz dfz) C_s pC / (mu mu_s C)    (so B C D = pB pC pD Fz (..) C_s)
 *   drive:       Fx (tire axes) = m ax_cmd (1 - split)/2 per rear wheel, m ax_cmd split/2 front
 *   body:        m (dvx/dt - vy r) = sum Fx_body,  m (dvy/dt + vx r) = sum Fy_body,
 *                Iz dr/dt = sum (x_w Fy_body - y_w Fx_body)
 *   actuator on (default): ddelta/dt = clip((delta_cmd - delta)/tau, -rate_max, rate_max)
 */
#include <math.h>

#include "model.h"

#define PI_VALUE 3.14159265358979323846
#define LOAD_ITERATIONS_MAX 60
#define LOAD_TOLERANCE 1e-11  /* m/s2, on |d ax| + |d ay| between iterations */

void setStartValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    d->delta_cmd = 0.0;
    d->ax_cmd = 0.0;
    d->Cf_scale = d->Cr_scale = 1.0;
    d->mu_f_scale = d->mu_r_scale = 1.0;
    d->Rmu_f_scale = d->Rmu_r_scale = 1.0;
    /* Table II of Massera, Terra, Wolf for the rigid body */
    d->m = 1231.0;
    d->Iz = 2034.5;
    d->a = 1.07;
    d->b = 1.40;
    d->mu = 1.0;
    d->g = 9.81;
    d->h_int = 1e-3;
    d->vx_min = 1.0;
    d->actuator_enabled = true;
    d->actuator_tau = 0.05;
    d->actuator_rate_max = 1.0;
    d->X0 = d->Y0 = d->psi0 = 0.0;
    d->vx0 = 10.0;
    d->vy0 = d->r0 = 0.0;
    /* Magic Formula fitted to the Table II Fiala axles (docs/plants.md): same cornering
     * stiffness per axle (B C D Fz0 = Cf/2, Cr/2 per wheel), same peak force and peak slip,
     * sliding/peak ratio sin(C pi/2) = Rmu / |F_peak/(mu Fz)| = 0.98 */
    d->pB_f = 15.87256;
    d->pC_f = 1.127537;
    d->pD_f = 0.8163265;
    d->pE_f = -2.834676;
    d->pB_r = 26.99819;
    d->pC_r = 1.127537;
    d->pD_r = 0.8163265;
    d->pE_r = -2.803250;
    d->pDz_f = d->pDz_r = -0.1;
    d->pBz_f = d->pBz_r = -0.2;
    d->h_cg = 0.5;
    d->track_f = 1.5;
    d->track_r = 1.5;
    d->roll_stiffness_front = 0.55;
    d->drive_split_front = 0.0;
    applyInitialState(comp);
}

/* Magic Formula lateral force [N] in tire axes (ISO: opposes the slip). */
static double magicFormula(double alpha, double B, double C, double D, double E) {
    const double xb = B * alpha;
    return -D * sin(C * atan(xb - E * (xb - atan(xb))));
}

/* Everything the right-hand side and the outputs need at one state. */
typedef struct {
    double alpha[N_WHEELS], Fy[N_WHEELS], Fx[N_WHEELS], Fz[N_WHEELS];
    double ax, ay, Mz;  /* body accelerations [m/s2], yaw moment [N m] */
} Forces;

static void wheelLoads(const ModelData *d, double ax, double ay, double Fz[]) {
    const double L = d->a + d->b;
    const double Fzf0 = d->m * d->g * d->b / L, Fzr0 = d->m * d->g * d->a / L;
    const double dlong = d->m * ax * d->h_cg / L;
    const double dlat_f = d->roll_stiffness_front * d->m * ay * d->h_cg / d->track_f;
    const double dlat_r = (1.0 - d->roll_stiffness_front) * d->m * ay * d->h_cg / d->track_r;
    int w;
    Fz[FL] = 0.5 * (Fzf0 - dlong) - dlat_f;
    Fz[FR] = 0.5 * (Fzf0 - dlong) + dlat_f;
    Fz[RL] = 0.5 * (Fzr0 + dlong) - dlat_r;
    Fz[RR] = 0.5 * (Fzr0 + dlong) + dlat_r;
    for (w = 0; w < N_WHEELS; w++) {
        if (Fz[w] < 0.0) Fz[w] = 0.0;  /* wheel lift */
    }
}

static double actualDelta(const ModelData *d, const double x[]) {
    return d->actuator_enabled ? x[ix_delta] : d->delta_cmd;
}

static void computeForces(const ModelData *d, const double x[], double delta, Forces *f) {
    const double L = d->a + d->b;
    const double Fz0[N_WHEELS] = {0.5 * d->m * d->g * d->b / L, 0.5 * d->m * d->g * d->b / L,
                                  0.5 * d->m * d->g * d->a / L, 0.5 * d->m * d->g * d->a / L};
    const double xw[N_WHEELS] = {d->a, d->a, -d->b, -d->b};
    const double yw[N_WHEELS] = {0.5 * d->track_f, -0.5 * d->track_f, 0.5 * d->track_r,
                                 -0.5 * d->track_r};
    const double cd = cos(delta), sd = sin(delta);
    double pB[N_WHEELS], pC[N_WHEELS], pD[N_WHEELS], pE[N_WHEELS], pDz[N_WHEELS],
        pBz[N_WHEELS], muw[N_WHEELS], Cs[N_WHEELS], Ceff[N_WHEELS];
    double Fxb[N_WHEELS], Fyb[N_WHEELS];
    double ax = d->ax_cmd, ay = 0.0;
    int w, it;
    for (w = 0; w < N_WHEELS; w++) {
        const bool front = w < 2;
        const double vxw = x[ix_vx] - x[ix_r] * yw[w];
        const double vyw = x[ix_vy] + x[ix_r] * xw[w];
        double s;
        f->alpha[w] = atan(vyw / (vxw > d->vx_min ? vxw : d->vx_min)) - (front ? delta : 0.0);
        pB[w] = front ? d->pB_f : d->pB_r;
        pC[w] = front ? d->pC_f : d->pC_r;
        pD[w] = front ? d->pD_f : d->pD_r;
        pE[w] = front ? d->pE_f : d->pE_r;
        pDz[w] = front ? d->pDz_f : d->pDz_r;
        pBz[w] = front ? d->pBz_f : d->pBz_r;
        muw[w] = d->mu * (front ? d->mu_f_scale : d->mu_r_scale);
        Cs[w] = front ? d->Cf_scale : d->Cr_scale;
        s = sin(0.5 * PI_VALUE * pC[w]) * (front ? d->Rmu_f_scale : d->Rmu_r_scale);
        Ceff[w] = s >= 1.0 ? 1.0 : 2.0 - 2.0 / PI_VALUE * asin(s);
        f->Fx[w] = 0.5 * d->m * d->ax_cmd *
                   (front ? d->drive_split_front : 1.0 - d->drive_split_front);
    }
    for (it = 0; it < LOAD_ITERATIONS_MAX; it++) {
        double sx = 0.0, sy = 0.0, mz = 0.0, ax_new, ay_new;
        wheelLoads(d, ax, ay, f->Fz);
        for (w = 0; w < N_WHEELS; w++) {
            const double dfz = (f->Fz[w] - Fz0[w]) / Fz0[w];
            const double D = pD[w] * muw[w] * f->Fz[w] * (1.0 + pDz[w] * dfz);
            const double B = pB[w] * (1.0 + pBz[w] * dfz) * Cs[w] * pC[w] / (muw[w] * Ceff[w]);
            f->Fy[w] = magicFormula(f->alpha[w], B, Ceff[w], D, pE[w]);
            if (w < 2) {
                Fxb[w] = f->Fx[w] * cd - f->Fy[w] * sd;
                Fyb[w] = f->Fx[w] * sd + f->Fy[w] * cd;
            } else {
                Fxb[w] = f->Fx[w];
                Fyb[w] = f->Fy[w];
            }
            sx += Fxb[w];
            sy += Fyb[w];
            mz += xw[w] * Fyb[w] - yw[w] * Fxb[w];
        }
        ax_new = sx / d->m;
        ay_new = sy / d->m;
        f->Mz = mz;
        if (fabs(ax_new - ax) + fabs(ay_new - ay) < LOAD_TOLERANCE) {
            ax = ax_new;
            ay = ay_new;
            break;
        }
        ax = ax_new;
        ay = ay_new;
    }
    f->ax = ax;
    f->ay = ay;
}

void getDerivatives(const ModelInstance *comp, const double x[], double dx[]) {
    const ModelData *d = &comp->data;
    const double delta = actualDelta(d, x);
    const double cp = cos(x[ix_psi]), sp = sin(x[ix_psi]);
    Forces f;
    double dvx;
    computeForces(d, x, delta, &f);
    dvx = f.ax + x[ix_vy] * x[ix_r];
    if (x[ix_vx] <= 0.0 && dvx < 0.0) dvx = 0.0;
    dx[ix_X] = x[ix_vx] * cp - x[ix_vy] * sp;
    dx[ix_Y] = x[ix_vx] * sp + x[ix_vy] * cp;
    dx[ix_psi] = x[ix_r];
    dx[ix_vx] = dvx;
    dx[ix_vy] = f.ay - x[ix_vx] * x[ix_r];
    dx[ix_r] = f.Mz / d->Iz;
    if (d->actuator_enabled) {
        double rate = (d->delta_cmd - x[ix_delta]) / d->actuator_tau;
        if (rate > d->actuator_rate_max) rate = d->actuator_rate_max;
        if (rate < -d->actuator_rate_max) rate = -d->actuator_rate_max;
        dx[ix_delta] = rate;
    } else {
        dx[ix_delta] = 0.0;
    }
}

void getEventIndicators(const ModelInstance *comp, double z[]) {
    const ModelData *d = &comp->data;
    z[0] = d->x[ix_vx];  /* the speed clip at vx = 0 */
    /* the actuator's switch between rate limit and linear lag */
    z[1] = d->actuator_enabled
               ? d->actuator_rate_max * d->actuator_tau - fabs(d->delta_cmd - d->x[ix_delta])
               : 1.0;
}

void projectStates(const ModelInstance *comp, double x[]) {
    if (x[ix_vx] < 0.0) x[ix_vx] = 0.0;
    if (!comp->data.actuator_enabled) x[ix_delta] = comp->data.delta_cmd;
}

void getContinuousStates(const ModelInstance *comp, double x[]) {
    size_t i;
    for (i = 0; i < N_STATES; i++) x[i] = comp->data.x[i];
}

void setContinuousStates(ModelInstance *comp, const double x[]) {
    size_t i;
    for (i = 0; i < N_STATES; i++) comp->data.x[i] = x[i];
}

double fixedSolverStep(const ModelInstance *comp) { return comp->data.h_int; }

void applyInitialState(ModelInstance *comp) {
    ModelData *d = &comp->data;
    d->x[ix_X] = d->X0;
    d->x[ix_Y] = d->Y0;
    d->x[ix_psi] = d->psi0;
    d->x[ix_vx] = d->vx0;
    d->x[ix_vy] = d->vy0;
    d->x[ix_r] = d->r0;
    d->x[ix_delta] = d->delta_cmd;  /* the actuator starts settled at the initial command */
    comp->isDirtyValues = true;
}

void calculateValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    const double *x = d->x;
    const double vxs = x[ix_vx] > d->vx_min ? x[ix_vx] : d->vx_min;
    Forces f;
    int w;
    d->delta = actualDelta(d, x);
    computeForces(d, x, d->delta, &f);
    for (w = 0; w < N_WHEELS; w++) {
        d->alpha_w[w] = f.alpha[w];
        d->Fy_w[w] = f.Fy[w];
        d->Fz_w[w] = f.Fz[w];
    }
    d->alpha_f = 0.5 * (f.alpha[FL] + f.alpha[FR]);
    d->alpha_r = 0.5 * (f.alpha[RL] + f.alpha[RR]);
    d->Fyf = f.Fy[FL] + f.Fy[FR];
    d->Fyr = f.Fy[RL] + f.Fy[RR];
    d->Fzf = f.Fz[FL] + f.Fz[FR];
    d->Fzr = f.Fz[RL] + f.Fz[RR];
    d->ax = f.ax;
    d->ay = f.ay;
    d->beta = atan2(x[ix_vy], vxs);
    comp->isDirtyValues = false;
}

/* ---- parameter checks ------------------------------------------------------------------------ */

static bool positive(ModelInstance *comp, const char *name, double v, const char *unit) {
    if (isfinite(v) && v > 0.0) return true;
    logError(comp, "invalid parameter %s = %g %s: must be finite and > 0", name, v, unit);
    return false;
}

static bool finiteValue(ModelInstance *comp, const char *name, double v) {
    if (isfinite(v)) return true;
    logError(comp, "invalid value %s = %g: must be finite", name, v);
    return false;
}

static bool inRange(ModelInstance *comp, const char *name, double v, double lo, double hi,
                    bool open) {
    if (isfinite(v) && (open ? (v > lo && v < hi) : (v >= lo && v <= hi))) return true;
    logError(comp, "invalid parameter %s = %g: must be in %s%g, %g%s", name, v, open ? "(" : "[",
             lo, hi, open ? ")" : "]");
    return false;
}

static bool positiveScale(ModelInstance *comp, const char *name, double v) {
    if (isfinite(v) && v > 0.0) return true;
    logError(comp, "invalid input %s = %g: tire scales must be finite and > 0", name, v);
    return false;
}

Status checkParameters(ModelInstance *comp) {
    const ModelData *d = &comp->data;
    bool ok = true;
    ok = positive(comp, "m", d->m, "kg") && ok;
    ok = positive(comp, "Iz", d->Iz, "kg.m2") && ok;
    ok = positive(comp, "a", d->a, "m") && ok;
    ok = positive(comp, "b", d->b, "m") && ok;
    ok = positive(comp, "mu", d->mu, "") && ok;
    ok = positive(comp, "g", d->g, "m/s2") && ok;
    ok = inRange(comp, "h_int", d->h_int, 1e-7, 0.1, false) && ok;
    ok = positive(comp, "vx_min", d->vx_min, "m/s") && ok;
    ok = positive(comp, "actuator_tau", d->actuator_tau, "s") && ok;
    ok = positive(comp, "actuator_rate_max", d->actuator_rate_max, "rad/s") && ok;
    ok = positive(comp, "pB_f", d->pB_f, "1/rad") && ok;
    ok = positive(comp, "pB_r", d->pB_r, "1/rad") && ok;
    ok = inRange(comp, "pC_f", d->pC_f, 1.0, 2.0, true) && ok;
    ok = inRange(comp, "pC_r", d->pC_r, 1.0, 2.0, true) && ok;
    ok = positive(comp, "pD_f", d->pD_f, "") && ok;
    ok = positive(comp, "pD_r", d->pD_r, "") && ok;
    ok = inRange(comp, "pE_f", d->pE_f, -10.0, 1.0, true) && ok;
    ok = inRange(comp, "pE_r", d->pE_r, -10.0, 1.0, true) && ok;
    ok = inRange(comp, "pDz_f", d->pDz_f, -0.5, 0.5, false) && ok;
    ok = inRange(comp, "pDz_r", d->pDz_r, -0.5, 0.5, false) && ok;
    ok = inRange(comp, "pBz_f", d->pBz_f, -0.5, 0.5, false) && ok;
    ok = inRange(comp, "pBz_r", d->pBz_r, -0.5, 0.5, false) && ok;
    ok = inRange(comp, "h_cg", d->h_cg, 0.0, 2.0, false) && ok;
    ok = positive(comp, "track_f", d->track_f, "m") && ok;
    ok = positive(comp, "track_r", d->track_r, "m") && ok;
    ok = inRange(comp, "roll_stiffness_front", d->roll_stiffness_front, 0.0, 1.0, false) && ok;
    ok = inRange(comp, "drive_split_front", d->drive_split_front, 0.0, 1.0, false) && ok;
    ok = positiveScale(comp, "Cf_scale", d->Cf_scale) && ok;
    ok = positiveScale(comp, "Cr_scale", d->Cr_scale) && ok;
    ok = positiveScale(comp, "mu_f_scale", d->mu_f_scale) && ok;
    ok = positiveScale(comp, "mu_r_scale", d->mu_r_scale) && ok;
    ok = positiveScale(comp, "Rmu_f_scale", d->Rmu_f_scale) && ok;
    ok = positiveScale(comp, "Rmu_r_scale", d->Rmu_r_scale) && ok;
    ok = finiteValue(comp, "ax_cmd", d->ax_cmd) && ok;
    if (!(isfinite(d->delta_cmd) && fabs(d->delta_cmd) < 0.5 * PI_VALUE)) {
        logError(comp, "invalid input delta_cmd = %g rad: |delta_cmd| must be < pi/2",
                 d->delta_cmd);
        ok = false;
    }
    ok = finiteValue(comp, "X0", d->X0) && ok;
    ok = finiteValue(comp, "Y0", d->Y0) && ok;
    ok = finiteValue(comp, "psi0", d->psi0) && ok;
    ok = finiteValue(comp, "vy0", d->vy0) && ok;
    ok = finiteValue(comp, "r0", d->r0) && ok;
    if (!(isfinite(d->vx0) && d->vx0 >= 0.0)) {
        logError(comp, "invalid parameter vx0 = %g m/s: must be finite and >= 0", d->vx0);
        ok = false;
    }
    return ok ? OK : Error;
}

/* ---- get / set ------------------------------------------------------------------------------- */

/* Address of a Real variable that a user may set (inputs and tunable parameters). */
static double *tunable(ModelData *d, ValueReference vr) {
    switch (vr) {
    case vr_delta_cmd: return &d->delta_cmd;
    case vr_ax_cmd: return &d->ax_cmd;
    case vr_Cf_scale: return &d->Cf_scale;
    case vr_Cr_scale: return &d->Cr_scale;
    case vr_mu_f_scale: return &d->mu_f_scale;
    case vr_mu_r_scale: return &d->mu_r_scale;
    case vr_Rmu_f_scale: return &d->Rmu_f_scale;
    case vr_Rmu_r_scale: return &d->Rmu_r_scale;
    case vr_m: return &d->m;
    case vr_Iz: return &d->Iz;
    case vr_a: return &d->a;
    case vr_b: return &d->b;
    case vr_mu: return &d->mu;
    case vr_g: return &d->g;
    case vr_h_int: return &d->h_int;
    case vr_vx_min: return &d->vx_min;
    case vr_actuator_tau: return &d->actuator_tau;
    case vr_actuator_rate_max: return &d->actuator_rate_max;
    case vr_pB_f: return &d->pB_f;
    case vr_pC_f: return &d->pC_f;
    case vr_pD_f: return &d->pD_f;
    case vr_pE_f: return &d->pE_f;
    case vr_pB_r: return &d->pB_r;
    case vr_pC_r: return &d->pC_r;
    case vr_pD_r: return &d->pD_r;
    case vr_pE_r: return &d->pE_r;
    case vr_pDz_f: return &d->pDz_f;
    case vr_pDz_r: return &d->pDz_r;
    case vr_pBz_f: return &d->pBz_f;
    case vr_pBz_r: return &d->pBz_r;
    case vr_h_cg: return &d->h_cg;
    case vr_track_f: return &d->track_f;
    case vr_track_r: return &d->track_r;
    case vr_roll_stiffness_front: return &d->roll_stiffness_front;
    case vr_drive_split_front: return &d->drive_split_front;
    default: return NULL;
    }
}

/* Address of a fixed parameter (initial state), settable before the end of initialization. */
static double *fixedParameter(ModelData *d, ValueReference vr) {
    switch (vr) {
    case vr_X0: return &d->X0;
    case vr_Y0: return &d->Y0;
    case vr_psi0: return &d->psi0;
    case vr_vx0: return &d->vx0;
    case vr_vy0: return &d->vy0;
    case vr_r0: return &d->r0;
    default: return NULL;
    }
}

static const double *outputValue(const ModelInstance *comp, ValueReference vr) {
    const ModelData *d = &comp->data;
    switch (vr) {
    case vr_time: return &comp->time;
    case vr_X: return &d->x[ix_X];
    case vr_Y: return &d->x[ix_Y];
    case vr_psi: return &d->x[ix_psi];
    case vr_vx: return &d->x[ix_vx];
    case vr_vy: return &d->x[ix_vy];
    case vr_r: return &d->x[ix_r];
    case vr_ay: return &d->ay;
    case vr_ax: return &d->ax;
    case vr_beta: return &d->beta;
    case vr_alpha_f: return &d->alpha_f;
    case vr_alpha_r: return &d->alpha_r;
    case vr_Fyf: return &d->Fyf;
    case vr_Fyr: return &d->Fyr;
    case vr_delta: return &d->delta;
    case vr_Fzf: return &d->Fzf;
    case vr_Fzr: return &d->Fzr;
    case vr_alpha_fl: case vr_alpha_fr: case vr_alpha_rl: case vr_alpha_rr:
        return &d->alpha_w[vr - vr_alpha_fl];
    case vr_Fy_fl: case vr_Fy_fr: case vr_Fy_rl: case vr_Fy_rr:
        return &d->Fy_w[vr - vr_Fy_fl];
    case vr_Fz_fl: case vr_Fz_fr: case vr_Fz_rl: case vr_Fz_rr:
        return &d->Fz_w[vr - vr_Fz_fl];
    default: return NULL;
    }
}

Status getFloat64(ModelInstance *comp, ValueReference vr, double *value) {
    const double *p = outputValue(comp, vr);
    if (!p) p = tunable(&comp->data, vr);
    if (!p) p = fixedParameter(&comp->data, vr);
    if (!p) {
        logError(comp, "get: unknown Real/Float64 value reference %u", vr);
        return Error;
    }
    *value = *p;
    return OK;
}

Status setFloat64(ModelInstance *comp, ValueReference vr, double value) {
    double *p = tunable(&comp->data, vr);
    if (p) {
        *p = value;
        return OK;
    }
    p = fixedParameter(&comp->data, vr);
    if (p) {
        if (!(comp->state & (Instantiated | InitializationMode))) {
            logError(comp, "set: value reference %u is a fixed parameter and can only be set "
                     "before the end of initialization", vr);
            return Error;
        }
        *p = value;
        return OK;
    }
    if (outputValue(comp, vr)) {
        logError(comp, "set: value reference %u is an output (or time) and cannot be set", vr);
        return Error;
    }
    logError(comp, "set: unknown Real/Float64 value reference %u", vr);
    return Error;
}

Status getBoolean(ModelInstance *comp, ValueReference vr, bool *value) {
    if (vr == vr_actuator_enabled) {
        *value = comp->data.actuator_enabled;
        return OK;
    }
    logError(comp, "get: unknown Boolean value reference %u", vr);
    return Error;
}

Status setBoolean(ModelInstance *comp, ValueReference vr, bool value) {
    if (vr == vr_actuator_enabled) {
        if (!(comp->state & (Instantiated | InitializationMode))) {
            logError(comp, "set: actuator_enabled is a fixed parameter and can only be set "
                     "before the end of initialization");
            return Error;
        }
        comp->data.actuator_enabled = value;
        return OK;
    }
    logError(comp, "set: unknown Boolean value reference %u", vr);
    return Error;
}
