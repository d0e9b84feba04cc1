"""The kinematic consistency check of the plant's outputs (testbench/interface_consistency.py):

- the reviewer's half-done SAE mapping (the bundled SingleTrack interface with only ``r`` flipped)
  is refused: the run stops with an InterfaceError naming the identity, the numbers and ``r``;
  the rows before the failure and the summary stay on disk;
- every bundled plant (SingleTrack and TwoTrack, FMI 2 / 3 co-simulation, FMI 2 Model Exchange)
  with its bundled interface passes on the slalom and the sine with dwell, assisted and not,
  every identity exercised and with head-room;
- an FMU that speaks SAE on every lateral axis, read through an interface that flips every
  lateral role, passes; the same interface with ``r`` left unflipped is refused;
- the check itself: one flipped role is named, the initial state is compared with what the
  bench set, a steering input of the wrong sign is refused, and the tolerance of the slip
  angles covers the TwoTrack's wheel-averaged axle slip.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from _bench_helpers import build_cs_variant, patched_model, run_bench

import fmu_build
from testbench.interface_consistency import SLIP_ABS, SLIP_REL, V_CHECK, InterfaceConsistency
from testbench.plant_interface import BUNDLED_INTERFACES, InterfaceError, PlantInterface
from testbench.results import read_timeseries
from testbench.scenario import load_scenario

A, B = 1.07, 1.40  # the interfaces' [vehicle] a, b
R_LINE = 'r = { name = "r", unit = "rad/s" }'


def sae_r_only(path):
    """The reviewer's ``sae_r_only.toml``: the bundled SingleTrack interface with the yaw rate
    flipped and nothing else (an SAE yaw axis mapped, its vy, alpha_r, beta, ay left ISO)."""
    text = (BUNDLED_INTERFACES / "SingleTrack.toml").read_text()
    assert text.count(R_LINE) == 1
    path.write_text(text.replace(R_LINE, 'r = { name = "r", unit = "rad/s", sign = -1 }'))
    return path


def test_half_done_sae_interface_is_refused_with_its_cause(plant_fmus, tmp_path):
    iface = PlantInterface.load(sae_r_only(tmp_path / "sae_r_only.toml"))
    res = run_bench(load_scenario("slalom"), tmp_path / "run", plant_fmus["fmi2"],
                    controller="gcmpc", interface=iface)
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert not res.ok and s["completed"] is False
    err = s["error"]
    print(err)
    assert err.startswith("InterfaceError: plant outputs are not kinematically consistent "
                          "through interface 'SingleTrack'")
    assert "sae_r_only.toml" in err
    assert "alpha_r = atan((vy - b r)/vx) fails" in err and "b = 1.4 m" in err
    assert "It holds with r of the opposite sign (here and on every step of the next 0.2 s)" \
        in err
    # first failure within the first steps of the slalom; the run stops 0.2 s later (the time
    # that tells the causes apart), the rows before that on disk
    t_fail = float(re.search(r"at t = ([0-9.]+) s", err).group(1))
    t_stop = float(re.search(r"Until t = ([0-9.]+) s it failed on \d+ of \d+ steps", err).group(1))
    assert 0 < t_fail <= 0.2 and t_stop == pytest.approx(t_fail + 0.2)
    ts = read_timeseries(tmp_path / "run" / "timeseries.csv")
    assert len(ts["t"]) == s["steps"] == round(t_stop / 0.02)
    ic = s["interface_consistency"]
    assert ic["identities"]["alpha_r"]["max_ratio"] > 1.0
    assert ic["initial_state_checked"] is True


# every bundled plant FMU with its bundled interface
def _bundled_plants():
    out = []
    for model in ("SingleTrack", "TwoTrack"):
        for flavor in ("fmi2", "fmi3"):
            out.append((model, flavor, "cs"))
        out.append((model, "fmi2", "me"))
    return out


@pytest.mark.parametrize("scenario", ["slalom", "sine_with_dwell"])
@pytest.mark.parametrize("model,flavor,kind", _bundled_plants())
def test_bundled_plants_pass_unassisted(model, flavor, kind, scenario, tmp_path):
    """Unassisted (the car spins on the slalom): the hardest case for the tolerances."""
    fmu = fmu_build.plant_fmus(model, **({"interface": "me"} if kind == "me" else {}))[flavor]
    _passes(run_bench(load_scenario(scenario), tmp_path, fmu, controller="none",
                      plant_kind=kind))


@pytest.mark.parametrize("scenario", ["slalom", "sine_with_dwell"])
@pytest.mark.parametrize("model", ["SingleTrack", "TwoTrack"])
def test_bundled_plants_pass_with_the_gcmpc(model, scenario, tmp_path):
    fmu = fmu_build.plant_fmus(model)["fmi2"]
    _passes(run_bench(load_scenario(scenario), tmp_path, fmu, controller="gcmpc"))


def _passes(res):
    assert res.ok, res.summary.get("error")
    ic = res.summary["interface_consistency"]
    print({k: (v["steps"], round(v["max_ratio"], 4)) for k, v in ic["identities"].items()})
    assert ic["not_exercised"] == [] and ic["initial_state_checked"]
    assert set(ic["identities"]) == {"beta", "alpha_r", "alpha_f", "psi", "X", "Y", "ay",
                                     "steering"}
    for name, st in ic["identities"].items():
        # head-room: the largest residual is at most half its tolerance (measured <= 0.3)
        assert st["max_ratio"] <= 0.5, (name, st)
    assert ic["identities"]["steering"]["gain"] > 0.5


# an FMU that speaks SAE (y right, z down) on every lateral quantity, input included
SAE_OUT = ["vy", "r", "psi", "Y", "ay", "beta", "alpha_f", "alpha_r", "Fyf", "Fyr", "delta"]
_STATE = {"vy": "x[ix_vy]", "r": "x[ix_r]", "psi": "x[ix_psi]", "Y": "x[ix_Y]"}
SAE_PATCHES = {
    "config.h": [("Fyf, Fyr, delta, Fzf, Fzr;",
                  "Fyf, Fyr, delta, Fzf, Fzr, " + ", ".join(f"{n}_sae" for n in SAE_OUT) + ";")],
    "model.c": [
        # the model sees the ISO command; the FMU's input is the SAE one
        ("    const ModelData *d = &comp->data;\n    const double delta = actualDelta(d, x);",
         "    ModelData iso = comp->data;\n    const ModelData *d = &iso;\n    double delta;\n"
         "    iso.delta_cmd = -iso.delta_cmd;\n    delta = actualDelta(d, x);"),
        ("    ModelData *d = &comp->data;\n    const double *x = d->x;\n",
         "    ModelData *d = &comp->data;\n    const double *x = d->x;\n"
         "    const double delta_cmd_sae = d->delta_cmd;\n    d->delta_cmd = -d->delta_cmd;\n"),
        ("    comp->isDirtyValues = false;\n}",
         "    d->delta_cmd = delta_cmd_sae;\n"
         + "".join(f"    d->{n}_sae = -{_STATE.get(n, 'd->' + n)};\n" for n in SAE_OUT)
         + "    comp->isDirtyValues = false;\n}"),
    ],
}


def _sae_fmu(tmp_path):

    root = tmp_path / "models"
    folder = patched_model(root, SAE_PATCHES)
    spec = (folder / "variables.toml").read_text()
    for n in SAE_OUT:  # each output reads its SAE field
        if n in _STATE:
            old = f'field = "{_STATE[n]}"'
            assert spec.count(old) == 1, old
            spec = spec.replace(old, f'field = "{n}_sae"')
        else:
            pat = re.compile(rf'^(name = "{n}"\nvr = \d+\n)', re.M)
            spec, k = pat.subn(rf'\1field = "{n}_sae"\n', spec)
            assert k == 1, n
    return build_cs_variant(folder, spec, tmp_path / "out")  # (its ME states are ISO)


def _sae_interface(path, flip):
    """The bundled interface with ``sign = -1`` on the roles ``flip`` (the initial-state
    parameters stay unflipped: the patched FMU's vy0, r0 are its ISO state)."""
    text = (BUNDLED_INTERFACES / "SingleTrack.toml").read_text()
    for role in flip:
        name = "delta_cmd" if role == "steering" else role
        pat = re.compile(rf'^({role} = {{ name = "{name}", unit = "[^"]+") }}', re.M)
        text, k = pat.subn(r"\1, sign = -1 }", text)
        assert k == 1, role
    path.write_text(text)
    return PlantInterface.load(path)


def test_consistent_sae_mapping_passes_and_a_half_done_one_is_refused(plant_fmus, tmp_path):
    fmu = _sae_fmu(tmp_path)
    roles = ["steering", *SAE_OUT]
    slalom = load_scenario("slalom").with_overrides(duration=6.0)
    ok = run_bench(slalom, tmp_path / "sae", fmu, controller="gcmpc",
                   interface=_sae_interface(tmp_path / "sae.toml", roles))
    _passes(ok)
    ref = run_bench(slalom, tmp_path / "ref", plant_fmus["fmi2"], controller="gcmpc")
    tc, tr = (read_timeseries(r.out_dir / "timeseries.csv") for r in (ok, ref))
    for k in ("vy", "r", "alpha_r", "ay", "Y", "psi", "delta"):  # the same ISO trajectory
        assert np.allclose(tc[k], tr[k], rtol=1e-9, atol=1e-12), k
    # everything flipped but r: the yaw axis left SAE
    half = run_bench(slalom, tmp_path / "half", fmu, controller="gcmpc",
                     interface=_sae_interface(tmp_path / "half.toml",
                                              [x for x in roles if x != "r"]))
    assert not half.ok
    assert half.summary["error"].startswith("InterfaceError: plant outputs are not "
                                            "kinematically consistent")
    assert "with r of the opposite sign" in half.summary["error"]


# the check itself, on synthetic ISO 8855 outputs
def _iso(vx, vy, r, delta, psi=0.0, X=0.0, Y=0.0, ay=None):
    return {"vx": vx, "vy": vy, "r": r, "delta": delta, "psi": psi, "X": X, "Y": Y,
            "beta": math.atan(vy / vx), "alpha_r": math.atan((vy - B * r) / vx),
            "alpha_f": math.atan((vy + A * r) / vx) - delta,
            "ay": vx * r if ay is None else ay}


def test_one_flipped_role_is_named():
    y = _iso(12.0, 0.1, 0.3, 0.03)  # every slip term sizeable (alpha_r -0.027 rad)
    for role in ("vy", "r", "alpha_r", "beta"):
        chk = InterfaceConsistency(list(y), A, B, "interface 'T' (t.toml)")
        chk.t_last = 0.0  # decide at this step (no grace time left)
        with pytest.raises(InterfaceError, match=rf"It holds with {role} of the opposite sign"):
            chk.check({**y, role: -y[role]}, None)
    chk = InterfaceConsistency(list(y), A, B)
    chk.check(y, None)  # consistent: passes
    # below V_CHECK nothing is judged (the plants' own low-speed regularization)
    slow = {**_iso(V_CHECK * 0.9, 0.3, 0.2, 0.03), "r": -0.2}
    InterfaceConsistency(list(y), A, B).check(slow, None)


def test_a_vehicle_geometry_that_is_not_the_plants_is_refused_without_a_sign_hint(plant_fmus,
                                                                                tmp_path):
    """[vehicle] a, b swapped (a front-heavy car where the FMU is rear-heavy, review F2): the
    slip identities use the interface's b, so the run stops; over the grace time no sign flip
    fits (at the first failing step alone, alpha_r of the opposite sign happens to)."""
    text = (BUNDLED_INTERFACES / "SingleTrack.toml").read_text()
    assert text.count("\na = 1.07\n") == text.count("\nb = 1.40\n") == 1
    # declared deliberately different, so that the run setup's comparison with the FMU's own
    # a, b (which refuses the swap before the run) lets it through to the run's check
    (tmp_path / "ab.toml").write_text(text.replace("\na = 1.07\n", "\na = 1.40\n")
                                      .replace("\nb = 1.40\n", "\nb = 1.07\n")
                                      + '\n[vehicle_declared_only]\na = "swapped on purpose"\n'
                                      'b = "swapped on purpose"\n')
    res = run_bench(load_scenario("slalom"), tmp_path / "run", plant_fmus["fmi2"],
                    controller="gcmpc", interface=PlantInterface.load(tmp_path / "ab.toml"))
    err = res.summary["error"]
    print(err)
    assert not res.ok and "alpha_r = atan((vy - b r)/vx) fails" in err and "b = 1.07 m" in err
    assert "No single sign flip explains it" in err and "[vehicle] a, b" in err


def test_initial_state_must_be_the_one_set():
    chk = InterfaceConsistency(["vx", "vy", "r"], A, B, "interface 'T'")
    chk.start(0.0, {"vx0": 10.0, "vy0": 0.0, "r0": 0.0})
    with pytest.raises(InterfaceError, match=r"output vx = -10 m/s at the start, but the bench "
                       r"set vx0 = 10 m/s \(of the opposite sign"):
        chk.check({"vx": -10.0, "vy": 0.0, "r": 0.0}, None)
    chk = InterfaceConsistency(["vx", "vy", "r"], A, B)
    chk.start(0.0, {"vx0": 10.0})
    chk.check({"vx": 10.0, "vy": 0.0, "r": 0.0}, None)
    assert chk.summary()["initial_state_checked"]


def test_steering_of_the_wrong_sign_is_refused():
    h = 0.02
    for sign, refused in ((1.0, False), (-1.0, True)):
        chk = InterfaceConsistency(["vx", "vy", "r", "delta"], A, B, "interface 'T'")
        chk.check({"vx": 10.0, "vy": 0.0, "r": 0.0, "delta": 0.0}, None)
        raised = None
        for k in range(100):
            u = 0.02 * math.sin(2 * math.pi * 0.5 * k * h)
            chk.command(u)
            try:
                chk.check({"vx": 10.0, "vy": 0.0, "r": 0.0, "delta": sign * u}, h)
            except InterfaceError as exc:
                raised = str(exc)
                break
        assert (raised is not None) == refused, raised
    assert "the road wheel turns against the command" in raised and "gain -1" in raised


def test_slip_tolerance_covers_the_wheel_averaged_axle_slip():
    """TwoTrack: alpha_axle = mean over its wheels (y = +-t/2) of atan(u / (vx - r y)); the
    single-track identity holds within SLIP_ABS + SLIP_REL x scale for |r| <= 2 rad/s at
    vx >= V_CHECK, track 1.5 m (the comment's rho^2 / (1 - rho^2) bound, rho <= 0.3)."""
    t = 1.5
    worst = 0.0
    for vx in (V_CHECK, 10.0, 30.0):
        for r in np.linspace(-2.0, 2.0, 41):
            for vy in np.linspace(-0.5 * vx, 0.5 * vx, 41):
                u = vy - B * r
                alpha = 0.5 * (math.atan(u / (vx - r * t / 2)) + math.atan(u / (vx + r * t / 2)))
                scale = abs(alpha) + (abs(vy) + B * abs(r)) / vx
                err = abs(alpha - math.atan(u / vx))
                worst = max(worst, err / (SLIP_ABS + SLIP_REL * scale))
                rho = abs(r) * t / (2 * vx)
                assert err <= rho ** 2 / (1 - rho ** 2) * abs(math.atan(u / vx)) + 1e-15
    print("worst residual / tolerance:", worst)
    assert worst < 1.0
