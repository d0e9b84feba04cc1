/*
 * model.c - SingleTrack: the nonlinear single-track vehicle with Fiala tires, the C twin of
 * gcmpc_fmu/vehicle.py (which states the contract; docs/plant.md derives the equations).
 *
 * Frames and signs: ISO 8855 vehicle axes (x forward, y left, z up), yaw rate r and road-wheel
 * angle delta positive to the left, global pose (X, Y, psi). SI units throughout.
 *
 *   alpha_f = atan((vy + a r) / vx_s) - delta,  alpha_r = atan((vy - b r) / vx_s),
 *   vx_s = max(vx, vx_min)
 *   Fy = Fiala(alpha; C, mu, R_mu, Fz), f = C tan(alpha), static loads Fz_f = m g b/L, Fz_r = m g a/L
 *   dvx/dt = ax_cmd + vy r - Fyf sin(delta) / m    (clipped at 0 from below while vx <= 0)
 *   dvy/dt = (Fyf cos(delta) + Fyr) / m - vx r
 *   dr/dt  = (a Fyf cos(delta) - b Fyr) / Iz
 *   dX/dt = vx cos(psi) - vy sin(psi),  dY/dt = vx sin(psi) + vy cos(psi),  dpsi/dt = r
 *   actuator on:  ddelta/dt = clip((delta_cmd - delta) / tau, -rate_max, rate_max)
 *   actuator off: delta = delta_cmd (the state is kept equal to the command)
 */
#include <math.h>

#include "model.h"

#define M_PI_VALUE 3.14159265358979323846

void setStartValues(ModelInstance *comp) {
    ModelData *d = &comp->data;
    d->delta_cmd = 0.0;
    d->ax_cmd = 0.0;
    d->Cf_scale = d->Cr_scale = 1.0;
    d->mu_f_scale = d->mu_r_scale = 1.0;
    d->Rmu_f_scale = d->Rmu_r_scale = 1.0;
    /* Table II of Massera, Terra, Wolf */
    d->m = 1231.0;
    d->Iz = 2034.5;
    d->a = 1.07;
    d->b = 1.40;
    d->Cf = 100000.0;
    d->Cr = 130000.0;
    d->mu = 1.0;
    d->Rmu_f = 0.8;
    d->Rmu_r = 0.8;
    d->g = 9.81;
    d->h_int = 1e-3;
    d->vx_min = 1.0;
    d->actuator_enabled = false;
    d->actuator_tau = 0.05;
    d->actuator_rate_max = 1.0;
    d->X0 = d->Y0 = d->psi0 = 0.0;
    d->vx0 = 10.0;
    d->vy0 = d->r0 = 0.0;
    applyInitialState(comp);
}

/* Fiala brush tire lateral force [N] (paper eq. 2-3 with f = C tan(alpha)). */
static double fiala(double alpha, double C, double mu, double Rmu, double Fz) {
    const double muFz = mu * Fz;
    if (fabs(alpha) <= atan(3.0 * muFz / C)) {
        const double f = C * tan(alpha);
        const double s3 = 3.0 * muFz;
        return -f + (2.0 - Rmu) / s3 * fabs(f) * f - (1.0 - 2.0 * Rmu / 3.0) / (s3 * s3) * (f * f * f);
    }
    return (alpha > 0.0 ? -1.0 : 1.0) * muFz * Rmu;
}

static double normalLoadFront(const ModelData *d) { return d->m * d->g * d->b / (d->a + d->b); }
static double normalLoadRear(const ModelData *d) { return d->m * d->g * d->a / (d->a + d->b); }

static double actualDelta(const ModelData *d, const double x[]) {
    return d->actuator_enabled ? x[ix_delta] : d->delta_cmd;
}

/* Slip angles and axle forces at state x. */
static void tireForces(const ModelData *d, const double x[], double delta, double *alpha_f,
                       double *alpha_r, double *Fyf, double *Fyr) {
    const double vxs = x[ix_vx] > d->vx_min ? x[ix_vx] : d->vx_min;
    *alpha_f = atan((x[ix_vy] + d->a * x[ix_r]) / vxs) - delta;
    *alpha_r = atan((x[ix_vy] - d->b * x[ix_r]) / vxs);
    *Fyf = fiala(*alpha_f, d->Cf * d->Cf_scale, d->mu * d->mu_f_scale, d->Rmu_f * d->Rmu_f_scale,
                 normalLoadFront(d));
    *Fyr = fiala(*alpha_r, d->Cr * d->Cr_scale, d->mu * d->mu_r_scale, d->Rmu_r * d->Rmu_r_scale,
                 normalLoadRear(d));
}

void getDerivatives(const ModelInstance *comp, const double x[], double dx[]) {
    const ModelData *d = &comp->data;
    const double delta = actualDelta(d, x);
    const double cd = cos(delta), sd = sin(delta);
    const double cp = cos(x[ix_psi]), sp = sin(x[ix_psi]);
    double alpha_f, alpha_r, Fyf, Fyr, dvx;
    tireForces(d, x, delta, &alpha_f, &alpha_r, &Fyf, &Fyr);
    dvx = d->ax_cmd + x[ix_vy] * x[ix_r] - Fyf * sd / d->m;
    if (x[ix_vx] <= 0.0 && dvx < 0.0) dvx = 0.0;
    dx[ix_X] = x[ix_vx] * cp - x[ix_vy] * sp;
    dx[ix_Y] = x[ix_vx] * sp + x[ix_vy] * cp;
    dx[ix_psi] = x[ix_r];
    dx[ix_vx] = dvx;
    dx[ix_vy] = (Fyf * cd + Fyr) / d->m - x[ix_vx] * x[ix_r];
    dx[ix_r] = (d->a * Fyf * cd - d->b * Fyr) / d->Iz;
    if (d->actuator_enabled) {
        double rate = (d->delta_cmd - x[ix_delta]) / d->actuator_tau;
        if (rate > d->actuator_rate_max) rate = d->actuator_rate_max;
        if (rate < -d->actuator_rate_max) rate = -d->actuator_rate_max;
        dx[ix_delta] = rate;
    } else {
        dx[ix_delta] = 0.0;
    }
}

void projectStates(const ModelInstance *comp, double x[]) {
    /* The speed cannot become negative (an RK4 stage may overshoot zero when braking). */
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
    d->delta = actualDelta(d, x);
    tireForces(d, x, d->delta, &d->alpha_f, &d->alpha_r, &d->Fyf, &d->Fyr);
    d->ay = (d->Fyf * cos(d->delta) + d->Fyr) / d->m;
    d->beta = atan2(x[ix_vy], vxs);
    d->Fzf = normalLoadFront(d);
    d->Fzr = normalLoadRear(d);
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
    ok = positive(comp, "Cf", d->Cf, "N/rad") && ok;
    ok = positive(comp, "Cr", d->Cr, "N/rad") && ok;
    ok = positive(comp, "mu", d->mu, "") && ok;
    ok = positive(comp, "g", d->g, "m/s2") && ok;
    if (!(isfinite(d->Rmu_f) && d->Rmu_f > 0.0 && d->Rmu_f <= 1.0)) {
        logError(comp, "invalid parameter Rmu_f = %g: must be in (0, 1]", d->Rmu_f);
        ok = false;
    }
    if (!(isfinite(d->Rmu_r) && d->Rmu_r > 0.0 && d->Rmu_r <= 1.0)) {
        logError(comp, "invalid parameter Rmu_r = %g: must be in (0, 1]", d->Rmu_r);
        ok = false;
    }
    if (!(isfinite(d->h_int) && d->h_int >= 1e-7 && d->h_int <= 0.1)) {
        logError(comp, "invalid parameter h_int = %g s: must be in [1e-7, 0.1] s", d->h_int);
        ok = false;
    }
    ok = positive(comp, "vx_min", d->vx_min, "m/s") && ok;
    ok = positive(comp, "actuator_tau", d->actuator_tau, "s") && ok;
    ok = positive(comp, "actuator_rate_max", d->actuator_rate_max, "rad/s") && ok;
    ok = positiveScale(comp, "Cf_scale", d->Cf_scale) && ok;
    ok = positiveScale(comp, "Cr_scale", d->Cr_scale) && ok;
    ok = positiveScale(comp, "mu_f_scale", d->mu_f_scale) && ok;
    ok = positiveScale(comp, "mu_r_scale", d->mu_r_scale) && ok;
    ok = positiveScale(comp, "Rmu_f_scale", d->Rmu_f_scale) && ok;
    ok = positiveScale(comp, "Rmu_r_scale", d->Rmu_r_scale) && ok;
    ok = finiteValue(comp, "delta_cmd", d->delta_cmd) && ok;
    ok = finiteValue(comp, "ax_cmd", d->ax_cmd) && ok;
    if (!(isfinite(d->delta_cmd) && fabs(d->delta_cmd) < 0.5 * M_PI_VALUE)) {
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

Status getFloat64(ModelInstance *comp, ValueReference vr, double *value) {
    const ModelData *d = &comp->data;
    switch (vr) {
    case vr_time: *value = comp->time; return OK;
    case vr_delta_cmd: *value = d->delta_cmd; return OK;
    case vr_ax_cmd: *value = d->ax_cmd; return OK;
    case vr_Cf_scale: *value = d->Cf_scale; return OK;
    case vr_Cr_scale: *value = d->Cr_scale; return OK;
    case vr_mu_f_scale: *value = d->mu_f_scale; return OK;
    case vr_mu_r_scale: *value = d->mu_r_scale; return OK;
    case vr_Rmu_f_scale: *value = d->Rmu_f_scale; return OK;
    case vr_Rmu_r_scale: *value = d->Rmu_r_scale; return OK;
    case vr_X: *value = d->x[ix_X]; return OK;
    case vr_Y: *value = d->x[ix_Y]; return OK;
    case vr_psi: *value = d->x[ix_psi]; return OK;
    case vr_vx: *value = d->x[ix_vx]; return OK;
    case vr_vy: *value = d->x[ix_vy]; return OK;
    case vr_r: *value = d->x[ix_r]; return OK;
    case vr_ay: *value = d->ay; return OK;
    case vr_beta: *value = d->beta; return OK;
    case vr_alpha_f: *value = d->alpha_f; return OK;
    case vr_alpha_r: *value = d->alpha_r; return OK;
    case vr_Fyf: *value = d->Fyf; return OK;
    case vr_Fyr: *value = d->Fyr; return OK;
    case vr_delta: *value = d->delta; return OK;
    case vr_Fzf: *value = d->Fzf; return OK;
    case vr_Fzr: *value = d->Fzr; return OK;
    case vr_m: *value = d->m; return OK;
    case vr_Iz: *value = d->Iz; return OK;
    case vr_a: *value = d->a; return OK;
    case vr_b: *value = d->b; return OK;
    case vr_Cf: *value = d->Cf; return OK;
    case vr_Cr: *value = d->Cr; return OK;
    case vr_mu: *value = d->mu; return OK;
    case vr_Rmu_f: *value = d->Rmu_f; return OK;
    case vr_Rmu_r: *value = d->Rmu_r; return OK;
    case vr_g: *value = d->g; return OK;
    case vr_h_int: *value = d->h_int; return OK;
    case vr_vx_min: *value = d->vx_min; return OK;
    case vr_actuator_tau: *value = d->actuator_tau; return OK;
    case vr_actuator_rate_max: *value = d->actuator_rate_max; return OK;
    case vr_X0: *value = d->X0; return OK;
    case vr_Y0: *value = d->Y0; return OK;
    case vr_psi0: *value = d->psi0; return OK;
    case vr_vx0: *value = d->vx0; return OK;
    case vr_vy0: *value = d->vy0; return OK;
    case vr_r0: *value = d->r0; return OK;
    default:
        logError(comp, "get: unknown Real/Float64 value reference %u", vr);
        return Error;
    }
}

/* The initial-state parameters (and actuator_enabled) are fixed: settable only before the end
 * of initialization. */
static bool settableFixed(ModelInstance *comp, const char *name) {
    if (comp->state & (Instantiated | InitializationMode)) return true;
    logError(comp, "set: %s is a fixed parameter and can only be set before the end of "
             "initialization", name);
    return false;
}

#define SET_FIXED(name) \
    if (!settableFixed(comp, #name)) return Error; \
    d->name = value; \
    return OK

Status setFloat64(ModelInstance *comp, ValueReference vr, double value) {
    ModelData *d = &comp->data;
    switch (vr) {
    case vr_delta_cmd: d->delta_cmd = value; return OK;
    case vr_ax_cmd: d->ax_cmd = value; return OK;
    case vr_Cf_scale: d->Cf_scale = value; return OK;
    case vr_Cr_scale: d->Cr_scale = value; return OK;
    case vr_mu_f_scale: d->mu_f_scale = value; return OK;
    case vr_mu_r_scale: d->mu_r_scale = value; return OK;
    case vr_Rmu_f_scale: d->Rmu_f_scale = value; return OK;
    case vr_Rmu_r_scale: d->Rmu_r_scale = value; return OK;
    case vr_m: d->m = value; return OK;
    case vr_Iz: d->Iz = value; return OK;
    case vr_a: d->a = value; return OK;
    case vr_b: d->b = value; return OK;
    case vr_Cf: d->Cf = value; return OK;
    case vr_Cr: d->Cr = value; return OK;
    case vr_mu: d->mu = value; return OK;
    case vr_Rmu_f: d->Rmu_f = value; return OK;
    case vr_Rmu_r: d->Rmu_r = value; return OK;
    case vr_g: d->g = value; return OK;
    case vr_h_int: d->h_int = value; return OK;
    case vr_vx_min: d->vx_min = value; return OK;
    case vr_actuator_tau: d->actuator_tau = value; return OK;
    case vr_actuator_rate_max: d->actuator_rate_max = value; return OK;
    case vr_X0: SET_FIXED(X0);
    case vr_Y0: SET_FIXED(Y0);
    case vr_psi0: SET_FIXED(psi0);
    case vr_vx0: SET_FIXED(vx0);
    case vr_vy0: SET_FIXED(vy0);
    case vr_r0: SET_FIXED(r0);
    case vr_time:
    case vr_X: case vr_Y: case vr_psi: case vr_vx: case vr_vy: case vr_r: case vr_ay:
    case vr_beta: case vr_alpha_f: case vr_alpha_r: case vr_Fyf: case vr_Fyr: case vr_delta:
    case vr_Fzf: case vr_Fzr:
        logError(comp, "set: value reference %u is an output (or time) and cannot be set", vr);
        return Error;
    default:
        logError(comp, "set: unknown Real/Float64 value reference %u", vr);
        return Error;
    }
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
        if (!settableFixed(comp, "actuator_enabled")) return Error;
        comp->data.actuator_enabled = value;
        return OK;
    }
    logError(comp, "set: unknown Boolean value reference %u", vr);
    return Error;
}
