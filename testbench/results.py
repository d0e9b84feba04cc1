"""Per-run results on disk: the time series (CSV, streamed) and the summary (JSON).

The CSV is written row by row and flushed every step, so a run that fails part-way leaves the
time series up to the failure; the summary is written at the end in every case (``completed``,
``error`` say how the run ended). Column units: SI (s, m/s, rad/s, rad, N); see ``COLUMN_UNITS``.
"""

from __future__ import annotations

import csv
import json
import math
import operator
from collections import Counter
from pathlib import Path
from typing import IO, Any

import numpy as np

COLUMN_UNITS = {
    "t": "s", "vx": "m/s", "vy": "m/s", "r": "rad/s", "ay": "m/s2", "alpha_f": "rad",
    "alpha_r": "rad", "Fyf": "N", "Fyr": "N", "delta": "rad", "X": "m", "Y": "m", "psi": "rad",
    "beta": "rad", "handwheel": "rad", "delta_driver": "rad", "delta_cmd": "rad",
    "delta_applied": "rad", "Fyf_des": "N", "slack": "-", "cost_bound": "-",
    "r_max_ctrl": "rad/s", "alpha_r_max_ctrl": "rad", "Fyf_max_ctrl": "N",
    "r_max_true": "rad/s", "alpha_r_peak_true": "rad", "alpha_f_peak_true": "rad",
    "Fyf_peak_true": "N", "r_max_robust": "rad/s", "alpha_r_peak_robust": "rad",
    "alpha_f_peak_robust": "rad", "Fyf_peak_robust": "N", "vy_ref": "m/s", "r_ref": "rad/s",
    "ax_cmd": "m/s2",
    "t_ctrl": "s", "t_fmu": "s",
}


class TimeSeriesWriter:
    """Streams rows (dicts) to ``timeseries.csv``; the columns are fixed by the first row (a
    later row's extra keys are not written, a missing key is an empty cell).

    Rows reach the file every ``flush_every`` rows and at :meth:`close` (which the master calls
    whatever happened, so a failed run keeps every row up to the failure); formatting is
    ``repr`` of each float (round-trip exact), ``nan`` for any non-finite float."""

    def __init__(self, path: Path | None, flush_every: int = 50) -> None:
        self.path = path  # None: the rows are kept (``rows``), no file is written
        self._fh: IO[str] | None = path.open("w", newline="") if path is not None else None
        self._closed = False
        self._writer: Any = None
        self._keys: list[str] = []
        self._flush_every = max(1, int(flush_every))
        self._pending = 0
        self.rows: list[dict[str, Any]] = []

    def write(self, row: dict[str, Any]) -> None:
        self.write_many([row])

    def write_many(self, rows: list[dict[str, Any]]) -> None:
        """:meth:`write` of each of ``rows`` in turn (one ``writerows`` call)."""
        assert not self._closed, "writer is closed"
        if not rows:
            return
        self.rows.extend(rows)
        if self._fh is None:
            return
        if self._writer is None:
            self._keys = list(rows[0])
            self._writer = csv.writer(self._fh)
            self._writer.writerow(self._keys)
        keys = self._keys
        self._writer.writerows([_fmt_row(row, keys) for row in rows])
        self._pending += len(rows)
        if self._pending >= self._flush_every:
            self._fh.flush()
            self._pending = 0

    def close(self) -> None:
        self._closed = True
        if self._fh is not None:
            self._fh.close()
            self._fh = None


_INF = math.inf


def _finite_max(a: np.ndarray) -> float:
    """np.nanmax without its warning: the largest entry that is not NaN, NaN when every entry
    is (an external ECU reports no slack)."""
    known = a[~np.isnan(a)]
    return float(known.max()) if known.size else math.nan


def _fmt_row(row: dict[str, Any], keys: list[str]) -> list[Any]:
    """The CSV cells of ``row`` in the order ``keys`` (:func:`_fmt` of each; a missing key is an
    empty cell): the common float cells inline."""
    get = row.get
    out = []
    for k in keys:
        v = get(k, "")
        if v.__class__ is float:
            out.append(v if -_INF < v < _INF else "nan")
        else:
            out.append(_fmt(v))
    return out


def _fmt(v: Any) -> Any:
    if v.__class__ is float:  # the common case: csv writes str(v) == repr(v)
        return v if -_INF < v < _INF else "nan"
    if isinstance(v, float):  # other floats (numpy scalars): their repr
        return repr(v) if math.isfinite(v) else "nan"
    return v


def read_timeseries(path: Path) -> dict[str, np.ndarray | list[str]]:
    """Read a ``timeseries.csv`` back: numeric columns as float arrays, others as str lists."""
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    out: dict[str, np.ndarray | list[str]] = {}
    if not rows:
        return out
    for key in rows[0]:
        col = [r[key] for r in rows]
        try:
            out[key] = np.array([float(c) for c in col])
        except ValueError:
            out[key] = col
    return out


def _ratio_max(num: np.ndarray, den: np.ndarray) -> float:
    ok = np.isfinite(num) & np.isfinite(den) & (den > 0)
    return float(np.max(np.abs(num[ok]) / den[ok])) if ok.any() else math.nan


# the numeric columns the summary reads (and the robustness figures, a subset of them)
SUMMARY_COLUMNS = ("t_ctrl", "r", "alpha_r", "Fyf", "alpha_f", "r_max_robust", "r_max_true",
                   "r_max_ctrl", "alpha_r_peak_robust", "alpha_r_peak_true",
                   "alpha_f_peak_robust", "alpha_f_peak_true", "Fyf_des", "Fyf_peak_robust",
                   "Fyf_peak_true", "Fyf_max_ctrl", "slack", "r_ref", "vy", "vy_ref",
                   "delta_cmd", "delta_driver")


class Columns:
    """The numeric columns of a run's rows, each extracted once (``cols("r")``: float array,
    NaN where a row lacks the key); shared by the summary and the robustness figures."""

    def __init__(self, rows: list[dict[str, Any]]) -> None:
        self.rows = rows
        self._cache: dict[str, np.ndarray] = {}

    def prefetch(self, names: tuple[str, ...]) -> None:
        """Extract ``names`` at once (one C-level item getter per row) when every row has them
        all; otherwise (or on a value that is not a number) each is extracted on use."""
        todo = tuple(n for n in dict.fromkeys(names) if n not in self._cache)
        if len(todo) < 2 or not self.rows:
            return
        get = operator.itemgetter(*todo)
        try:
            table = np.array([get(r) for r in self.rows], dtype=float)
        except (KeyError, TypeError, ValueError):
            return
        for j, name in enumerate(todo):
            column = np.ascontiguousarray(table[:, j])
            if not np.isnan(column).any():  # a NaN may have been a None: float() decides
                self._cache[name] = column

    def __call__(self, name: str) -> np.ndarray:
        a = self._cache.get(name)
        if a is None:
            nan = math.nan
            a = np.fromiter((float(r.get(name, nan)) for r in self.rows), dtype=float,
                            count=len(self.rows))
            self._cache[name] = a
        return a


def summarize(rows: list[dict[str, Any]], cols: Columns | None = None) -> dict[str, Any]:
    """The run's figures from its rows (the same numbers the CSV holds); ``cols``: the rows'
    :class:`Columns` when the caller has them."""
    if not rows:
        return {"steps": 0}
    col = cols if cols is not None and cols.rows is rows else Columns(rows)
    col.prefetch(SUMMARY_COLUMNS)

    t_ctrl = col("t_ctrl") * 1e3
    status = Counter(str(r.get("status", "")) for r in rows)
    r, ar = col("r"), col("alpha_r")
    fyf = col("Fyf")
    alpha_f = col("alpha_f")
    summary: dict[str, Any] = {
        "steps": len(rows),
        "t_end": float(rows[-1]["t"]),
        "max_abs_r_over_r_max": {
            "robust": _ratio_max(r, col("r_max_robust")),
            "true": _ratio_max(r, col("r_max_true")),
            "controller": _ratio_max(r, col("r_max_ctrl")),
        },
        "max_abs_alpha_r_over_peak": {
            "robust": _ratio_max(ar, col("alpha_r_peak_robust")),
            "true": _ratio_max(ar, col("alpha_r_peak_true")),
        },
        "max_abs_alpha_f_over_peak": {
            "robust": _ratio_max(alpha_f, col("alpha_f_peak_robust")),
            "true": _ratio_max(alpha_f, col("alpha_f_peak_true")),
        },
        # robust: the desired force against the no-saturation force of the box; true: the
        # actual force against the peak of the tire in force (how close to saturation)
        "max_abs_Fyf_over_limit": {
            "robust": _ratio_max(col("Fyf_des"), col("Fyf_peak_robust")),
            "true": _ratio_max(fyf, col("Fyf_peak_true")),
            "controller": _ratio_max(col("Fyf_des"), col("Fyf_max_ctrl")),
        },
        "slack": {"max": _finite_max(col("slack")) if rows else 0.0,
                  "steps_with_slack": int(np.sum(col("slack") > 1e-6))},
        "status_counts": dict(status),
        "controller_time_ms": {
            "median": float(np.median(t_ctrl)),
            "p99": float(np.percentile(t_ctrl, 99)),
            "max": float(np.max(t_ctrl)),
        },
        "tracking_rms": {
            "r_minus_r_ref": float(np.sqrt(np.nanmean((r - col("r_ref")) ** 2))),
            "vy_minus_vy_ref": float(np.sqrt(np.nanmean((col("vy") - col("vy_ref")) ** 2))),
            "delta_cmd_minus_driver": float(
                np.sqrt(np.nanmean((col("delta_cmd") - col("delta_driver")) ** 2))),
        },
    }
    summary["envelope_missed_by"] = envelope_misses(summary)
    return summary


ENVELOPE_KEYS = ("max_abs_r_over_r_max", "max_abs_alpha_r_over_peak", "max_abs_alpha_f_over_peak",
                 "max_abs_Fyf_over_limit")


def envelope_misses(summary: dict[str, Any]) -> dict[str, float]:
    """Every envelope ratio above 1, as the fraction by which its limit was exceeded
    (``{"max_abs_r_over_r_max/robust": 0.046, ...}``); empty when the envelope held."""
    out: dict[str, float] = {}
    for key in ENVELOPE_KEYS:
        for kind, ratio in summary.get(key, {}).items():
            if isinstance(ratio, float) and math.isfinite(ratio) and ratio > 1.0:
                out[f"{key}/{kind}"] = ratio - 1.0
    return out


def clean_json(o: Any) -> Any:
    """NaN / Inf become null so the file is strict JSON."""
    if isinstance(o, dict):
        return {k: clean_json(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [clean_json(v) for v in o]
    if isinstance(o, float | np.floating) and not math.isfinite(float(o)):
        return None
    return o


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` atomically as strict JSON (NaN -> null)."""
    tmp = path.with_suffix(".json.tmp")
    text = json.dumps(clean_json(data), indent=2, default=json_default, allow_nan=False)
    tmp.write_text(text + "\n")
    tmp.replace(path)


def json_default(o: Any) -> Any:
    if isinstance(o, np.floating | np.integer):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serializable: {type(o).__name__}")
