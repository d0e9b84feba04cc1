"""The GCMPC library's settings (``GCMPCSettings``) and the schedule's ``DesignSpec`` check the
type of every field at the door and name it: a settings file or a command line gives values as
typed, ``bool("false")`` is True and ``float("1e5")`` a number, so a string, a bool where a
number is meant or a string read letter by letter as a pair is refused, not reinterpreted."""

from __future__ import annotations

import numpy as np
import pytest

from gcmpc_fmu.das import DasSettings
from gcmpc_fmu.gcmpc import GCMPCError, GCMPCSettings
from gcmpc_fmu.schedule import DesignSpec


@pytest.mark.parametrize("field,value", [
    ("soft", "false"), ("soft", "no"), ("soft", 0), ("soft", 1.0),
    ("du_weight", True), ("du_weight", "0.5"),
    ("slack_weights", "12"), ("slack_weights", ("1e5", "1e3")), ("slack_weights", (True, 1.0)),
    ("du_slack_weights", "12"),
    ("feas_tol", True), ("feas_tol", "1e-6"),
    ("time_limit", True), ("time_limit", "0.01"), ("iter_limit", True),
    ("screen", True), ("screen", "8"),
    ("backend", 1), ("backup", 1), ("terminal", 1), ("qp_norm", ["1-norm"]),
    ("solver_options", {"daqp": 1}), ("solver_options", "daqp"),
])
def test_gcmpc_settings_refuse_a_value_of_the_wrong_type(field, value):
    with pytest.raises(GCMPCError, match=field):
        GCMPCSettings(**{field: value})


@pytest.mark.parametrize("value", ["0.1", True, ["0.1"]])
def test_gcmpc_settings_refuse_a_terminal_rate_that_is_no_number(value):
    with pytest.raises(GCMPCError, match="terminal_du_max"):
        GCMPCSettings(terminal="invariant", terminal_du_max=value)


def test_gcmpc_settings_keep_the_right_types():
    s = GCMPCSettings(soft=np.bool_(True), du_weight=np.float64(0.5), du_horizon=np.int64(3),
                      iter_limit=np.int64(5), slack_weights=np.array([1e5, 1e3]), screen=8,
                      time_limit=1, terminal="invariant", terminal_du_max=np.array([0.1]))
    assert s.soft is True and s.du_horizon == 3 and type(s.du_horizon) is int
    assert s.iter_limit == 5 and type(s.iter_limit) is int
    assert s.slack_weights == (1e5, 1e3) and s.terminal_du_max == (0.1,)
    assert GCMPCSettings(du_horizon=True).du_horizon is True
    assert GCMPCSettings().soft is False


@pytest.mark.parametrize("field,value", [
    ("uncertain", "false"), ("uncertain", 0), ("vx_cell", "true"), ("horizon", True),
    ("Ts", "0.02"), ("Ts", True), ("Ts", float("nan")), ("Ts", -0.02), ("force_scale", 0.0),
    ("force_scale", "1000"), ("eps_fraction", 1.5), ("eps_fraction", float("nan")),
    ("eps_fraction", True), ("slip_window_deg", -1.0), ("slip_window_deg", "2"),
    ("slip_window_deg", float("inf")), ("rear_slip", "tangent"), ("r_max_form", "other"),
    ("vx_grid", ["5", "10"]), ("vx_grid", [True, 5.0]), ("vx_grid", "59"),
    ("alpha_grid_deg", ["0"]), ("alpha_grid_deg", [float("nan")]), ("alpha_grid_deg", "12"),
    ("vx_refine", True), ("box", "default"), ("params", None), ("weights", {}),
])
def test_design_spec_refuses_a_value_of_the_wrong_type(field, value):
    with pytest.raises(ValueError, match=field):
        DesignSpec(**{field: value})


def test_design_spec_keeps_its_values_and_its_cache_key():
    """The type checks only refuse: an accepted spec keeps its values, and the checks are not
    in the source that the cache key hashes (they change no design)."""
    import inspect

    from gcmpc_fmu import schedule

    s = DesignSpec(vx_grid=[5, 10.0], alpha_grid_deg=np.array([-1.0, 1.0]), uncertain=False,
                   slip_window_deg=1, horizon=12, Ts=0.05)
    assert s.vx_grid == (5.0, 10.0) and s.alpha_grid_deg == (-1.0, 1.0)
    assert s.uncertain is False and s.horizon == 12
    assert "_check_spec_types" not in inspect.getsource(DesignSpec)
    assert DesignSpec().key() == DesignSpec(vx_grid=list(schedule.DEFAULT_VX_GRID)).key()


@pytest.mark.parametrize("opts,named", [
    ({"time_limit": "x"}, "time_limit must be a finite number"),
    ({"iter_limit": -5}, "iter_limit must be a finite number"),
    ({"iter_limit": 2.5}, r"iter_limit must be an integer in \[1, "),
    ({"iter_limit": 0}, r"iter_limit must be an integer in \[1, "),
    ({"iter_limit": 1e30}, r"iter_limit must be an integer in \[1, 2147483647\]"),
    ({"iter_limit": True}, "iter_limit must be a finite number"),
    ({"cycle_tol": 1.5}, r"cycle_tol must be an integer in \[0, "),
    ({"primal_tol": float("nan")}, "primal_tol must be a finite number"),
    ({"dual_tol": float("inf")}, "dual_tol must be a finite number"),
    ({"kernel": "yes"}, "kernel must be True or False"),
    ({"native_soft": 1}, "native_soft must be True or False"),
    ({"library": 3}, "library must be a path"),
    ({"screen_keep": -1}, "screen_keep must be an integer"),
    ({"screen_keep": 2**31}, "screen_keep must be an integer"),
    ({"foo": 1}, r"unknown DAQP setting\(s\) \['foo'\]"),
])
def test_das_settings_refuse_a_daqp_option_daqp_cannot_take(opts, named):
    """A bad value of the "daqp" solver options is refused when the settings are made, by
    name (before: a mistyped time_limit or a negative iter_limit reached DAQP, which raised a
    TypeError in its binding at the first solve or ran with a nonsense limit)."""
    with pytest.raises(ValueError, match=named):
        DasSettings(solver_options={"daqp": opts})


def test_das_settings_keep_good_daqp_options():
    good = {"iter_limit": 400, "time_limit": 0.0, "cycle_tol": 10, "primal_tol": 1e-6,
            "native_soft": False, "screen_keep": 0, "screen_slack": 0.02}
    assert DasSettings(solver_options={"daqp": good}).solver_options["daqp"] == good
