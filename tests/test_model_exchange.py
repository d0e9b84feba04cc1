"""Model Exchange: the bench's CVode integration of the FMI 2.0 and FMI 3.0 ME builds matches
the co-simulation FMUs and each other, state events are located (a bouncing ball built by
fmu_build in the test), a steering ramp causes no events (no solver restart beyond the bench's
one per step), the generated descriptions are up to date, and the slalom runs on ME plants
(FMI 3.0 through the CLI's ``--plant-kind me``)."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from _bench_helpers import run_bench
from fmpy import simulate_fmu

from fmu_build import describe
from fmu_build.build import build_target
from fmu_build.build import plant_fmus as plant_fmus_of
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
#define N_STATES 2
#define N_EVENT_INDICATORS 1
#define HAS_PROJECT_STATES
#define FIXED_SOLVER_STEP(comp) 1e-4
typedef struct { double u1, u2, e, g, h0, x[N_STATES]; } ModelData;
#endif
"""
BALL_MODEL = r"""
#include "model.h"
void applyInitialState(ModelInstance *c) { c->data.x[0] = c->data.h0; c->data.x[1] = 0; }
void calculateValues(ModelInstance *c) { c->isDirtyValues = false; }
void getDerivatives(const ModelInstance *c, const double x[], double dx[]) { dx[0] = x[1];
  dx[1] = -c->data.g; }
void getEventIndicators(const ModelInstance *c, double z[]) { z[0] = c->data.x[0]; }
/* the bounce: at the ground and moving down, reverse with restitution e */
void projectStates(const ModelInstance *c, double x[]) {
  if (x[0] <= 1e-9 && x[1] < 0) { x[1] = -c->data.e * x[1]; if (x[0] < 0) x[0] = 0; } }
"""
# the ball's variables.toml (its inputs and h are declared without a unit, so the bench's
# interface unit check has nothing to object to)
BALL_TOML = """
[model]
name = "BouncingBall"
description = "a bouncing ball (not a vehicle)"

[model_exchange]
states = ["h", "v"]
event_indicators = [{ name = "z_h", unit = "m", description = "height" }]

[[variable]]
name = "u1"
vr = 1
causality = "input"
variability = "continuous"
start = 0.0
range = "(-inf, inf)"
description = "unused input"

[[variable]]
name = "u2"
vr = 2
causality = "input"
variability = "continuous"
start = 0.0
range = "(-inf, inf)"
description = "unused input"

[[variable]]
name = "h"
vr = 3
causality = "output"
variability = "continuous"
field = "x[0]"
description = "height [m]"

[[variable]]
name = "v"
vr = 4
causality = "output"
variability = "continuous"
unit = "m/s"
field = "x[1]"
description = "vertical speed"

[[variable]]
name = "e"
vr = 5
causality = "parameter"
variability = "tunable"
unit = "1"
start = 0.7
range = "(0, 1]"
description = "restitution"

[[variable]]
name = "g"
vr = 6
causality = "parameter"
variability = "tunable"
unit = "m/s2"
start = 9.81
range = "(0, inf)"
description = "gravity"

[[variable]]
name = "h0"
vr = 7
causality = "parameter"
variability = "fixed"
unit = "m"
start = 1.0
range = "[0, inf)"
description = "initial height"
"""
# the ball's variables in the bench's roles, so that MePlant can drive it
BALL_INTERFACE = {"plant": {"name": "ball"}, "inputs": {"steering": "u1", "accel": "u2"},
                  "outputs": {"vx": "h", "vy": "v", "r": "h"}}


def write_ball(folder: Path) -> None:
    """The bouncing ball's model folder: config.h, model.c, variables.toml and the files
    ``fmu_build.describe`` generates from it."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.h").write_text(BALL_CONFIG)
    (folder / "model.c").write_text(BALL_MODEL)
    (folder / "variables.toml").write_text(BALL_TOML)
    for name, text in describe.generate_spec(tomllib.loads(BALL_TOML)).items():
        (folder / name).write_text(text)


@pytest.fixture(scope="module")
def ball_fmus(tmp_path_factory):
    """``{"cs": Path, "me": Path}``: the bouncing ball, built by fmu_build from the sources
    above."""
    root = tmp_path_factory.mktemp("ball")
    write_ball(root / "BouncingBall")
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
    assert open_plant(me3_fmu("SingleTrack")).kind == "model exchange"
    with pytest.raises(PlantError, match="has no ME interface; it offers: co-simulation"):
        open_plant(plant_fmus["fmi2"], kind="me")
    with pytest.raises(PlantError, match="has no CS interface; it offers: model exchange"):
        open_plant(me_fmus["TwoTrack"], kind="cs")


def me3_fmu(model: str):
    """The FMI 3.0 Model Exchange build of ``model``."""
    return plant_fmus_of(model, interface="me")["fmi3"]


@pytest.mark.parametrize("model", ["SingleTrack", "TwoTrack"])
def test_me_plants_match_cs_plant_and_each_other(me_fmus, plant_fmus, twotrack_fmus, tmp_path,
                                                 model):
    short = load_scenario("slalom").with_overrides(duration=4.0)
    cs_fmu = (plant_fmus if model == "SingleTrack" else twotrack_fmus)["fmi2"]
    a = run_bench(short, tmp_path / "cs", cs_fmu, controller="none", seed=2)
    b = run_bench(short, tmp_path / "me2", me_fmus[model], controller="none", seed=2)
    c = run_bench(short, tmp_path / "me3", me3_fmu(model), controller="none", seed=2,
                  plant_kind="me")
    for res in (a, b, c):
        assert res.ok, res.summary.get("error")
    assert b.summary["plant"]["kind"] == c.summary["plant"]["kind"] == "model exchange"
    assert c.summary["plant"]["fmi_version"] == "3.0"
    ta, tb, tc = (read_timeseries(r.out_dir / "timeseries.csv") for r in (a, b, c))
    assert np.max(np.abs(np.asarray(ta["r"]))) > 0.3  # a real maneuver
    for k, tol in ME_CS_TOL.items():
        err = float(np.max(np.abs(np.asarray(ta[k]) - np.asarray(tb[k]))))
        assert err < tol, (k, err)
        # the same C model and the same CVode settings: FMI 2 and FMI 3 agree to rounding
        err3 = float(np.max(np.abs(np.asarray(tc[k]) - np.asarray(tb[k]))))
        assert err3 < 1e-9, (k, err3)


@pytest.mark.parametrize("fmi", ["fmi2", "fmi3"])
def test_a_steering_ramp_causes_no_events(fmi):
    """With the actuator off (SingleTrack's default) the actuator state is unused: changing the
    command is no event, so the bench restarts CVode once per step and never more, and fmpy's
    own ME simulation of a 2 s ramp has exactly the 101 output rows."""
    fmu = plant_fmus_of("SingleTrack", interface="me")[fmi]
    ramp = np.array([(0.0, 0.0), (2.0, 0.1)], dtype=[("time", float), ("delta_cmd", float)])
    res = simulate_fmu(str(fmu), stop_time=2.0, output_interval=0.02, input=ramp,
                       start_values={"vx0": 20.0}, output=["r"])
    assert len(res) == 101
    plant = open_plant(fmu)
    plant.start(0.0)
    for k in range(100):
        plant.set_input("steering", 0.1 * k / 100)
        plant.step(k * 0.02, 0.02)
    assert plant.outputs()["r"] > 0.05
    assert plant.event_counts == {"state": 0, "step": 0, "time": 0}
    plant.close()


def test_full_slalom_on_the_fmi3_model_exchange_plant_from_the_cli(tmp_path, capsys):
    from testbench.cli import main as bench_main

    rc = bench_main(["run", "slalom", "--controller", "none", "--bus", "none", "--quiet",
                     "--seed", "1", "--plant", str(me3_fmu("SingleTrack")), "--plant-kind", "me",
                     "--out", str(tmp_path)])
    capsys.readouterr()
    assert rc == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["plant"]["kind"] == "model exchange" and s["plant"]["model_name"] == "SingleTrack"
    assert s["plant"]["fmi_version"] == "3.0" and s["steps"] == 1000
    assert s["max_abs_r_over_r_max"]["robust"] > 1.0  # unassisted: leaves the envelope, as CS
