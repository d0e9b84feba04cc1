/*
 * vehicle.h - what the vehicle models (SingleTrack, TwoTrack) share beyond the core: the
 * initial state, the steering actuator, the planar kinematics and the low-speed clip
 * (vehicle.c). A model using it lists "vehicle.c" in `[model] common_sources` of its
 * variables.toml, and its ModelData has the fields named below: the state x[ix_X .. ix_delta]
 * (ix_X, ix_Y, ix_psi, ix_vx, ix_vy, ix_r, ix_delta from config.h), delta_cmd, the initial
 * state X0, Y0, psi0, vx0, vy0, r0, and actuator_enabled, actuator_tau, actuator_rate_max.
 *
 * ISO 8855 axes (x forward, y left, z up), yaw rate and road-wheel angle positive to the left,
 * SI units.
 */
#ifndef GCMPC_FMU_VEHICLE_H
#define GCMPC_FMU_VEHICLE_H

#include "model.h"

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility push(hidden)
#endif

/* The actual road-wheel angle [rad]: the actuator state when the actuator is on, the command
 * when it is off. */
double actualDelta(const ModelData *d, const double x[]);

/* d delta / dt [rad/s] = clip((delta_cmd - delta) / tau, -rate_max, rate_max) with the actuator
 * on; 0 with it off (the state is then unused). */
double actuatorRate(const ModelData *d, const double x[]);

/* dX/dt, dY/dt (global position) and dpsi/dt = r from the body velocities. */
void planarKinematics(const double x[], double dx[]);

/* dvx/dt clipped at 0 from below while vx <= 0 (the car does not reverse by itself). */
double clipSpeedDerivative(const double x[], double dvx);

#if defined(__GNUC__) && !defined(_WIN32)
#pragma GCC visibility pop
#endif

#endif /* GCMPC_FMU_VEHICLE_H */
