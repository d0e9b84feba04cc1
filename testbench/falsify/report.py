"""The falsification report, from the stores only (``OUT/<search>/<phase>/runs.jsonl``).

Per search (maneuver x controller): the minimum robustness found by CMA-ES and by uniform random
sampling on the same budget, the evaluations with negative robustness (violations) and the first
one, the failures; the best-so-far robustness against evaluations (figure); the worst runs over
both phases, each written as ``OUT/<search>/worst/<rank>/`` (``scenario.toml``, ``run.json``
with the point, seed and the ``gcmpc-bench run`` command that replays it), replayed in this
process (``replay/``: time series, checked identical to the stored summary up to timing) and
drawn as Figure 3 (:func:`testbench.figures.figure3`). ``report.json`` holds every number,
``report.md`` the tables and figures.
"""

from __future__ import annotations

import json
import math
import shlex
from pathlib import Path
from typing import Any

import numpy as np

from testbench.campaign.spec import scenario_toml
from testbench.campaign.store import RunStore, physics_view
from testbench.falsify.diagnose import describe, diagnose
from testbench.falsify.spec import FalsifySpec, Search
from testbench.results import clean_json, json_default

PHASE_NAMES = {"search": "CMA-ES", "random": "random"}


def _records(spec: FalsifySpec, out_dir: Path, s: Search, phase: str) -> list[dict[str, Any]]:
    recs = RunStore(out_dir / s.label / phase).load()
    return [recs[i] for i in sorted(recs) if i < spec.budget]


def best_so_far(scores: list[float]) -> list[float]:
    return [float(x) for x in np.minimum.accumulate(np.asarray(scores, dtype=float))] \
        if scores else []


def replay_command(spec: FalsifySpec, rec: dict[str, Any], run_dir: Path,
                   plant: str | None) -> tuple[str, bool]:
    """The ``gcmpc-bench run`` that replays ``rec`` from its scenario file (which holds the
    friction level, ``[tires] friction``, and on a CAN path the ``[can]`` table with the fault
    seed: ``--bus`` the run's), and whether it is exact (it is unless the controller
    has a ``[controller_config]``, which the command lacks)."""
    cmd = ["gcmpc-bench", "run", str(run_dir / "scenario.toml"), "--controller",
           str(rec["controller"]), "--seed", str(rec["seed"]), "--bus",
           str(rec.get("bus") or "none")]
    if rec.get("friction_told") is False:  # a model-based controller kept its nominal friction
        cmd += ["--friction-unknown"]
    if plant:
        cmd += ["--plant", str(plant)]
    if rec.get("interface"):
        cmd += ["--interface", str(rec["interface"])]
    cmd += ["--out", str(run_dir / "replay-bench")]
    return shlex.join(cmd), not rec.get("controller_config")


def write_worst(spec: FalsifySpec, out_dir: Path, s: Search, rank: int, rec: dict[str, Any],
                plant: str | None, replay: bool = True) -> dict[str, Any]:
    """Write one worst run's folder (scenario, point, command); replay it when asked."""
    from testbench.campaign.runner import execute_run, resolve_plant

    run = spec.run(s, rec["phase"], int(rec["index"]), np.asarray(rec["u"]))
    d = out_dir / s.label / "worst" / f"{rank}"
    d.mkdir(parents=True, exist_ok=True)
    (d / "scenario.toml").write_text(scenario_toml(run.scenario))
    fmu = run.plant or resolve_plant(spec.campaign, plant)
    cmd, exact = replay_command(spec, rec, d, fmu)
    info = {"search": s.label, "phase": rec["phase"], "index": int(rec["index"]),
            "score": rec["score"], "seed": int(rec["seed"]), "controller": rec["controller"],
            "friction": rec["friction"], "friction_told": rec.get("friction_told"),
            "vehicle_mu": ((rec["summary"].get("setup") or {}).get("vehicle") or {}).get("mu"),
            "speed": rec["speed"], "params": rec["params"],
            "u": rec["u"], "robustness": rec["summary"].get("robustness"),
            "objective_argmin": objective_argmin(spec, rec["summary"].get("robustness") or {}),
            "bus": run.bus, "can": dict(run.scenario.can) if run.bus != "none" else None,
            "command": cmd, "command_is_exact": exact, "plant": fmu}
    if replay:
        summary = execute_run(run, fmu, str(d / "replay"), "all")
        info["replay_identical"] = (clean_json(physics_view(summary))
                                    == clean_json(physics_view(rec["summary"])))
        if info["objective_argmin"]:
            info["diagnosis"] = diagnose(d / "replay", info["objective_argmin"], summary)
    (d / "run.json").write_text(json.dumps(clean_json(info), indent=2, default=json_default,
                                           allow_nan=False) + "\n")
    return info


def compute_report(spec: FalsifySpec, out_dir: Path, plant: str | None = None,
                   phases: tuple[str, ...] = ("search", "random"),
                   replay: bool = True) -> dict[str, Any]:
    searches = []
    for s in spec.searches:
        entry: dict[str, Any] = {"search": s.label, "controller": s.controller,
                                 "maneuver": spec.campaign.maneuvers[s.maneuver].label,
                                 "phases": {}}
        pool = []
        for phase in phases:
            recs = _records(spec, out_dir, s, phase)
            scores = [float(r["score"]) for r in recs]
            neg = [int(r["index"]) for r in recs if r["score"] < 0.0]
            argmins = [m for r in recs if r["score"] < 0.0
                       for m in _violated(spec, r["summary"].get("robustness") or {})]
            entry["phases"][phase] = {
                "evaluations": len(recs), "min": min(scores) if scores else None,
                "violations": len(neg), "first_violation": neg[0] + 1 if neg else None,
                "failed": sum(1 for r in recs if r.get("status") != "ok"),
                "violated_margins": {m: argmins.count(m) for m in sorted(set(argmins))},
                "best_so_far": best_so_far(scores)}
            pool += recs
        ranked = sorted(pool, key=lambda r: (r["score"], r["phase"], int(r["index"])))
        entry["worst"] = [write_worst(spec, out_dir, s, k, r, plant, replay)
                          for k, r in enumerate(ranked[: spec.worst])]
        searches.append(entry)
    return {"falsify": spec.as_dict(), "budget": spec.budget, "phases": list(phases),
            "searches": searches}


def _progress_figure(report: dict[str, Any], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for k, s in enumerate(report["searches"]):
        for phase, ls in (("search", "-"), ("random", "--")):
            p = s["phases"].get(phase)
            if p and p["best_so_far"]:
                ax.plot(np.arange(1, len(p["best_so_far"]) + 1), p["best_so_far"], ls=ls,
                        color=f"C{k}", label=f"{s['search']} ({PHASE_NAMES[phase]})")
    ax.axhline(0.0, color="k", lw=1)
    ax.set_xlabel("evaluations")
    ax.set_ylabel("minimum robustness so far (< 0: violation)")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _objective_margins(spec: FalsifySpec, rob: dict[str, Any]) -> dict[str, float]:
    """The margins the objective takes (``spec.margins``, default all) that the run has."""
    names = spec.margins or [k for k in rob if k not in ("min", "argmin")]
    return {k: float(rob[k]) for k in names
            if isinstance(rob.get(k), int | float) and math.isfinite(rob[k])}


def _violated(spec: FalsifySpec, rob: dict[str, Any]) -> list[str]:
    return [k for k, v in _objective_margins(spec, rob).items() if v < 0.0]


def objective_argmin(spec: FalsifySpec, rob: dict[str, Any]) -> str | None:
    m = _objective_margins(spec, rob)
    return min(m, key=lambda k: m[k]) if m else None


def _true_min(rob: dict[str, Any]) -> float | None:
    """The robustness against the true limits only (the tire in force)."""
    vals = [v for k, v in rob.items() if k.endswith("/true") and isinstance(v, float)]
    return min(vals) if vals else None


def _f(x: Any, fmt: str = ".4f") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else (
        format(x, fmt) if isinstance(x, float) else str(x))


def render_markdown(report: dict[str, Any], figs: dict[str, Path], base: Path) -> str:
    f = report["falsify"]
    objective = ", ".join(f["margins"]) if f["margins"] else "all margins"
    L = [f"# Falsification report: {f['name']}", "",
         f"File `{f['source']}` (fingerprint `{f['fingerprint']}`), seed {f['seed']}, budget "
         f"{report['budget']} evaluations per search and phase, {len(f['dimensions'])} "
         f"dimensions, CMA-ES popsize {f['popsize'] or 'default'}, sigma0 {f['sigma0']}; "
         f"score (objective): robustness min over {objective}.",
         "", "Robustness: the minimum over the run of each envelope margin 1 - |x|/limit (robust "
         "and true limits); negative = a limit exceeded (`testbench/robustness.py`).", "",
         "## Search vs uniform random sampling", "",
         "| search | phase | evaluations | min score | violating runs | first violation at "
         "| failed | violated margins |", "|---|---|---|---|---|---|---|---|"]
    for s in report["searches"]:
        for phase, p in s["phases"].items():
            name = PHASE_NAMES[phase]
            vm = ", ".join(f"{k} {v}" for k, v in p["violated_margins"].items()) or "-"
            L.append(f"| {s['search']} | {name} | {p['evaluations']} | {_f(p['min'])} "
                     f"| {p['violations']} | {_f(p['first_violation'])} | {p['failed']} | {vm} |")
    if "progress" in figs:
        L += ["", f"![progress]({figs['progress'].relative_to(base)})"]
    L += ["", "## Worst runs", ""]
    for s in report["searches"]:
        L += [f"### {s['search']}", "",
              "| rank | phase | evaluation | score | its margin | true limits only | friction "
              "| speed [m/s] | replay identical |", "|---|---|---|---|---|---|---|---|---|"]
        for k, w in enumerate(s["worst"]):
            rob = w.get("robustness") or {}
            L.append(f"| {k} | {w['phase']} | {w['index']} | {_f(w['score'])} "
                     f"| {w['objective_argmin']} | {_f(_true_min(rob))} | {w['friction']:.4g} "
                     f"| {w['speed']:.4g} "
                     f"| {w.get('replay_identical', 'not replayed')} |")
        L.append("")
        for k, w in enumerate(s["worst"]):
            note = "" if w["command_is_exact"] else "  # not exact: the controller config is " \
                "not expressible in gcmpc-bench run"
            L += ["```", f"# rank {k}: {w['search']} {w['phase']} #{w['index']}",
                  w["command"] + note, "```"]
            params = ", ".join(f"{n} = {v:.4g}" for n, v in w["params"].items()
                               if not n.startswith("tires."))
            if params:
                L += ["", f"Point: {params}; tire schedule in its scenario.toml.", ""]
            if w.get("diagnosis"):
                L += ["", f"Diagnosis (replay): {describe(w['diagnosis'])}", ""]
        p = figs.get(s["search"])
        if p is not None:
            L += ["", f"![worst {s['search']}]({p.relative_to(base)})", ""]
    return "\n".join(L) + "\n"


def write_report(spec: FalsifySpec, out_dir: Path, figures: bool = True,
                 plant: str | None = None, phases: tuple[str, ...] = ("search", "random")
                 ) -> Path:
    """Write ``OUT/report/report.json`` and ``report.md`` (+ figures); return the .md path."""
    from testbench.figures import figure3

    out_dir = Path(out_dir)
    rep = out_dir / "report"
    fig_dir = rep / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    report = compute_report(spec, out_dir, plant, phases, replay=figures)
    figs: dict[str, Path] = {}
    if figures:
        figs["progress"] = _progress_figure(report, fig_dir / "progress.png")
        for s in report["searches"]:
            if not s["worst"]:
                continue
            w = s["worst"][0]
            d = out_dir / s["search"] / "worst" / "0" / "replay"
            title = (f"worst {s['search']}: {w['phase']} #{w['index']}, robustness "
                     f"{w['score']:.3f} ({w['objective_argmin']})")
            try:
                figs[s["search"]] = figure3(d, fig_dir / f"worst-{s['search']}.png", title=title)
            except (ValueError, KeyError, OSError):
                continue
    (rep / "report.json").write_text(json.dumps(clean_json(report), indent=2,
                                                default=json_default, allow_nan=False) + "\n")
    md = rep / "report.md"
    md.write_text(render_markdown(report, figs, rep))
    return md
