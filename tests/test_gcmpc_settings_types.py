"""The GCMPC library's settings (``GCMPCSettings``) check the type of every field at the door
and name it: a settings file or a command line gives values as typed, ``bool("false")`` is True
and ``float("1e5")`` a number, so a string, a bool where a number is meant or a string read
letter by letter as a pair is refused, not reinterpreted."""

from __future__ import annotations

import numpy as np
import pytest

from gcmpc_fmu.gcmpc import GCMPCError, GCMPCSettings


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

