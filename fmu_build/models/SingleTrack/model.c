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
 *   actuator off: delta = delta_cmd (the actuator state keeps its initial value, unused)
 *
 * Variables, start values and ranges: variables.toml; the initial state, actuator, kinematics
 * and projection: common/vehicle.c; get / set, checks and the solver: common/core.c.
 */
#include <math.h>

#include "model.h"
#include "vehicle.h"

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
    double alpha_f, alpha_r, Fyf, Fyr;
    tireForces(d, x, delta, &alpha_f, &alpha_r, &Fyf, &Fyr);
    planarKinematics(x, dx);
    dx[ix_vx] = clipSpeedDerivative(x, d->ax_cmd + x[ix_vy] * x[ix_r] - Fyf * sd / d->m);
    dx[ix_vy] = (Fyf * cd + Fyr) / d->m - x[ix_vx] * x[ix_r];
    dx[ix_r] = (d->a * Fyf * cd - d->b * Fyr) / d->Iz;
    dx[ix_delta] = actuatorRate(d, x);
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
