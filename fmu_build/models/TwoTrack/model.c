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
 *
 * Variables, start values (the Magic Formula fit of docs/plants.md) and ranges: variables.toml;
 * the initial state, actuator, kinematics and projection: common/vehicle.c; get / set, checks
 * and the solver: common/core.c.
 */
#include <math.h>

#include "model.h"
#include "vehicle.h"

#define PI_VALUE 3.14159265358979323846
#define LOAD_ITERATIONS_MAX 60
#define LOAD_TOLERANCE 1e-11  /* m/s2, on |d ax| + |d ay| between iterations */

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
    Forces f;
    computeForces(d, x, actualDelta(d, x), &f);
    planarKinematics(x, dx);
    dx[ix_vx] = clipSpeedDerivative(x, f.ax + x[ix_vy] * x[ix_r]);
    dx[ix_vy] = f.ay - x[ix_vx] * x[ix_r];
    dx[ix_r] = f.Mz / d->Iz;
    dx[ix_delta] = actuatorRate(d, x);
}

void getEventIndicators(const ModelInstance *comp, double z[]) {
    const ModelData *d = &comp->data;
    z[0] = d->x[ix_vx];  /* the speed clip at vx = 0 */
    /* the actuator's switch between rate limit and linear lag */
    z[1] = d->actuator_enabled
               ? d->actuator_rate_max * d->actuator_tau - fabs(d->delta_cmd - d->x[ix_delta])
               : 1.0;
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
