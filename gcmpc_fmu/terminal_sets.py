"""Robust invariant terminal sets of the vehicle's scheduled designs (issue #11 item 3).

State x = (vy_ref, r_ref, delta_ref, vy, r, 1) (:mod:`gcmpc_fmu.afi`). The driver-reference
states and the held driver input delta_ref never move the vehicle states (vy, r) the envelope
rows constrain, and the constant state is 1: the pre-set iteration in all six states does not
terminate (delta_ref and the constant are modes at eigenvalue 1). Here each design's set is
computed on the controllable subsystem (:func:`gcmpc_fmu.gcmpc.terminal.design_terminal_set`):
the terminal law is ``GAIN_SCALE`` times the design's last gain on (vy, r), its constant
column kept and its reference columns 0 (it stabilizes (vy, r) and does not track the driver),
the constant state is a parameter held at 1, so the set is a polytope in (vy, r) (with the
constant's affine terms) times every reference value. The full gain makes the set small (the
input rows bind first: |r| <= 0.12 rad/s at 10 m/s against the envelope's 0.88) and leaves 27
of the 63 designs with a set; 0.1 of it gives 41 designs with a set and |r| up to 0.6-0.78
rad/s; 0 (no feedback) 37 designs (``python -m gcmpc_fmu.terminal_sets`` prints them).
Each set is verified a posteriori (every facet x every vertex matrix, by LP).

A design without a set (empty for its model: e.g. an uncertain affine term of the rear axle
larger than the envelope leaves room for) is reported by name, with the error, in the result;
the controller then runs that grid point without a terminal constraint and says so
(``GCMPCController.terminal_missing``).

Rate-aware sets (``du_max``, :func:`design_set`): the same law and slice in (x, u_prev), which
also keep |u - u_prev| <= du_max under the law (:func:`gcmpc_fmu.gcmpc.terminal.rate_augmented`);
``lazy=True`` computes a grid point's set when it is first asked for (:class:`LazyTerminalSets`).

Cache: next to the schedule's (``$GCMPC_FMU_CACHE`` or ``~/.cache/gcmpc-fmu``), keyed by the
schedule's key (everything entering the designs), the uncertainty form and the source of
this module and of :mod:`gcmpc_fmu.gcmpc.terminal`.
"""

from __future__ import annotations

import hashlib
import os
import pickle
import tempfile
from pathlib import Path

import numpy as np

from gcmpc_fmu.gcmpc import terminal as _terminal
from gcmpc_fmu.gcmpc.terminal import TerminalSet, TerminalSetError, design_terminal_set
from gcmpc_fmu.schedule import GainSchedule, cache_dir

__all__ = ["CONSTANT_STATE", "GAIN_SCALE", "LazyTerminalSets", "design_set",
           "schedule_terminal_sets", "terminal_gain"]

CONSTANT_STATE = 5  # index of the constant state x_6 = 1 of the AFI model
GAIN_SCALE = 0.1  # terminal law: this fraction of K_{N-1} on (vy, r)
VEHICLE_STATES = (3, 4)  # vy, r


def terminal_gain(design) -> np.ndarray:
    """GAIN_SCALE K_{N-1} on (vy, r), K_{N-1}'s constant column, 0 on the references."""
    K = design.K[-1]
    Kf = np.zeros_like(K)
    Kf[:, list(VEHICLE_STATES)] = GAIN_SCALE * K[:, list(VEHICLE_STATES)]
    Kf[:, CONSTANT_STATE] = K[:, CONSTANT_STATE]
    return Kf


def _key(schedule: GainSchedule, uncertainty: str, du_max: float | None = None) -> str:
    h = hashlib.sha256()
    h.update(schedule.spec.key().encode())
    h.update(uncertainty.encode())
    if du_max is not None:
        h.update(repr(float(du_max)).encode())
    for mod in (_terminal.__file__, __file__):
        h.update(Path(mod).read_bytes())
    return h.hexdigest()


def design_set(gp, uncertainty: str, du_max: float | None = None) -> TerminalSet | str:
    """The terminal set of one grid point's design, or the named reason why it has none.
    ``du_max`` [scaled force per step]: the rate-aware set in (x, u_prev)
    (:func:`gcmpc_fmu.gcmpc.terminal.design_terminal_set`)."""
    try:
        return design_terminal_set(gp.design, uncertainty, Kf=terminal_gain(gp.design),
                                   fixed={CONSTANT_STATE: 1.0}, time_limit=10.0, du_max=du_max)
    except TerminalSetError as exc:
        return f"{type(exc).__name__}: {exc}"


def _compute(schedule: GainSchedule, uncertainty: str,
             du_max: float | None = None) -> dict[tuple[int, int], object]:
    out: dict[tuple[int, int], object] = {}
    for i, row in enumerate(schedule.points):
        for j, gp in enumerate(row):
            if gp.design is None:
                continue
            out[(i, j)] = design_set(gp, uncertainty, du_max)
    return out


class LazyTerminalSets(dict):
    """{(i, j): set or reason} computed on first ``get`` of a grid point (the designs a run
    visits, not all of a refined schedule's); ``items()`` lists the points computed so far.
    In memory only."""

    def __init__(self, schedule: GainSchedule, uncertainty: str,
                 du_max: float | None = None) -> None:
        super().__init__()
        self._schedule, self._unc, self._du = schedule, uncertainty, du_max

    def get(self, key, default=None):  # type: ignore[override]
        if key not in self:
            i, j = key
            pts = self._schedule.points
            if not (0 <= i < len(pts) and 0 <= j < len(pts[i])) or pts[i][j].design is None:
                return default
            self[key] = design_set(pts[i][j], self._unc, self._du)
        return self[key]


def schedule_terminal_sets(schedule: GainSchedule, uncertainty: str = "block",
                           directory: Path | None = None, use_cache: bool = True,
                           du_max: float | None = None,
                           lazy: bool = False) -> dict[tuple[int, int], TerminalSet | str]:
    """{(i, j): the terminal set of ``schedule.points[i][j]``, or the named reason why it has
    none}, from the disk cache or computed (and stored). ``du_max``: rate-aware sets
    (:func:`design_set`); ``lazy``: a :class:`LazyTerminalSets` (no cache)."""
    if lazy:
        return LazyTerminalSets(schedule, uncertainty, du_max)
    if not use_cache:
        return _compute(schedule, uncertainty, du_max)  # type: ignore[return-value]
    d = Path(directory) if directory is not None else cache_dir()
    path = d / f"terminal-{_key(schedule, uncertainty, du_max)[:32]}.pkl"
    if path.exists():
        try:
            with path.open("rb") as fh:
                return pickle.load(fh)
        except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
            pass
    sets = _compute(schedule, uncertainty, du_max)
    d.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=d, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            pickle.dump(sets, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)  # atomic: concurrent writers leave one complete file
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return sets  # type: ignore[return-value]


def main() -> None:
    """Print, per grid design, its terminal set (facets, the largest |r| in it) or why none."""
    from scipy.optimize import linprog

    from gcmpc_fmu.schedule import DesignSpec, load_schedule

    sched = load_schedule(DesignSpec())
    for unc in ("box", "block"):
        sets = schedule_terminal_sets(sched, unc)
        have = [k for k, v in sets.items() if not isinstance(v, str)]
        print(f"{unc}: {len(have)} of {len(sets)} designs have a set")
        for (i, j), ts in sorted(sets.items()):
            gp = sched.points[i][j]
            where = f"  vx {gp.vx:5.1f} m/s, alpha_hat_r {np.degrees(gp.alpha_hat_r):+.0f} deg:"
            if isinstance(ts, str):
                print(where, ts)
                continue
            c = np.zeros(ts.A.shape[1])
            c[VEHICLE_STATES[1]] = -1.0
            bounds = [(None, None)] * ts.A.shape[1]
            bounds[CONSTANT_STATE] = (1.0, 1.0)
            for k in range(3):
                bounds[k] = (0.0, 0.0)
            res = linprog(c, A_ub=ts.A, b_ub=ts.b, bounds=bounds, method="highs")
            print(where, f"{ts.A.shape[0]} facets, max r {-res.fun:.3f} rad/s, invariance "
                  f"check {ts.check['invariance_max']:.1e}")


if __name__ == "__main__":
    main()
