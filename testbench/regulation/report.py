"""The regulation report from ``results.json``: per plant and controller the FMVSS 126 table
(verdict, worst yaw-rate ratios, smallest counted displacement, every run), the ISO 3888-2
highest passing entry speed, the ISO 7401 step metrics; one figure per plant with the yaw-rate
ratios and the lateral displacement against the amplitude, per controller."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from testbench.regulation.criteria import SineWithDwellLimits


def _f(x: Any, fmt: str = ".3f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, bool):
        return "pass" if x else "FAIL"
    return format(x, fmt) if isinstance(x, float | int) else str(x)


def _num(x: Any) -> float:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) else math.nan


def _order(results: dict[str, Any], rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows sorted by plant, then controller, in the suite's order."""
    s = results.get("suite", {})
    plants = [Path(p).stem.split("-")[0] for p in s.get("plants", [])]
    ctrls = list(s.get("controllers", []))

    def key(r: dict[str, Any]) -> tuple[int, int]:
        pl, c = r.get("plant", ""), r.get("controller", "")
        return (plants.index(pl) if pl in plants else len(plants),
                ctrls.index(c) if c in ctrls else len(ctrls))

    return sorted(rows, key=key)


def replay_command(row: dict[str, Any], results: dict[str, Any]) -> str:
    """The ``gcmpc-bench run`` that repeats a judged run (its saved scenario, same plant and
    controller, no CAN bus: the path the procedures use)."""
    import shlex

    fmu = results.get("plants", {}).get(row["plant"], {}).get("fmu", "")
    return shlex.join(["gcmpc-bench", "run", str(Path(row["run_dir"]) / "scenario.toml"),
                       "--controller", row["controller"], "--bus", "none", "--plant", fmu,
                       "--out", str(Path(row["run_dir"]).with_name(
                           Path(row["run_dir"]).name + "-replay"))])


def _job_is(e: dict[str, Any], plant: str, fmu: str, ctrl: str, procedure: str) -> bool:
    """Whether the ``errors`` entry ``e`` is a job of (plant, controller, procedure)."""
    j = e.get("job", {})
    where = str(j.get("plant", ""))
    return (j.get("controller") == ctrl and j.get("procedure") == procedure
            and (where == fmu or Path(where).stem.split("-")[0] == plant))


def fmvss126_verdicts(results: dict[str, Any]) -> list[dict[str, Any]]:
    """Per (plant, controller): runs, failures, invalid runs, counted runs and their failures,
    the worst figures and the verdict: "FAIL" when a judged run fails; else "pass" only for a
    complete test (S7.9: both series, left first and right first, each the full
    :func:`criteria.amplitude_series` of the plant's A; at least one counted run, so that the
    responsiveness criterion was applied; every run judged; no job error of the group), else
    "incomplete", with what is missing in ``missing``. ``pass``: True / False / None
    (incomplete)."""
    from testbench.regulation.criteria import amplitude_series

    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in results.get("fmvss126", []):
        groups.setdefault((r["plant"], r["controller"]), []).append(r)
    # a group whose every job raised has no rows: it is still a test that was asked for
    for e in results.get("errors", []):
        j = e.get("job", {})
        if j.get("procedure") != "fmvss126":
            continue
        plant = next((n for n, v in results.get("plants", {}).items()
                      if _job_is(e, n, str(v.get("fmu", "")), str(j.get("controller")),
                                 "fmvss126")), Path(str(j.get("plant", ""))).stem.split("-")[0])
        if plant:
            groups.setdefault((plant, str(j.get("controller"))), [])
    out = []
    for (plant, ctrl), rows in groups.items():
        counted = [r for r in rows if r.get("counts")]
        failed = [r for r in rows if r.get("pass") is False]
        invalid = [r for r in rows if r.get("pass") is None]
        y1 = [_num(r.get("yaw_ratio_1s")) for r in rows]
        y175 = [_num(r.get("yaw_ratio_1_75s")) for r in rows]
        disp = [_num(r.get("lateral_displacement_m")) for r in counted]
        info = results.get("plants", {}).get(plant, {})
        missing: list[str] = []
        A = info.get("A_deg")
        series = amplitude_series(float(A)) if isinstance(A, int | float) and A > 0 else None
        if series is None:
            missing.append("A (no amplitude series to check against)")
        for d in ("left", "right"):
            amps = sorted(float(r["amplitude_deg"]) for r in rows if r.get("direction") == d)
            if not amps:
                missing.append(f"the {d}-first series")
            elif series is not None:
                absent = [a for a in series if not any(abs(a - b) <= 1e-6 for b in amps)]
                if absent:
                    missing.append(f"{d}-first runs at {', '.join(f'{a:.1f}' for a in absent)}"
                                   " deg")
        if rows and not counted:
            missing.append("a counted run (>= 5 A)")
        if invalid:
            missing.append(f"{len(invalid)} run(s) not judged (invalid)")
        errs = [e for e in results.get("errors", [])
                if _job_is(e, plant, str(info.get("fmu", "")), ctrl, "fmvss126")]
        if errs:
            missing.append("job error(s): " + "; ".join(
                f"{e['job'].get('direction') or '-'}: {e['error']}" for e in errs))
        verdict = "FAIL" if failed else ("incomplete" if missing else "pass")
        out.append({
            "plant": plant, "controller": ctrl, "runs": len(rows), "failed": len(failed),
            "invalid": len(invalid),
            "counted": len(counted), "counted_failed": sum(1 for r in counted
                                                           if r.get("pass") is False),
            "directions": sorted({r["direction"] for r in rows}),
            "max_yaw_ratio_1s": max(y1, key=lambda v: -math.inf if math.isnan(v) else v,
                                    default=math.nan),
            "max_yaw_ratio_1_75s": max(y175, key=lambda v: -math.inf if math.isnan(v) else v,
                                       default=math.nan),
            "min_counted_displacement_m": min(disp) if disp else math.nan,
            "first_failure": next((f"{r['direction']} {r['amplitude_deg']:.1f} deg "
                                   f"({r['amplitude_factor']:.1f} A)" for r in failed), None),
            "verdict": verdict, "missing": missing,
            "pass": True if verdict == "pass" else (False if verdict == "FAIL" else None),
            "first_failure_replay": next((replay_command(r, results) for r in failed), None),
        })
    return _order(results, out)


def figure_fmvss126(results: dict[str, Any], plant: str, path: Path) -> Path | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in results.get("fmvss126", []) if r["plant"] == plant]
    if not rows:
        return None
    lim = SineWithDwellLimits()
    ctrls = list(dict.fromkeys(r["controller"] for r in rows))
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.0))
    panels = (("yaw_ratio_1s", "yaw rate 1.0 s after COS / peak", lim.yaw_ratio_1s),
              ("yaw_ratio_1_75s", "yaw rate 1.75 s after COS / peak", lim.yaw_ratio_1_75s),
              ("lateral_displacement_m", "lateral displacement 1.07 s after BOS [m]",
               lim.displacement_m))
    colors = dict(zip(ctrls, plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False))
    for ax, (key, title, limit) in zip(axes, panels, strict=True):
        for c in ctrls:
            for d, style in (("left", "-o"), ("right", "--s")):
                sel = sorted((r for r in rows if r["controller"] == c and r["direction"] == d),
                             key=lambda r: r["amplitude_factor"])
                if not sel:
                    continue
                ax.plot([r["amplitude_factor"] for r in sel], [_num(r.get(key)) for r in sel],
                        style, ms=3, color=colors[c], label=f"{c} {d} first",
                        alpha=0.9 if d == "left" else 0.6)
        ax.axhline(limit, color="k", lw=1)
        if key == "lateral_displacement_m":
            ax.axvspan(lim.counts_from_factor, ax.get_xlim()[1], color="0.9", zorder=0,
                       label="counted (>= 5 A)")
            ax.text(0.02, 0.02, f"limit {limit} m (>= 5 A)", transform=ax.transAxes, fontsize=8)
        else:
            ax.text(0.02, 0.92, f"limit {limit:.0%}", transform=ax.transAxes, fontsize=8)
        ax.set_xlabel("amplitude / A")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    A = results.get("plants", {}).get(plant, {}).get("A_deg")
    fig.suptitle(f"FMVSS 126 sine with dwell on {plant} (A = {A} deg handwheel)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def figure_iso3888(results: dict[str, Any], plant: str, path: Path) -> Path | None:
    """The ISO 3888-2 lanes and, per controller, the CG path and the footprint's outline at its
    highest passing entry speed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from testbench.regulation.iso3888 import Iso3888Course
    from testbench.results import read_timeseries
    from testbench.scenario import load_scenario

    groups = [g for g in _order(results, results.get("iso3888_2", [])) if g["plant"] == plant]
    if not groups:
        return None
    d = load_scenario("iso3888_2").driver_spec
    course = Iso3888Course(d["vehicle_width"], d["vehicle_length"], d["course_start"])
    fig, ax = plt.subplots(figsize=(13, 4.2))
    for xa, xb, yr, yl in course.lanes():
        ax.plot([xa, xb], [yr, yr], "k-", lw=1.5)
        ax.plot([xa, xb], [yl, yl], "k-", lw=1.5)
    cones = course.cones()
    ax.plot(cones[:, 0], cones[:, 1], "|", color="orange", ms=6,
            label="cone bases touch the lines (cones outside)")
    for g in groups:
        best = g.get("highest_pass_kmh")
        run = next((r for r in g["runs"] if r["entry_speed_kmh"] == best), None)
        if run is None or "run_dir" not in run:
            continue
        ts_path = Path(run["run_dir"]) / "timeseries.csv"
        if not ts_path.exists():
            continue
        ts = read_timeseries(ts_path)
        X, Y, psi = (np.asarray(ts[k], dtype=float) for k in ("X", "Y", "psi"))
        (line,) = ax.plot(X, Y, lw=1.2, label=f"{g['controller']} at {best:g} km/h "
                          f"(clearance {run['min_clearance_m']:.2f} m)")
        px, py = course.footprint(X[::10], Y[::10], psi[::10])
        for k in range(px.shape[0]):
            ax.plot(px[k], py[k], ",", color=line.get_color(), alpha=0.5)
    ax.set_xlim(course.x0 - 5, course.x_end + 10)
    ax.set_ylim(-1.6, 5.6)
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(f"ISO 3888-2 on {plant}: the highest passing entry speed per controller "
                 "(Y scale exaggerated; dots: footprint outline every 0.2 s)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def render_markdown(results: dict[str, Any], figures: dict[str, Path], base: Path) -> str:
    """The report; ``figures`` by key "fmvss126/<plant>" or "iso3888/<plant>"."""
    s = results.get("suite", {})
    L = [f"# Regulation report: {s.get('name', 'regulation')}", "",
         f"Suite `{s.get('source')}`: plants {', '.join(s.get('plants', []))}; controllers "
         f"{', '.join(s.get('controllers', []))}; wall time {_f(results.get('wall_s'), '.1f')} s "
         f"on {results.get('workers')} worker(s). Definitions and deviations: docs/regulation.md.",
         ""]
    L += ["## FMVSS 126 / UN R140 sine with dwell", "",
          "A from the slowly increasing steer (S7.6) on each plant; series 1.5 A + 0.5 A steps to "
          "the greater of 6.5 A and 270 deg (cap 300 deg), left first and right first. A run "
          "passes when both yaw-rate ratios are within 35 % / 20 % and, on the counted runs "
          "(>= 5 A), the displacement is >= 1.83 m. A run whose zeroing range, BOS, COS or "
          "yaw-rate peak is not found is invalid (not judged), not a failure. The vehicle "
          "passes when the test is complete (both series in full, a counted run, every run "
          "judged, no job error) and no run fails; a test that is not complete and has no "
          "failure is incomplete.", "",
          "| plant | A [deg] | controller | runs | failed | invalid | counted | counted failed "
          "| max yaw ratio 1.0 s | max yaw ratio 1.75 s | min displacement (counted) [m] "
          "| first failure | verdict |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    verdicts = fmvss126_verdicts(results)
    for v in verdicts:
        A = results.get("plants", {}).get(v["plant"], {}).get("A_deg")
        L.append(f"| {v['plant']} | {_f(A, '.1f')} | {v['controller']} | {v['runs']} "
                 f"| {v['failed']} | {v['invalid']} | {v['counted']} | {v['counted_failed']} "
                 f"| {_f(v['max_yaw_ratio_1s'])} | {_f(v['max_yaw_ratio_1_75s'])} "
                 f"| {_f(v['min_counted_displacement_m'], '.2f')} | {v['first_failure'] or '-'} "
                 f"| {v['verdict']} |")
    incomplete = [v for v in verdicts if v["missing"]]
    if incomplete:
        L += ["", "Not a complete test (what is missing):", ""]
        L += [f"- {v['plant']} / {v['controller']}: {'; '.join(v['missing'])}"
              for v in incomplete]
    invalid = [r for r in results.get("fmvss126", []) if r.get("pass") is None]
    if invalid:
        L += ["", "Invalid runs (not judged; neither pass nor FAIL):", "",
              "| plant | controller | direction | amplitude [deg] | error | run |",
              "|---|---|---|---|---|---|"]
        L += [f"| {r['plant']} | {r['controller']} | {r['direction']} "
              f"| {_f(r.get('amplitude_deg'), '.1f')} | {r.get('error')} "
              f"| `{r.get('run_dir', '-')}` |" for r in invalid]
    replays = [v for v in verdicts if v["first_failure_replay"]]
    if replays:
        L += ["", "First failing run of each group, replayed by:", ""]
        L += [f"- {v['plant']} / {v['controller']}: `{v['first_failure_replay']}`"
              for v in replays]
    for key, p in figures.items():
        if key.startswith("fmvss126"):
            L += ["", f"![{key}]({p.relative_to(base)})"]
    iso7401 = _order(results, results.get("iso7401", []))
    if iso7401:
        L += ["", "## ISO 7401 step steer (80 km/h, 4 m/s^2 target, 400 deg/s)", "",
              "Times from the instant the handwheel reaches 50 % of its final angle: response "
              "time to 90 % of the steady state, peak response time to the maximum; overshoot "
              "(peak - steady) / steady; steady state = mean over the last 1 s.", "",
              "| plant | controller | handwheel [deg] | r steady [rad/s] | r response [s] "
              "| r peak [s] | r overshoot | ay steady [m/s^2] | ay response [s] | ay peak [s] "
              "| ay overshoot |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in iso7401:
            yr, la = r.get("yaw_rate", {}), r.get("lateral_acceleration", {})
            L.append(f"| {r['plant']} | {r['controller']} | {_f(r.get('handwheel_deg'), '.1f')} "
                     f"| {_f(yr.get('steady_state'))} | {_f(yr.get('response_time_s'))} "
                     f"| {_f(yr.get('peak_response_time_s'))} | {_f(yr.get('overshoot'))} "
                     f"| {_f(la.get('steady_state'), '.2f')} | {_f(la.get('response_time_s'))} "
                     f"| {_f(la.get('peak_response_time_s'))} | {_f(la.get('overshoot'))} |")
    dlc = _order(results, results.get("iso3888_2", []))
    if dlc:
        L += ["", "## ISO 3888-2 obstacle avoidance", "",
              "Robot driver (least-curvature path through the lanes, preview LQ tracking), "
              "coasting from the entry speed; pass = the course finished with no point of the "
              "footprint outside the cone lanes.", "",
              "| plant | controller | highest passing entry speed [km/h] "
              "| runs (entry km/h: min clearance m) |", "|---|---|---|---|"]
        for r in dlc:
            runs = ", ".join(f"{x['entry_speed_kmh']:g}: {_f(x.get('min_clearance_m'), '.2f')}"
                             f"{'' if x.get('pass') else ' x'}" for x in r["runs"])
            L.append(f"| {r['plant']} | {r['controller']} | {_f(r['highest_pass_kmh'], '.1f')} "
                     f"| {runs} |")
        L += ["", "(x: cone touched or course not finished.)"]
        L += [f"\n![{key}]({f.relative_to(base)})" for key, f in figures.items()
              if key.startswith("iso3888")]
    L += ["", "## FMVSS 126 runs", ""]
    rows = results.get("fmvss126", [])
    for plant in dict.fromkeys(r["plant"] for r in rows):
        ctrls = list(dict.fromkeys(r["controller"] for r in rows if r["plant"] == plant))
        L += [f"### {plant}", "", "Per controller: yaw ratio 1.0 s / 1.75 s / displacement m "
              "(pass, FAIL or invalid).", "",
              "| direction | amplitude [deg] | x A | counts | " + " | ".join(ctrls) + " |",
              "|---|---|---|---|" + "---|" * len(ctrls)]
        keys = sorted({(r["direction"], r["amplitude_deg"]) for r in rows if r["plant"] == plant},
                      key=lambda k: (k[0], k[1]))
        for d, amp in keys:
            cells, fac, counts = [], math.nan, False
            for c in ctrls:
                r = next((x for x in rows if x["plant"] == plant and x["controller"] == c
                          and x["direction"] == d and x["amplitude_deg"] == amp), None)
                if r is None:
                    cells.append("-")
                    continue
                fac, counts = r["amplitude_factor"], r["counts"]
                verdict = "invalid" if r.get("pass") is None else _f(bool(r["pass"]))
                cells.append(f"{_f(r.get('yaw_ratio_1s'))} / {_f(r.get('yaw_ratio_1_75s'))} / "
                             f"{_f(r.get('lateral_displacement_m'), '.2f')} {verdict}")
            L.append(f"| {d} | {amp:.1f} | {_f(fac, '.2f')} | {'yes' if counts else 'no'} | "
                     + " | ".join(cells) + " |")
        L.append("")
    if results.get("errors"):
        L += ["## Errors", ""] + [f"- {e['job']['procedure']} {e['job']['controller']}: "
                                  f"{e['error']}" for e in results["errors"]]
    return "\n".join(L) + "\n"


def write_report(out_dir: Path, figures: bool = True) -> Path:
    """``OUT/report.md`` (+ ``OUT/figures/``) from ``OUT/results.json``; returns the .md path."""
    out_dir = Path(out_dir)
    results = json.loads((out_dir / "results.json").read_text())
    figs: dict[str, Path] = {}
    if figures:
        fig_dir = out_dir / "figures"
        fig_dir.mkdir(exist_ok=True)
        for plant in dict.fromkeys(r["plant"] for r in results.get("fmvss126", [])):
            p = figure_fmvss126(results, plant, fig_dir / f"fmvss126-{plant}.png")
            if p is not None:
                figs[f"fmvss126/{plant}"] = p
        for plant in dict.fromkeys(r["plant"] for r in results.get("iso3888_2", [])):
            p = figure_iso3888(results, plant, fig_dir / f"iso3888-{plant}.png")
            if p is not None:
                figs[f"iso3888/{plant}"] = p
    md = out_dir / "report.md"
    md.write_text(render_markdown(results, figs, out_dir))
    return md
