"""Model Exchange: the bench's CVode integration of the ME builds matches the co-simulation
FMUs, state events are located (a bouncing ball built by fmu_build in the test), the generated
descriptions are up to date, and the slalom runs on ME plants."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from _bench_helpers import run_bench

from fmu_build import describe
from fmu_build.build import build_target
from fmu_build.table import FLAVORS, MODELS, MODELS_DIR, Target
from testbench.plant import PlantError, open_plant
from testbench.plant_interface import PlantInterface
from testbench.results import read_timeseries
from testbench.scenario import load_scenario

# ME vs CS (RK4 at 1 ms) over the first 4 s of the slalom, before the unassisted car spins
ME_CS_TOL = {"vx": 1e-5, "vy": 1e-5, "r": 1e-5, "X": 1e-4, "Y": 1e-4}

BALL_CONFIG = """
#ifndef BALL_CONFIG_H
#define BALL_CONFIG_H
#include <stdbool.h>
#define MODEL_IDENTIFIER BouncingBall
#define MODEL_NAME "BouncingBall"
#define INSTANTIATION_TOKEN "{0b0b0b0b-1111-2222-3333-444455556666}"
#define N_STATES 2
#define N_EVENT_INDICATORS 1
typedef unsigned int ValueReference;
enum { vr_time = 0, vr_u1 = 1, vr_u2 = 2, vr_h = 3, vr_v = 4, vr_e = 5, vr_g = 6, vr_h0 = 7 };
typedef struct { double u1, u2, e, g, h0, x[N_STATES]; } ModelData;
#endif
"""
BALL_MODEL = r"""
#include "model.h"
void setStartValues(ModelInstance *c) { ModelData *d = &c->data; d->u1 = d->u2 = 0; d->e = 0.7;
  d->g = 9.81; d->h0 = 1.0; applyInitialState(c); }
Status checkParameters(ModelInstance *c) { return c->data.e > 0 && c->data.e <= 1 ? OK : Error; }
void applyInitialState(ModelInstance *c) { c->data.x[0] = c->data.h0; c->data.x[1] = 0; }
void calculateValues(ModelInstance *c) { c->isDirtyValues = false; }
static double *var(ModelInstance *c, ValueReference vr) { ModelData *d = &c->data;
  switch (vr) { case vr_u1: return &d->u1; case vr_u2: return &d->u2; case vr_h: return &d->x[0];
  case vr_v: return &d->x[1]; case vr_e: return &d->e; case vr_g: return &d->g;
  case vr_h0: return &d->h0; default: return 0; } }
Status getFloat64(ModelInstance *c, ValueReference vr, double *v) {
  double *p = var(c, vr); if (vr == vr_time) { *v = c->time; return OK; }
  if (!p) return Error; *v = *p; return OK; }
Status setFloat64(ModelInstance *c, ValueReference vr, double v) {
  double *p = var(c, vr); if (!p || vr == vr_h || vr == vr_v) return Error; *p = v; return OK; }
Status getBoolean(ModelInstance *c, ValueReference vr, bool *v) { (void)c; (void)vr; (void)v;
  return Error; }
Status setBoolean(ModelInstance *c, ValueReference vr, bool v) { (void)c; (void)vr; (void)v;
  return Error; }
void getContinuousStates(const ModelInstance *c, double x[]) { x[0] = c->data.x[0];
  x[1] = c->data.x[1]; }
void setContinuousStates(ModelInstance *c, const double x[]) { c->data.x[0] = x[0];
  c->data.x[1] = x[1]; }
void getDerivatives(const ModelInstance *c, const double x[], double dx[]) { dx[0] = x[1];
  dx[1] = -c->data.g; }
void getEventIndicators(const ModelInstance *c, double z[]) { z[0] = c->data.x[0]; }
/* the bounce: at the ground and moving down, reverse with restitution e */
void projectStates(const ModelInstance *c, double x[]) {
  if (x[0] <= 1e-9 && x[1] < 0) { x[1] = -c->data.e * x[1]; if (x[0] < 0) x[0] = 0; } }
double fixedSolverStep(const ModelInstance *c) { (void)c; return 1e-4; }
"""
BALL_SPEC = {
    "model": {"name": "BouncingBall", "token": "{0b0b0b0b-1111-2222-3333-444455556666}",
              "description": "a bouncing ball (not a vehicle)"},
    "variable": [
        {"name": "u1", "vr": 1, "causality": "input", "variability": "continuous",
         "start": 0.0, "description": "unused input"},
        {"name": "u2", "vr": 2, "causality": "input", "variability": "continuous",
         "start": 0.0, "description": "unused input"},
        {"name": "h", "vr": 3, "causality": "output", "variability": "continuous",
         "description": "height [m]"},
        {"name": "v", "vr": 4, "causality": "output", "variability": "continuous",
         "unit": "m/s", "description": "vertical speed"},
        {"name": "e", "vr": 5, "causality": "parameter", "variability": "tunable", "unit": "1",
         "start": 0.7, "description": "restitution"},
        {"name": "g", "vr": 6, "causality": "parameter", "variability": "tunable",
         "unit": "m/s2", "start": 9.81, "description": "gravity"},
        {"name": "h0", "vr": 7, "causality": "parameter", "variability": "fixed", "unit": "m",
         "start": 1.0, "description": "initial height"},
    ],
}
# the ball's variables in the bench's roles, so that MePlant can drive it (its inputs and h are
# declared without a unit, so the interface's unit check has nothing to object to)
BALL_INTERFACE = {"plant": {"name": "ball"}, "inputs": {"steering": "u1", "accel": "u2"},
                  "outputs": {"vx": "h", "vy": "v", "r": "h"}}


@pytest.fixture(scope="module")
def ball_fmus(tmp_path_factory):
    """``{"cs": Path, "me": Path}``: the bouncing ball, built by fmu_build from the sources
    above."""
    root = tmp_path_factory.mktemp("ball")
    folder = root / "BouncingBall"
    folder.mkdir()
    (folder / "config.h").write_text(BALL_CONFIG)
    (folder / "model.c").write_text(BALL_MODEL)
    cs = describe.fmi2_cs(BALL_SPEC)
    (folder / "FMI2.xml").write_text(cs)
    (folder / "FMI2ME.xml").write_text(describe.fmi2_me(cs, ["h", "v"], 1))
    out = root / "out"
    return {i: build_target(Target("BouncingBall", FLAVORS["fmi2"], interface=i, root=root),
                            out).path for i in ("cs", "me")}


def test_generated_descriptions_are_up_to_date():
    for model in MODELS:
        for name, text in describe.generate(model).items():
            assert (MODELS_DIR / model / name).read_text() == text, f"{model}/{name}: run " \
                "python -m fmu_build.describe"


def test_state_events_of_a_bouncing_ball(ball_fmus):
    """Bounce times and apex heights from the analytic free fall with restitution e."""
    g, e, h0 = 9.81, 0.7, 1.0
    plant = open_plant(ball_fmus["me"], interface=PlantInterface.from_dict(BALL_INTERFACE))
    assert plant.kind == "model exchange"
    plant.start(0.0)
    t_b = [math.sqrt(2 * h0 / g)]
    v_b = [e * math.sqrt(2 * g * h0)]
    for _ in range(3):
        t_b.append(t_b[-1] + 2 * v_b[-1] / g)
        v_b.append(e * v_b[-1])

    def analytic(t):
        if t < t_b[0]:
            return h0 - 0.5 * g * t * t
        k = max(i for i, tb in enumerate(t_b) if tb <= t)
        s = t - t_b[k]
        return v_b[k] * s - 0.5 * g * s * s

    worst = 0.0
    for k in range(int(t_b[-1] / 0.02) - 1):
        plant.step(k * 0.02, 0.02)
        worst = max(worst, abs(plant.outputs()["vx"] - analytic((k + 1) * 0.02)))
    plant.close()
    assert plant.event_counts["state"] >= 3
    assert worst < 1e-5


def test_open_plant_prefers_cs_and_can_force_me(me_fmus, plant_fmus, ball_fmus):
    assert open_plant(plant_fmus["fmi2"]).kind == "co-simulation"
    assert open_plant(me_fmus["SingleTrack"]).kind == "model exchange"
    with pytest.raises(PlantError, match="has no ME interface; it offers: co-simulation"):
        open_plant(plant_fmus["fmi2"], kind="me")
    with pytest.raises(PlantError, match="has no CS interface; it offers: model exchange"):
        open_plant(me_fmus["TwoTrack"], kind="cs")


@pytest.mark.parametrize("model", ["SingleTrack", "TwoTrack"])
def test_me_plant_matches_cs_plant(me_fmus, plant_fmus, twotrack_fmus, tmp_path, model):
    short = load_scenario("slalom").with_overrides(duration=4.0)
    cs_fmu = (plant_fmus if model == "SingleTrack" else twotrack_fmus)["fmi2"]
    a = run_bench(short, tmp_path / "cs", cs_fmu, controller="none", seed=2)
    b = run_bench(short, tmp_path / "me", me_fmus[model], controller="none", seed=2)
    assert a.ok and b.ok, (a.summary.get("error"), b.summary.get("error"))
    assert b.summary["plant"]["kind"] == "model exchange"
    ta, tb = (read_timeseries(r.out_dir / "timeseries.csv") for r in (a, b))
    assert np.max(np.abs(np.asarray(ta["r"]))) > 0.3  # a real maneuver
    for k, tol in ME_CS_TOL.items():
        err = float(np.max(np.abs(np.asarray(ta[k]) - np.asarray(tb[k]))))
        assert err < tol, (k, err)


def test_full_slalom_on_the_model_exchange_plant(me_fmus, tmp_path):
    res = run_bench(load_scenario("slalom"), tmp_path, me_fmus["SingleTrack"],
                    controller="none", seed=1)
    assert res.ok, res.summary.get("error")
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["plant"]["kind"] == "model exchange" and s["plant"]["model_name"] == "SingleTrack"
    assert s["plant"]["fmi_version"] == "2.0" and s["steps"] == 1000
    assert s["max_abs_r_over_r_max"]["robust"] > 1.0  # unassisted: leaves the envelope, as CS
