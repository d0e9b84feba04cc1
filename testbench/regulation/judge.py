"""The FMVSS 126 judging of any bench run driven by a sine with dwell, for the master: a
campaign or falsification run of ``sine_with_dwell`` gets its ``summary["regulation"]`` block,
whose ``margins`` become the ``regulation/<name>`` robustness margins (docs/falsification.md).
Imports the criteria and the driver only, so that :mod:`testbench.master` can use it without
importing the procedures (which run the master)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from testbench.regulation.criteria import sine_with_dwell_metrics

if TYPE_CHECKING:
    from testbench.run_setup import RunSetup

__all__ = ["judge_run", "mark_failed_run"]


def mark_failed_run(block: dict[str, Any], error: str | None) -> dict[str, Any]:
    """``block`` of a run the bench could not complete (a plant, controller or interface error,
    a stop signal): a FAIL with the bench's error, whatever its rows so far say, and no
    criterion margins (the run's score is its envelope's up to the failure)."""
    block["pass"] = False
    block["error"] = error or "the run did not complete"
    block["margins"] = {}
    return block


def judge_run(setup: RunSetup, ts: Any, completed: bool = True,
              run_error: str | None = None) -> dict[str, Any] | None:
    """The FMVSS 126 block of any bench run whose driver is a sine with dwell (a campaign or
    falsification run of ``sine_with_dwell``, say), None for other drivers: A and the amplitude
    in handwheel degrees from the driver (its road-wheel A times the vehicle's ratio, the
    handwheel cap applied), judged as :func:`sine_with_dwell_run` judges. ``ts``: the run's
    columns, a mapping by name (``timeseries.csv`` read) or a callable
    (:class:`testbench.results.Columns`). The block's ``margins`` become the
    ``regulation/<name>`` robustness margins when it is in ``summary["regulation"]`` as the
    master computes the score (see docs/falsification.md). ``completed`` False (``run_error``
    the bench's error): :func:`mark_failed_run`."""
    from testbench.maneuvers import SineWithDwellDriver

    drv = setup.scenario.driver(setup.vehicle.steering_ratio)
    if not isinstance(drv, SineWithDwellDriver):
        return None
    ratio = setup.vehicle.steering_ratio
    A_deg = drv.reference_angle_deg * ratio
    amp = abs(drv.amplitude_deg) * ratio
    col = ts if callable(ts) else ts.__getitem__
    try:
        res = sine_with_dwell_metrics(
            *(col(k) for k in ("t", "handwheel", "r", "vx", "vy", "psi", "ay")),
            direction=drv.direction, amplitude_deg=amp, reference_angle_deg=A_deg,
            gvwr_kg=setup.vehicle.m)
    except (KeyError, IndexError, ValueError) as exc:
        block = {"standard": "FMVSS126", "direction": drv.direction, "amplitude_deg": amp,
                 "pass": None, "error": f"{type(exc).__name__}: {exc}", "margins": {},
                 "A_deg": A_deg}
    else:
        block = {**res.as_summary(), "A_deg": A_deg}
    return block if completed else mark_failed_run(block, run_error)
