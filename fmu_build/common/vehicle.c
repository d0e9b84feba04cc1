/*
 * vehicle.c - the parts the vehicle models share (vehicle.h): initial state, steering actuator,
 * planar kinematics, the low-speed clip and its projection.
 */
#include <math.h>

#include "vehicle.h"

double actualDelta(const ModelData *d, const double x[]) {
    return d->actuator_enabled ? x[ix_delta] : d->delta_cmd;
}

double actuatorRate(const ModelData *d, const double x[]) {
    double rate;
    if (!d->actuator_enabled) return 0.0;
    rate = (d->delta_cmd - x[ix_delta]) / d->actuator_tau;
    if (rate > d->actuator_rate_max) rate = d->actuator_rate_max;
    if (rate < -d->actuator_rate_max) rate = -d->actuator_rate_max;
    return rate;
}

void planarKinematics(const double x[], double dx[]) {
    const double cp = cos(x[ix_psi]), sp = sin(x[ix_psi]);
    dx[ix_X] = x[ix_vx] * cp - x[ix_vy] * sp;
    dx[ix_Y] = x[ix_vx] * sp + x[ix_vy] * cp;
    dx[ix_psi] = x[ix_r];
}

double clipSpeedDerivative(const double x[], double dvx) {
    return (x[ix_vx] <= 0.0 && dvx < 0.0) ? 0.0 : dvx;
}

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

/* The speed cannot become negative (an RK4 stage may overshoot zero when braking; in Model
 * Exchange a step event applies this). */
void projectStates(const ModelInstance *comp, double x[]) {
    (void)comp;
    if (x[ix_vx] < 0.0) x[ix_vx] = 0.0;
}
