"""The campaign report, computed from the per-run records only (``runs.jsonl``).

Per controller and maneuver (all tire samplings, speeds and friction levels of the group pooled)
and per cell:

- constraint violations, robust and true limits, from each run's summary: yaw rate
  ``max |r| / r_max``, rear slip ``max |alpha_r| / alpha_r_peak``, front force
  ``max |Fyf| / Fyf_peak``. A run violates a constraint when its ratio exceeds 1; the report
  gives the rate (violating runs / completed runs with the figure), and the size (largest and
  95th-percentile ratio, mean excess ``ratio - 1`` over the violating runs);
- tracking of the driver's intent: RMS of ``r - r_ref`` [rad/s] and ``vy - vy_ref`` [m/s]
  (bench's own linear-bicycle reference), mean / 95th percentile / max over runs;
- solver time [ms]: median of the runs' medians, 95th percentile of the runs' p99, max of the
  runs' maxima (per-step times pooled only through these per-run figures);
- the worst runs (by the largest true-limit ratio) with seeds and the command that replays each;
- failures with their messages.

Figures: histograms of the true-limit margins ``1 - ratio`` per controller (one figure per
maneuver), and the Figure-3 time traces of each group's worst run (replayed in this process if
its time series is not on disk). ``report.json`` holds every number (timing-dependent ones under
``timing``), ``report.md`` the tables and figures.
"""

from __future__ import annotations

import json
import math
import shlex
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from testbench.campaign.spec import CampaignSpec
from testbench.campaign.store import RunStore
from testbench.results import clean_json, json_default

METRICS = {  # label -> summary key
    "yaw_rate": "max_abs_r_over_r_max",
    "rear_slip": "max_abs_alpha_r_over_peak",
    "front_force": "max_abs_Fyf_over_limit",
}
KINDS = ("robust", "true")


def ratio(record: dict[str, Any], metric: str, kind: str) -> float | None:
    """A completed run's ratio for ``metric`` / ``kind``, or None where it has none."""
    if record.get("status") != "ok":
        return None
    v = (record.get("summary", {}).get(METRICS[metric]) or {}).get(kind)
    return float(v) if isinstance(v, int | float) and math.isfinite(v) else None


def severity(record: dict[str, Any]) -> float:
    """The run's largest true-limit ratio (-inf if it has none)."""
    vals = [ratio(record, m, "true") for m in METRICS]
    vals = [v for v in vals if v is not None]
    return max(vals) if vals else -math.inf


def _violation_stats(values: list[float]) -> dict[str, Any]:
    arr = np.array(values, dtype=float)
    viol = arr[arr > 1.0]
    return {
        "n": int(arr.size),
        "violations": int(viol.size),
        "rate": float(viol.size / arr.size) if arr.size else None,
        "max_ratio": float(arr.max()) if arr.size else None,
        "p95_ratio": float(np.percentile(arr, 95)) if arr.size else None,
        "mean_excess": float(np.mean(viol - 1.0)) if viol.size else 0.0,
    }


def _spread(values: list[float]) -> dict[str, Any]:
    arr = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if not arr.size:
        return {"mean": None, "p95": None, "max": None}
    return {"mean": float(arr.mean()), "p95": float(np.percentile(arr, 95)),
            "max": float(arr.max())}


def _num(d: Any, *keys: str) -> float | None:
    for k in keys:
        if not isinstance(d, dict):
            return None
        d = d.get(k)
    return float(d) if isinstance(d, int | float) and math.isfinite(d) else None


def group_stats(records: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in records if r.get("status") == "ok"]
    out: dict[str, Any] = {"runs": len(records), "ok": len(ok),
                           "failed": len(records) - len(ok), "violations": {}}
    for m in METRICS:
        out["violations"][m] = {
            k: _violation_stats([v for r in ok if (v := ratio(r, m, k)) is not None])
            for k in KINDS}
    out["tracking"] = {
        "r_minus_r_ref": _spread([_num(r["summary"], "tracking_rms", "r_minus_r_ref")
                                  for r in ok]),
        "vy_minus_vy_ref": _spread([_num(r["summary"], "tracking_rms", "vy_minus_vy_ref")
                                    for r in ok]),
    }
    med = [v for r in ok if (v := _num(r["summary"], "controller_time_ms", "median")) is not None]
    p99 = [v for r in ok if (v := _num(r["summary"], "controller_time_ms", "p99")) is not None]
    mx = [v for r in ok if (v := _num(r["summary"], "controller_time_ms", "max")) is not None]
    out["timing"] = {"solver_ms": {
        "median_of_medians": float(np.median(med)) if med else None,
        "p95_of_p99": float(np.percentile(p99, 95)) if p99 else None,
        "max": float(np.max(mx)) if mx else None}}
    return out


def replay_commands(record: dict[str, Any], spec: CampaignSpec, out_dir: Path) -> dict[str, str]:
    """``bench``: the single ``gcmpc-bench run`` of the run's saved scenario (its friction and
    whether it was told to the controller included: same setup, unless the campaign gave
    controller settings, which ``gcmpc-bench run`` cannot express); ``exact``: the campaign's
    own replay."""
    run_dir = Path(record.get("run_dir") or RunStore(out_dir).run_dir(int(record["index"])))
    plant = (record.get("summary", {}).get("plant") or {}).get("path")
    cmd = ["gcmpc-bench", "run", str(run_dir / "scenario.toml"), "--controller",
           str(record["controller"]), "--seed", str(record["seed"]), "--bus",
           str(record.get("bus") or "none"),
           "--out", str(out_dir / "replay" / f"{int(record['index']):05d}")]
    if plant:
        cmd += ["--plant", str(plant)]
    if record.get("interface"):
        cmd += ["--interface", str(record["interface"])]
    exact = ["gcmpc-bench", "campaign", spec.source, "--out", str(out_dir), "--replay",
             str(record["index"])]
    return {"bench": shlex.join(cmd), "exact": shlex.join(exact),
            "bench_is_exact": not record.get("controller_config")}


def compute_report(spec: CampaignSpec, out_dir: Path, worst_k: int = 3) -> dict[str, Any]:
    """Every number of the report, from ``runs.jsonl``."""
    records = sorted(RunStore(out_dir).load().values(), key=lambda r: int(r["index"]))
    by_group: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    by_cell: dict[tuple[Any, ...], list[dict[str, Any]]] = defaultdict(list)
    for r in records:
        by_group[(r["controller"], r["maneuver"])].append(r)
        by_cell[(r["controller"], r["maneuver"], r["tire"], r["speed"], r["friction"])].append(r)
    groups = []
    for (ctrl, man), recs in sorted(by_group.items()):
        g = {"controller": ctrl, "maneuver": man, **group_stats(recs)}
        ranked = sorted((r for r in recs if r.get("status") == "ok"),
                        key=lambda r: (-severity(r), int(r["index"])))
        g["worst"] = [{
            "index": int(r["index"]), "seed": int(r["seed"]), "tire": r["tire"],
            "speed": r["speed"], "friction": r["friction"], "severity": severity(r),
            "ratios_true": {m: ratio(r, m, "true") for m in METRICS},
            "ratios_robust": {m: ratio(r, m, "robust") for m in METRICS},
            "replay": replay_commands(r, spec, out_dir)} for r in ranked[:worst_k]]
        g["friction_told"] = sorted({str(r.get("friction_told")) for r in recs})
        groups.append(g)
    cells = []
    for (ctrl, man, tire, speed, fr), recs in sorted(by_cell.items(), key=lambda kv: str(kv[0])):
        st = group_stats(recs)
        cells.append({"controller": ctrl, "maneuver": man, "tire": tire, "speed": speed,
                      "friction": fr, "runs": st["runs"], "failed": st["failed"],
                      "violations_true": {m: st["violations"][m]["true"]["violations"]
                                          for m in METRICS},
                      "violations_robust": {m: st["violations"][m]["robust"]["violations"]
                                            for m in METRICS}})
    failures = [{"index": int(r["index"]), "controller": r["controller"],
                 "maneuver": r["maneuver"], "seed": int(r["seed"]), "error": r.get("error")}
                for r in records if r.get("status") != "ok"]
    return {
        "campaign": spec.as_dict(),
        "runs_expected": spec.n_runs,
        "runs_recorded": len(records),
        "runs_failed": len(failures),
        "groups": groups,
        "cells": cells,
        "failures": failures,
        "failure_messages": dict(Counter(str(f["error"]) for f in failures)),
    }


# ---------------------------------------------------------------------------------------------
# Figures and Markdown
# ---------------------------------------------------------------------------------------------
def _margin_histograms(records: list[dict[str, Any]], fig_dir: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = []
    for man in sorted({r["maneuver"] for r in records}):
        recs = [r for r in records if r["maneuver"] == man]
        ctrls = sorted({r["controller"] for r in recs})
        fig, axes = plt.subplots(1, len(METRICS), figsize=(4.2 * len(METRICS), 3.4))
        for ax, m in zip(np.atleast_1d(axes), METRICS, strict=True):
            vals = {c: [1.0 - v for r in recs if r["controller"] == c
                        and (v := ratio(r, m, "true")) is not None] for c in ctrls}
            allv = [v for vs in vals.values() for v in vs]
            if allv:
                lo, hi = min(min(allv), -0.05), max(max(allv), 0.05)
                bins = np.linspace(lo, hi, 25)
                for c in ctrls:
                    if vals[c]:
                        ax.hist(vals[c], bins=bins, alpha=0.5, label=c)
            ax.axvline(0.0, color="k", lw=1)
            ax.set_title(f"{m}: margin 1 - ratio (true)")
            ax.set_xlabel("margin (< 0: violation)")
            ax.set_ylabel("runs")
            ax.legend(fontsize=8)
        fig.suptitle(f"{man}: constraint margins per controller")
        fig.tight_layout()
        p = fig_dir / f"margins-{man}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        out.append(p)
    return out


def _worst_traces(report: dict[str, Any], spec: CampaignSpec, out_dir: Path, fig_dir: Path,
                  plant: str | None) -> dict[tuple[str, str], Path]:
    from testbench.campaign.runner import replay_run
    from testbench.figures import figure3

    store = RunStore(out_dir)
    out: dict[tuple[str, str], Path] = {}
    for g in report["groups"]:
        if not g["worst"]:
            continue
        w = g["worst"][0]
        run_dir = store.run_dir(w["index"])
        if not (run_dir / "timeseries.csv").exists():
            run_dir = out_dir / "replay" / f"{w['index']:05d}"
            if not (run_dir / "timeseries.csv").exists():
                replay_run(spec, w["index"], run_dir, plant)
        p = fig_dir / f"worst-{g['controller']}-{g['maneuver']}.png"
        title = (f"worst {g['maneuver']} / {g['controller']}: run {w['index']} "
                 f"(seed {w['seed']}, {w['tire']}, {w['speed']:g} m/s, mu x{w['friction']:g})")
        try:
            figure3(run_dir, p, title=title)
            out[(g["controller"], g["maneuver"])] = p
        except (ValueError, KeyError, OSError):
            continue
    return out


def _f(x: Any, fmt: str = ".3f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, fmt) if isinstance(x, float) else str(x)


def render_markdown(report: dict[str, Any], hist: list[Path], traces: dict[tuple[str, str], Path],
                    base: Path) -> str:
    c = report["campaign"]
    L = [f"# Campaign report: {c['name']}", "",
         f"Campaign file `{c['source']}` (fingerprint `{c['fingerprint']}`), seed {c['seed']}, "
         f"{c['n_cells']} cells x {c['runs_per_cell']} runs = {report['runs_expected']} runs; "
         f"{report['runs_recorded']} recorded, {report['runs_failed']} failed.", "",
         "Ratios are maxima over each run; a run violates a constraint when its ratio exceeds 1. "
         "Robust limits: worst case over the uncertainty box; true: the tire in force.", ""]
    L += ["## Violations per controller and maneuver", "",
          "| controller | maneuver | runs | failed | constraint | limits | violating | rate "
          "| max ratio | p95 ratio | mean excess |",
          "|---|---|---|---|---|---|---|---|---|---|---|"]
    for g in report["groups"]:
        for m in METRICS:
            for k in KINDS:
                s = g["violations"][m][k]
                L.append(f"| {g['controller']} | {g['maneuver']} | {g['runs']} | {g['failed']} "
                         f"| {m} | {k} | {s['violations']}/{s['n']} | {_f(s['rate'])} "
                         f"| {_f(s['max_ratio'])} | {_f(s['p95_ratio'])} "
                         f"| {_f(s['mean_excess'])} |")
    L += ["", "## Tracking of the driver's intent and solver time", "",
          "| controller | maneuver | rms(r - r_ref) mean / p95 / max [rad/s] "
          "| rms(vy - vy_ref) mean / p95 / max [m/s] | solver ms: median / p95(p99) / max "
          "| friction told |", "|---|---|---|---|---|---|"]
    for g in report["groups"]:
        tr, vy, ti = g["tracking"]["r_minus_r_ref"], g["tracking"]["vy_minus_vy_ref"], \
            g["timing"]["solver_ms"]
        L.append(f"| {g['controller']} | {g['maneuver']} "
                 f"| {_f(tr['mean'], '.4f')} / {_f(tr['p95'], '.4f')} / {_f(tr['max'], '.4f')} "
                 f"| {_f(vy['mean'], '.4f')} / {_f(vy['p95'], '.4f')} / {_f(vy['max'], '.4f')} "
                 f"| {_f(ti['median_of_medians'])} / {_f(ti['p95_of_p99'])} / {_f(ti['max'])} "
                 f"| {', '.join(g['friction_told'])} |")
    L += ["", "`friction told`: True = the controller was given the friction level, False = it "
          "used its nominal friction (campaign `friction_to_controller = never`), None = no "
          "model (pass-through).",
          "", "## Worst runs", ""]
    for g in report["groups"]:
        if not g["worst"]:
            continue
        L += [f"### {g['controller']} / {g['maneuver']}", "",
              "| run | seed | tire | speed [m/s] | friction | yaw (true) | rear slip (true) "
              "| front force (true) |", "|---|---|---|---|---|---|---|---|"]
        for w in g["worst"]:
            rt = w["ratios_true"]
            L.append(f"| {w['index']} | {w['seed']} | {w['tire']} | {w['speed']:g} "
                     f"| {w['friction']:g} | {_f(rt['yaw_rate'])} | {_f(rt['rear_slip'])} "
                     f"| {_f(rt['front_force'])} |")
        L.append("")
        for w in g["worst"]:
            note = "" if w["replay"]["bench_is_exact"] else (
                "  # withheld friction / controller settings not expressible in "
                "`gcmpc-bench run`: same plant motion, another controller design; exact:\n    "
                + w["replay"]["exact"])
            L += ["```", f"# run {w['index']}", w["replay"]["bench"] + note, "```"]
        p = traces.get((g["controller"], g["maneuver"]))
        if p is not None:
            L += ["", f"![worst {g['controller']} {g['maneuver']}]({p.relative_to(base)})", ""]
    L += ["## Constraint margins", ""]
    L += [f"![margins]({p.relative_to(base)})" for p in hist]
    L += ["", "## Per cell (true / robust violations: yaw, rear slip, front force)", "",
          "| controller | maneuver | tire | speed | friction | runs | failed | true | robust |",
          "|---|---|---|---|---|---|---|---|---|"]
    for cell in report["cells"]:
        vt, vr = cell["violations_true"], cell["violations_robust"]
        L.append(f"| {cell['controller']} | {cell['maneuver']} | {cell['tire']} "
                 f"| {cell['speed']:g} | {cell['friction']:g} | {cell['runs']} | {cell['failed']} "
                 f"| {'/'.join(str(vt[m]) for m in METRICS)} "
                 f"| {'/'.join(str(vr[m]) for m in METRICS)} |")
    if report["failures"]:
        L += ["", "## Failures", "", "| message | runs |", "|---|---|"]
        L += [f"| {msg.replace('|', '/')} | {n} |" for msg, n in
              report["failure_messages"].items()]
        L += ["", "Failed runs: " + ", ".join(str(f["index"]) for f in report["failures"])]
    return "\n".join(L) + "\n"


def write_report(spec: CampaignSpec, out_dir: Path, figures: bool = True,
                 plant: str | None = None, worst_k: int = 3) -> Path:
    """Write ``report/report.json`` and ``report/report.md`` (+ figures); return the .md path."""
    out_dir = Path(out_dir)
    rep_dir = out_dir / "report"
    fig_dir = rep_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    report = compute_report(spec, out_dir, worst_k)
    (rep_dir / "report.json").write_text(
        json.dumps(clean_json(report), indent=2, default=json_default, allow_nan=False) + "\n")
    hist: list[Path] = []
    traces: dict[tuple[str, str], Path] = {}
    if figures:
        records = list(RunStore(out_dir).load().values())
        hist = _margin_histograms(records, fig_dir)
        traces = _worst_traces(report, spec, out_dir, fig_dir, plant)
    md = rep_dir / "report.md"
    md.write_text(render_markdown(report, hist, traces, rep_dir))
    return md
