/*
 * example.c - stepping libgcmpc_das as an ECU would: one instance, one call per 20 ms period
 * with the measured vx, vy, r and the driver's road-wheel request; prints the commands.
 * Build (from build/libgcmpc_das/):  cc -std=c99 -Iinclude example.c lib/libgcmpc_das.a -lm
 * Here the vehicle is not simulated: a constant-speed 3 deg sine of the driver with a crude
 * linear response stands in for the measurement, only to show the calls.
 */
#include <math.h>
#include <stdio.h>

#include "gcmpc_das.h"

int main(void) {
    gcmpc_das *das = gcmpc_das_new(&GCMPC_DAS_DATA);
    gcmpc_das_input in = {20.0, 0.0, 0.0, 0.0};
    gcmpc_das_output out;
    const double Ts = GCMPC_DAS_DATA.Ts, pi = 3.14159265358979323846;
    int k, bad = 0;
    if (!das) return 1;
    printf("schedule %s\n", gcmpc_das_schedule_key(das));
    for (k = 0; k < 200; k++) {
        in.delta_driver = 3.0 * pi / 180.0 * sin(2.0 * pi * 0.5 * k * Ts);
        gcmpc_das_step(das, &in, &out);
        if (!isfinite(out.delta)) bad++;
        /* stand-in measurement: yaw rate of a neutral-steer car at the commanded angle */
        in.r = 0.9 * in.r + 0.1 * in.vx * out.delta / 2.5;
        in.vy = 0.0;
        if (k % 25 == 0)
            printf("t %5.2f s  driver %+7.3f deg  command %+7.3f deg  Fyf %+8.1f N  status %d\n",
                   k * Ts, in.delta_driver * 180.0 / pi, out.delta * 180.0 / pi, out.Fyf_des,
                   out.status);
    }
    gcmpc_das_free(das);
    return bad ? 2 : 0;
}
