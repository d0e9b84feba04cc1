"""``python -m fmu_build.controller --set KEY=VALUE``: the controller settings of the build.

The settings are read by the parser of ``gcmpc-bench run --set`` (gcmpc_fmu.settings_arg) and
applied to the controller the build exports (the default one, or ``--scenario``'s); without
``--out-dir`` / ``--lib-dir`` they name the folders (``build/fmus/horizon8/``,
``build/libgcmpc_das-slalom-horizon8/``), one folder per settings, always under build/ (a
scenario file by its stem, a long name cut and hashed). A key of C_SETTINGS with another value,
an unknown key, a bad value, a setting the exporter refuses, a solver option DAQP refuses, a
folder that cannot be made: one error line, exit status 1 (2 for an argparse usage error), no
traceback. One real build with
``--set horizon=8`` (~6 s) into a tmp folder: its FMUs valid (fmpy), carrying the horizon-8
data's fingerprint (not the default build's), the FMI 2 one stepping as "gcmpc-c" at N = 8.
"""

from __future__ import annotations

import dataclasses
import math
import re
import subprocess
import sys

import pytest

import fmu_build.controller.__main__ as cli
from fmu_build.build import REPO_ROOT
from fmu_build.controller.export import C_SETTINGS, export_controller
from gcmpc_fmu.controller import VehicleMeasurement
from gcmpc_fmu.controllers import make_controller
from gcmpc_fmu.das import DasSettings
from gcmpc_fmu.schedule import DesignSpec
from gcmpc_fmu.threads import single_blas_thread

TOL_RAD = 5e-9  # rad: the solver's tolerance in the angle (tests/test_controller_fmu.py)


class _Stub:
    def describe(self) -> str:
        return "stub build"


@pytest.fixture
def builds(monkeypatch):
    """``build_controller`` of the command replaced by a recorder: [(out_dir, lib_dir, ctrl)]."""
    seen = []

    def fake(out_dir, lib_dir, *, force=False, controller=None):
        seen.append((out_dir, lib_dir, controller))
        return _Stub()

    monkeypatch.setattr(cli, "build_controller", fake)
    return seen


# ---- parsing and applying -----------------------------------------------------------------

def test_settings_reach_the_exported_controller(builds, capsys):
    """``--set`` (JSON or a Python literal, repeatable, the last of a key wins) on top of
    C_SETTINGS; a C_SETTINGS key with its own value is accepted."""
    assert cli.main(["--set", "horizon=10", "--set", "qp_norm='polygon'", "--set", "horizon=8",
                     "--set", "backup=null", "--out-dir", "o", "--lib-dir", "l"]) == 0
    ((out, lib, ctrl),) = builds
    assert (out, lib) == ("o", "l")
    assert ctrl.spec.horizon == 8 and ctrl.settings.qp_norm == "polygon"
    assert ctrl.settings.backup is None and ctrl.settings.terminal == "none"
    assert ctrl.settings.deadline == DasSettings().deadline  # the FMU's default budget
    assert capsys.readouterr().out.strip() == "stub build"


def test_default_folders_name_the_settings(builds):
    assert cli.main(["--set", "horizon=8"]) == 0
    assert cli.main(["--set", "horizon=8", "--out-dir", "mine"]) == 0
    assert cli.main(["--scenario", "slalom", "--set", "horizon=8"]) == 0
    assert cli.main(["--scenario", "slalom", "--lib-dir", "lib"]) == 0
    build = REPO_ROOT / "build"
    assert [(o, li) for o, li, _ in builds] == [
        (str(build / "fmus" / "horizon8"), str(build / "libgcmpc_das-horizon8")),
        ("mine", str(build / "libgcmpc_das-horizon8")),
        (str(build / "fmus" / "slalom-horizon8"), str(build / "libgcmpc_das-slalom-horizon8")),
        (str(build / "fmus" / "slalom"), "lib")]
    ctrl = builds[2][2]  # the scenario's controller (its refined box) at N = 8
    assert ctrl.spec.horizon == 8 and ctrl.settings.backup is None
    assert ctrl.spec.box == builds[3][2].spec.box != builds[0][2].spec.box
    assert cli.default_dirs(None, {}) is None


def test_a_scenario_file_names_the_folders_by_its_stem(builds, tmp_path):
    """``--scenario PATH.toml``: the default folders are build/fmus/STEM-... and
    build/libgcmpc_das-STEM-... (the stem escaped: no ``-``, no ``..``), never next to the file."""
    scen = tmp_path / "sub dir" / "my-slalom.toml"
    scen.parent.mkdir()
    scen.write_text((REPO_ROOT / "testbench" / "scenarios" / "slalom.toml").read_text())
    assert cli.main(["--scenario", str(scen), "--set", "horizon=8"]) == 0
    build = REPO_ROOT / "build"
    assert [(o, li) for o, li, _ in builds] == [
        (str(build / "fmus" / "my_2Dslalom-horizon8"),
         str(build / "libgcmpc_das-my_2Dslalom-horizon8"))]
    assert builds[0][2].spec.horizon == 8
    for scenario, name in [("slalom", "slalom"), ("scen/slalom_wet_patch.toml", "slalom_wet_patch"),
                           ("/a/b/x.y.toml", "x.y"), ("../..", "_2E."), ("/t/.h.toml", "_2Eh"),
                           ("é", "_C3_A9")]:
        out, lib = cli.default_dirs(scenario, {})
        assert (out.parent, lib.parent) == (build / "fmus", build), scenario
        assert out.name == name and lib.name == f"libgcmpc_das-{name}", scenario


def test_folder_names_are_one_per_settings():
    """Different settings never share a folder: the names of many (keys in any order, values
    of every type, texts that look like other values, characters to escape) all differ, and
    are folder names ([A-Za-z0-9._-])."""
    values = [8, 8.0, "8", -8, 0.5, 1e-5, None, "None", True, "True", False, math.inf, "inf",
              -math.inf, "polygon", "1-norm", "1_norm", "1.norm", "1 norm", "mid-step",
              "mid_step", "a/b", "..", "", "é", [1, 2], (1, 2), [1, 2.0], {"a": 1}, "_5F",
              "x_2D", "x-", "_", [math.inf], "[inf]", "a-horizon8", "a-b", "a_2Db"]
    keys = ["horizon", "qp_norm", "deadline", "deadline_clock", "terminal", "terminal_lazy"]
    many = [{k: v} for k in keys for v in values]
    many += [{"deadline": v, "deadline_clock": w} for v in values[:6] for w in values[:6]]
    many += [{"horizon": 8, "qp_norm": "polygon"}, {"horizon": 8, "qp_norm": "polygon",
                                                    "rate_fraction": None},
             {"deadline": "a", "horizon": 8}]  # against {"deadline": "a-horizon8"}
    names = [cli.settings_suffix(s) for s in many]
    assert len(set(names)) == len(many)
    assert all(re.fullmatch(r"[A-Za-z0-9._-]+", n) and n not in (".", "..") for n in names)
    assert cli.settings_suffix({"qp_norm": "polygon", "horizon": 10}) == \
        cli.settings_suffix({"horizon": 10, "qp_norm": "polygon"}) == "horizon10-qp_normpolygon"
    assert cli.settings_suffix({"horizon": 8}) == "horizon8"
    # the rule itself: ``_`` and ``-`` escaped, upper-case hex, ``.`` kept
    assert [cli.settings_suffix({"qp_norm": v}) for v in ("x-", "x_2D", "_", "a.b", "é")] == [
        "qp_normx_2D", "qp_normx_5F2D", "qp_norm_27_5F_27", "qp_norma.b", "qp_norm_27_C3_A9_27"]
    assert cli.settings_suffix({"deadline": "a", "horizon": 8}) == "deadlinea-horizon8"
    assert cli.settings_suffix({"deadline": "a-horizon8"}) == "deadlinea_2Dhorizon8"


def test_long_folder_names_are_cut_and_hashed():
    """A folder name past NAME_MAX characters (long grids: every ``,`` / `` `` / ``-`` costs 3)
    is cut and given the sha256 of its full text: both folders' names stay below the 255-byte
    limit, the same settings give the same name, settings that differ only past the cut (or
    give an uncut name of the cut one's beginning) get other names."""
    grid = [-3.0, -2.5, -2.0, -1.0, 0.0, 1.0, 2.0, 2.5, 3.0]
    base = {"vx_grid": [5.0, 7.5, 10.0, 12.5, 15.0, 20.0, 25.0, 30.0, 40.0],
            "alpha_grid_deg": grid, "horizon": 7, "qp_norm": "polygon", "deadline_clock": "wall"}
    many = [base, {**base, "deadline_clock": "cpu"}, {**base, "vx_grid": [5.0] * 40},
            {**base, "vx_grid": [5.0] * 41}, {"alpha_grid_deg": grid},
            {"alpha_grid_deg": grid * 20}]
    names = []
    for scenario in (None, "slalom", "/x/y/slalom.toml"):
        for s in many:
            out, lib = cli.default_dirs(scenario, s)
            assert len(lib.name.encode()) <= 255 and len(out.name.encode()) <= 255, lib.name
            assert (out, lib) == cli.default_dirs(scenario, dict(s))
            assert re.fullmatch(r"[A-Za-z0-9._-]+", out.name)
            names.append(out.name)
    assert len(set(names)) == 12  # the two scenarios' names are one (one stem): 2 x 6 names
    full = cli.settings_suffix(base)
    assert len(full) > cli.NAME_MAX and cli.default_dirs(None, base)[0].name.startswith(
        full[:cli.NAME_MAX] + "-")
    assert cli.folder_name(full[:cli.NAME_MAX]) == full[:cli.NAME_MAX]  # short: as it is
    assert len(cli.folder_name(full)) > cli.NAME_MAX  # so a cut name is never an uncut one
    assert cli.folder_name(full) != cli.folder_name(full[:cli.NAME_MAX + 17])


def test_setting_keys_keep_names_apart():
    """:func:`settings_suffix` writes ``KEYvalue``: a key that starts with another key must
    continue it by ``_`` and a lower-case letter (an escape is ``_`` and an upper-case hex
    digit), so that the two never give one name."""
    keys = {f.name for c in (DasSettings, DesignSpec) for f in dataclasses.fields(c)}
    pairs = [(a, b) for a in keys for b in keys if a != b and b.startswith(a)]
    assert pairs  # e.g. deadline / deadline_clock
    assert all(re.match(r"_[a-z]", b[len(a):]) for a, b in pairs), pairs


# ---- refusals -------------------------------------------------------------------------------

@pytest.mark.parametrize(("args", "named"), [
    (["--set", "backup='clarabel'"], "backup"),
    (["--set", "terminal='invariant'"], "terminal"),
    (["--set", "nope=1"], "nope"),
    (["--set", "horizon=0"], "horizon"),
    (["--set", "horizon=abc"], "horizon"),
    (["--set", "horizon"], "KEY=VALUE"),
    (["--set", "qp_norm='x'"], "qp_norm"),
    (["--set", "schedule=1"], "schedule"),
    (["--set", "backend='clarabel'"], "backend"),  # refused by the exporter
    (["--set", "switch_rule='hold'"], "switch_rule"),  # refused by the exporter
    (["--scenario", "slalom", "--set", "nope=1"], "nope"),
    (["--scenario", "slalom", "--set", "Ts=0.01"], "Ts"),
    (["--set", "deadline=2"], "deadline=2"),  # the FMU's parameter takes (0, 1) s
    (["--set", "deadline=0"], "deadline=0"),
    (["--set", "deadline_clock='wall'"], "deadline_clock"),  # a run-time parameter
    (["--set", "vx_min=60"], "vx_min = 60 m/s is above the schedule's top speed"),
    (["--set", "solver_options={'daqp':{'screen_keep':2**31}}"], "screen_keep"),
])
def test_refusals_are_one_line(args, named, tmp_path, capsys):
    rc = cli.main([*args, "--out-dir", str(tmp_path / "o"), "--lib-dir", str(tmp_path / "l")])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert rc == 1 and out == ""
    assert len(lines) == 1 and lines[0].startswith("fmu_build.controller: error: "), err
    assert named in lines[0]
    assert not (tmp_path / "o").exists() and not (tmp_path / "l").exists()


def _one_error_line(capsys, named: str) -> None:
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert out == "" and len(lines) == 1, err
    assert lines[0].startswith("fmu_build.controller: error: ") and named in lines[0], err


def test_a_solver_option_daqp_refuses_is_one_line(tmp_path, capsys):
    """A solver option DAQP cannot take (refused by the settings, or by DAQP in the export's
    set-up): one line naming solver_options, nothing written. The same TypeError without
    solver_options is a bug of ours and keeps its traceback."""
    for opt in ("{'daqp': {'iter_limit': 'x'}}", "{'daqp': {'iter_limit': 1e30}}",
                "{'daqp': {'time_limit': 'x'}}", "{'daqp': {'iter_limit': -5}}"):
        rc = cli.main(["--set", f"solver_options={opt}", "--out-dir", str(tmp_path / "o"),
                       "--lib-dir", str(tmp_path / "l")])
        assert rc == 1
        _one_error_line(capsys, "solver_options=")
    assert not (tmp_path / "o").exists() and not (tmp_path / "l").exists()


def test_a_type_error_of_ours_keeps_its_traceback(monkeypatch):
    def bug(*args, **kwargs):
        raise TypeError("a bug")

    monkeypatch.setattr(cli, "build_controller", bug)
    with pytest.raises(TypeError, match="a bug"):
        cli.main(["--set", "horizon=8", "--out-dir", "o", "--lib-dir", "l"])


def test_folders_that_cannot_be_made_are_one_line(tmp_path, capsys):
    """A cache_dir, an --out-dir or a --lib-dir under a file (OSError): one line, exit 1."""
    (tmp_path / "file").write_text("")
    bad = tmp_path / "file" / "sub"
    ok = ["--out-dir", str(tmp_path / "o"), "--lib-dir", str(tmp_path / "l")]
    assert cli.main(["--set", f"cache_dir={str(bad)!r}", *ok]) == 1
    _one_error_line(capsys, "cache_dir=")
    assert cli.main(["--out-dir", str(bad), "--lib-dir", str(tmp_path / "l")]) == 1
    _one_error_line(capsys, str(tmp_path / "file"))
    assert cli.main(["--out-dir", str(tmp_path / "o"), "--lib-dir", str(bad)]) == 1
    _one_error_line(capsys, str(tmp_path / "file"))


def test_usage_error_exits_2(capsys):
    with pytest.raises(SystemExit) as ei:
        cli.main(["--set"])
    assert ei.value.code == 2
    assert "argument --set: expected one argument" in capsys.readouterr().err


def test_the_command_refuses_without_a_traceback():
    proc = subprocess.run([sys.executable, "-m", "fmu_build.controller", "--set", "nope=1"],
                          capture_output=True, text=True, cwd=REPO_ROOT, timeout=120)
    assert proc.returncode == 1 and proc.stdout == ""
    assert proc.stderr.startswith("fmu_build.controller: error: ") and "nope" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


# ---- one real build ----------------------------------------------------------------------------

def test_horizon_8_build(tmp_path, capsys):
    """``--set horizon=8``: the FMUs pass fmpy's validator, carry the horizon-8 data's
    fingerprint (another one than the default build's), and the FMI 2 FMU steps as "gcmpc-c"
    at N = 8 does; a second build is up to date."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    from gcmpc_fmu.fmu_controller import FmuController

    out, lib = tmp_path / "fmus", tmp_path / "lib"
    args = ["--set", "horizon=8", "--out-dir", str(out), "--lib-dir", str(lib)]
    assert cli.main(args) == 0
    assert "built" in capsys.readouterr().out
    with single_blas_thread():
        h8 = export_controller(make_controller("gcmpc", horizon=8, **C_SETTINGS))
        default = export_controller(make_controller("gcmpc", **C_SETTINGS))
    assert {d["N"] for d in h8.designs} == {8} and {d["N"] for d in default.designs} == {15}
    for v in ("2", "3"):
        fmu = out / f"GCMPC_DAS-fmi{v}.fmu"
        assert validate_fmu(str(fmu)) == []
        start = {x.name: x.start for x in read_model_description(str(fmu)).modelVariables}
        assert start["data_sha256"] == h8.strings["data_sha256"]
        assert start["data_sha256"] != default.strings["data_sha256"]
        assert start["schedule_key"] == h8.strings["schedule_key"]
    assert (lib / "lib" / "libgcmpc_das.so").is_file()
    fmu = FmuController(out / "GCMPC_DAS-fmi2.fmu", deadline=None)
    with single_blas_thread():
        engine = make_controller("gcmpc-c", deadline=None, horizon=8)
    try:
        n_opt = 0
        for k in range(150):
            meas = VehicleMeasurement(t=0.02 * k, vx=22.0, vy=0.0, r=0.0)
            dd = 0.04 * math.sin(0.1 * k)
            a, b = fmu.step(meas, dd), engine.step(meas, dd)
            assert abs(a.delta - b.delta) <= TOL_RAD and a.status == b.status, k
            n_opt += a.status == "optimal"
        assert n_opt > 100
    finally:
        fmu.close()
        engine.close()
    assert cli.main(args) == 0
    assert "up to date" in capsys.readouterr().out
    # "fmu:" (fmu_build.controller.fmu_plugin) takes the settings the FMU was built with:
    # its schedule key checked, and its data against the export of the controller they give,
    # so an online setting the key does not cover (ax_max) must be the one it was built with;
    # every caller goes through it (the bench, gcmpc-ecu, make_controller)
    name = f"fmu:{out / 'GCMPC_DAS-fmi2.fmu'}"
    ok = make_controller(name, deadline=None, horizon=8)
    assert ok.built_with == {"horizon": 8}
    ok.close()
    with pytest.raises(ValueError, match="design field such as horizon"):
        make_controller(name, deadline=None)
    with pytest.raises(ValueError, match=r"\(the settings given: \{'horizon': 9\}\)"):
        make_controller(name, deadline=None, horizon=9)
    with pytest.raises(ValueError, match=r"\['params'\] come from the run"):
        make_controller(name, deadline=None, horizon=8, params=None)
    with pytest.raises(ValueError, match=r"\['backup'\] are not available"):
        make_controller(name, deadline=None, horizon=8, backup="clarabel")
    with pytest.raises(ValueError, match="unknown gcmpc setting"):
        make_controller(name, deadline=None, horizon=8, horizn=8)
    for extra in ({"ax_max": 0.0}, {"qp_norm": "polygon"}, {"rate_horizon": 0}):
        with pytest.raises(ValueError, match="are not those of the controller asked for"):
            make_controller(name, deadline=None, horizon=8, **extra)
