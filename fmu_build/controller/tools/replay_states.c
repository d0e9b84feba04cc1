/*
 * replay_states.c - replay recorded inputs through libgcmpc_das, one line per step
 * (docs/controller_fmu.md "Deadline": the tool behind its figures).
 *
 *   cc -O2 -Ibuild/libgcmpc_das/include fmu_build/controller/tools/replay_states.c \
 *      build/libgcmpc_das/lib/libgcmpc_das.a -lm -o /tmp/replay_states
 *   /tmp/replay_states STATES [DEADLINE_S [FIRST LAST]]
 *
 * STATES: lines "vx vy r delta_driver" (SI, ISO 8855); the seed-12 random in-range states of
 * testbench/perf/controller.py --random (vx in [0, 100], vy +-30, r +-5, delta +-pi/2):
 *   python -c "import numpy as np, math; g = np.random.default_rng(12); lim = (100, 30, 5,
 *   math.pi / 2); [print(abs(x[0]), *x[1:]) for x in ([g.uniform(-m, m) for m in lim]
 *   for _ in range(10000))]" > states.txt
 * DEADLINE_S: the compute budget on the
 * thread's CPU clock (default 0.005; 0: none, then no DAQP time limit either: deterministic).
 * Prints "step solve_time_us iterations reason status design delta" for steps FIRST..LAST (all
 * by default). Built with -DCALLGRIND, the instrumentation is on for steps FIRST..LAST only:
 *   valgrind --tool=callgrind --instr-atstart=no --dump-after=gcmpc_das_step ./replay ...
 * gives one instruction count per step (callgrind_annotate), independent of the machine's load.
 * GCMPC_DAS_PIVOT_TOL=1e-8 in the environment replaces the exported pivot_tol (a comparison).
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#ifdef CALLGRIND
#include <valgrind/callgrind.h>
#endif
#include "gcmpc_das.h"
#include "gcmpc_das_data.h"

int main(int argc, char **argv) {
    FILE *f;
    double deadline = argc > 2 ? atof(argv[2]) : 0.005;
    long first = argc > 4 ? atol(argv[3]) : 0, last = argc > 4 ? atol(argv[4]) : -1, k = 0;
    gcmpc_das *s;
    gcmpc_das_input in;
    gcmpc_das_output out;
    gcmpc_das_data data; /* the exported data, DAQP's pivot_tol from the environment if set */
    if (argc < 2 || !(f = fopen(argv[1], "r"))) {
        fprintf(stderr, "usage: %s STATES [DEADLINE_S [FIRST LAST]]\n", argv[0]);
        return 2;
    }
    data = *gcmpc_das_exported_data();
    if (getenv("GCMPC_DAS_PIVOT_TOL")) data.pivot_tol = atof(getenv("GCMPC_DAS_PIVOT_TOL"));
    s = gcmpc_das_new(&data);
    if (!s) return 1;
    gcmpc_das_set_deadline(s, deadline, GCMPC_DAS_CLOCK_CPU);
    gcmpc_das_prepare(s);
    while ((last < 0 || k <= last)
           && fscanf(f, "%lf %lf %lf %lf", &in.vx, &in.vy, &in.r, &in.delta_driver) == 4) {
#ifdef CALLGRIND
        if (k == first) CALLGRIND_START_INSTRUMENTATION;
#endif
        gcmpc_das_step(s, &in, &out);
        if (k >= first)
            printf("%ld %.1f %d %d %d %d %.17g\n", k, out.solve_time * 1e6, out.iterations,
                   out.reason, out.status, out.design, out.delta);
        k++;
    }
#ifdef CALLGRIND
    CALLGRIND_STOP_INSTRUMENTATION;
#endif
    gcmpc_das_free(s);
    fclose(f);
    return 0;
}
