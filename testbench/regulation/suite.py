"""A regulation suite: which plants, controllers and procedures (``campaigns/regulation.toml``),
run in a process pool, results in one JSON file.

File layout (every field optional)::

    [regulation]
    name = "regulation"
    plants = ["SingleTrack", "TwoTrack"]   # bundled model names or FMU paths
    controllers = ["gcmpc", "nominal", "none"]
    procedures = ["fmvss126", "iso7401", "iso3888_2"]
    reference_controller = "none"          # the car the slowly increasing steer measures A on

    [iso3888_2]
    speeds_kmh = [40, 45, 50, 55, 60, 65, 70, 75, 80]  # entry speeds tried, then bisection
    refine_kmh = 1.0                                   # resolution of the bisection

    [controller_config.gcmpc]                          # make_controller keywords
    path = "qp"

Order: per plant, A first (two short runs in this process); then one job per (plant,
controller, procedure) and per direction for FMVSS 126, on ``workers`` spawned processes (each
builds its controllers once). Output: ``OUT/<plant>/<controller>/<procedure>/<run>/`` (bench run
folders, ``summary.json["regulation"]`` in each) and ``OUT/results.json`` (every judged run;
rewritten after every job, ``completed`` true once all have run, see :func:`run_suite`).
"""

from __future__ import annotations

import json
import math
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from testbench.campaign.runner import _PoolExecutor
from testbench.results import write_json

PROCEDURES = ("fmvss126", "iso7401", "iso3888_2")
DEFAULT_SPEEDS_KMH = (40.0, 45.0, 50.0, 55.0, 60.0, 65.0, 70.0, 75.0, 80.0)


class SuiteError(ValueError):
    """A regulation suite file is malformed; the message names the field."""


@dataclass(frozen=True)
class SuiteSpec:
    name: str = "regulation"
    plants: tuple[str, ...] = ("SingleTrack", "TwoTrack")
    controllers: tuple[str, ...] = ("gcmpc", "nominal", "none")
    procedures: tuple[str, ...] = PROCEDURES
    reference_controller: str = "none"
    speeds_kmh: tuple[float, ...] = DEFAULT_SPEEDS_KMH
    refine_kmh: float = 1.0
    controller_config: dict[str, dict[str, Any]] = field(default_factory=dict)
    source: str = "<built-in>"


def load_suite(path: str | Path) -> SuiteSpec:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SuiteError(f"regulation suite {path} not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise SuiteError(f"regulation suite {path}: not valid TOML: {exc}") from None
    return suite_from_dict(data, base_dir=path.parent, source=str(path))


def suite_from_dict(data: dict[str, Any], base_dir: Path = Path("."), source: str = "<dict>"
                    ) -> SuiteSpec:
    """The suite of ``data`` (a parsed suite file), every key checked here: a table is a table,
    a list a list of strings or of finite numbers (a string is no list: ``plants =
    "SingleTrack"`` would be read letter by letter), a speed > 0, ``refine_kmh`` >= 0.01
    (the bisection's speeds are rounded to 0.01 km/h: a finer one never ends), the controller
    names known and their settings typed (:func:`testbench.campaign.spec.check_controller`);
    the error names the key. The plants are resolved later, before any job
    (``gcmpc-bench regulation``)."""
    where = f"regulation suite {source}"
    extra = set(data) - {"regulation", "iso3888_2", "controller_config"}
    if extra:
        raise SuiteError(f"{where}: unknown table(s) {sorted(extra)}")
    r = _table(data, "regulation", where)
    extra = set(r) - {"name", "plants", "controllers", "procedures", "reference_controller"}
    if extra:
        raise SuiteError(f"{where} [regulation]: unknown field(s) {sorted(extra)}")
    procs = _names(r, "procedures", PROCEDURES, f"{where} [regulation]")
    bad = [p for p in procs if p not in PROCEDURES]
    if bad:
        raise SuiteError(f"{where} [regulation] procedures: {bad} not among {list(PROCEDURES)}")
    plants = []
    for p in _names(r, "plants", ("SingleTrack", "TwoTrack"), f"{where} [regulation]"):
        q = Path(p)
        plants.append(str(base_dir / q) if q.suffix and not q.is_absolute() else p)
    d = _table(data, "iso3888_2", where)
    extra = set(d) - {"speeds_kmh", "refine_kmh"}
    if extra:
        raise SuiteError(f"{where} [iso3888_2]: unknown field(s) {sorted(extra)}")
    speeds = d.get("speeds_kmh", DEFAULT_SPEEDS_KMH)
    w = f"{where} [iso3888_2] speeds_kmh"
    if not isinstance(speeds, list | tuple) or not speeds:
        raise SuiteError(f"{w}: expected a non-empty list of speeds [km/h], got {speeds!r}")
    speeds = tuple(_number(v, f"{w}[{i}]", "a speed > 0 km/h", lambda x: x > 0)
                   for i, v in enumerate(speeds))
    refine = _number(d.get("refine_kmh", 1.0), f"{where} [iso3888_2] refine_kmh",
                     f"a resolution >= {MIN_REFINE_KMH} km/h (the bisection's speeds are "
                     f"rounded to {MIN_REFINE_KMH} km/h)", lambda x: x >= MIN_REFINE_KMH)
    controllers = _names(r, "controllers", ("gcmpc", "nominal", "none"), f"{where} [regulation]")
    if len(set(controllers)) != len(controllers):
        raise SuiteError(f"{where} [regulation] controllers: need distinct names, got "
                         f"{list(controllers)}")
    ref = r.get("reference_controller", "none")
    if not isinstance(ref, str) or not ref:
        raise SuiteError(f"{where} [regulation] reference_controller: expected a controller "
                         f"name (a string), got {ref!r}")
    name = r.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise SuiteError(f"{where} [regulation] name: expected a non-empty string, got {name!r}")
    raw_cfg = _table(data, "controller_config", where)
    if not all(isinstance(v, dict) for v in raw_cfg.values()):
        raise SuiteError(f"{where} [controller_config]: expected tables "
                         "[controller_config.<controller>]")
    cfg = {str(k): dict(v) for k, v in raw_cfg.items()}
    used = {*controllers, ref}
    unknown = sorted(set(cfg) - used)
    if unknown:
        raise SuiteError(f"{where} [controller_config]: {unknown} not among the controllers "
                         f"{sorted(used)} (controllers and reference_controller)")
    _check_controllers(controllers, ref, cfg, where)
    return SuiteSpec(name=name, plants=tuple(plants), controllers=controllers,
                     procedures=procs, reference_controller=ref, speeds_kmh=speeds,
                     refine_kmh=refine, controller_config=cfg, source=source)


MIN_REFINE_KMH = 0.01  # iso3888_speed_search rounds its bisection speeds to 0.01 km/h


def _table(data: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    t = data.get(key, {})
    if not isinstance(t, dict):
        raise SuiteError(f"{where} [{key}]: expected a table, got {t!r}")
    return dict(t)


def _names(table: dict[str, Any], key: str, default: tuple[str, ...], where: str
           ) -> tuple[str, ...]:
    """``table[key]``: a non-empty list of non-empty strings (a string is refused, not read
    letter by letter)."""
    v = table.get(key, list(default))
    if not isinstance(v, list | tuple):
        raise SuiteError(f"{where} {key}: expected a list of strings, got {v!r}"
                         + (f" (write [{v!r}])" if isinstance(v, str) else ""))
    if not v:
        raise SuiteError(f"{where} {key}: expected a non-empty list of strings, got []")
    bad = [x for x in v if not isinstance(x, str) or not x]
    if bad:
        raise SuiteError(f"{where} {key}: expected a list of strings, got {bad[0]!r} in {v!r}")
    return tuple(v)


def _number(v: Any, where: str, expected: str, ok: Callable[[float], bool]) -> float:
    """``v`` as a float: a real number (not a bool, not a string), finite and ``ok``."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
            or not ok(float(v)):
        raise SuiteError(f"{where}: expected {expected}, got {v!r}")
    return float(v)


def _check_controllers(controllers: tuple[str, ...], ref: str,
                       cfg: dict[str, dict[str, Any]], where: str) -> None:
    """Every controller name known, its settings those of its controller and typed (as a
    campaign file's: :func:`testbench.campaign.spec.check_controller`)."""
    from testbench.campaign.spec import CampaignError, check_controller

    for name in (*controllers, *([ref] if ref not in controllers else [])):
        try:
            check_controller(name, cfg.get(name, {}), where)
        except CampaignError as exc:
            key = "controllers" if name in controllers else "reference_controller"
            raise SuiteError(str(exc).replace(f"{where} [campaign] controllers",
                                              f"{where} [regulation] {key}")) from None


# ---------------------------------------------------------------------------------------------
# Jobs (run in the workers)
# ---------------------------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def _controllers(config: dict[str, dict[str, Any]]) -> Any:
    from testbench.regulation.procedures import Controllers

    key = json.dumps(config, sort_keys=True, default=str)
    if _WORKER.get("key") != key:
        _WORKER["key"], _WORKER["controllers"] = key, Controllers(config)
    return _WORKER["controllers"]


@dataclass(frozen=True)
class Job:
    procedure: str
    plant: str  # FMU path
    controller: str
    out_dir: str
    A_deg: float
    direction: str = ""
    speeds_kmh: tuple[float, ...] = ()
    refine_kmh: float = 1.0


def run_job(job: Job, config: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """One job; returns {"job": ..., "rows" | "result": ..., "wall_s": ...}. Never raises."""
    import traceback

    from gcmpc_fmu.threads import single_blas_thread
    from testbench.regulation import procedures as proc

    t0 = time.perf_counter()
    try:
        with single_blas_thread():
            put = proc.PlantUnderTest.load(job.plant)
            ctl = _controllers(config)
            out = Path(job.out_dir)
            if job.procedure == "fmvss126":
                res: Any = proc.fmvss126_series(put, job.controller, job.A_deg, out, ctl,
                                             directions=(job.direction,))
            elif job.procedure == "iso7401":
                res = proc.iso7401_step(put, job.controller, job.A_deg, out, ctl)
            else:
                res = proc.iso3888_speed_search(put, job.controller, out, ctl, job.speeds_kmh,
                                             job.refine_kmh)
        return {"job": job.__dict__, "result": res, "wall_s": time.perf_counter() - t0}
    except Exception as exc:  # recorded, the suite goes on
        return {"job": job.__dict__, "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(limit=6), "wall_s": time.perf_counter() - t0}


# ---------------------------------------------------------------------------------------------
# The suite
# ---------------------------------------------------------------------------------------------
def resolve_plant(name: str) -> str:
    """A bundled model name ("SingleTrack") to its FMU path (built if missing), or the path."""
    if name.endswith(".fmu"):
        return name
    from testbench.bundled_plant import default_plant

    return str(default_plant(name))


def run_suite(spec: SuiteSpec, out_dir: Path, workers: int = 1,
              log: Callable[[str], None] | None = print) -> dict[str, Any]:
    """Run ``spec`` into ``out_dir``; write and return ``results.json``'s content.

    ``results.json`` is written as the suite goes (after each plant's A and each job; jobs in
    suite order, ``completed`` false and ``jobs`` counting them until the end), so a suite
    stopped part-way leaves the jobs it finished readable. A stop signal (SIGINT / SIGTERM,
    :class:`testbench.master.Stopped`) or any other exception ends it as a campaign ends: the
    workers (set up by :func:`testbench.master.worker_signals`) finish the run in progress with
    its summary naming the signal and exit, the rest are terminated
    (:meth:`testbench.campaign.runner._PoolExecutor.close`), ``results.json`` gets
    ``stopped`` (the reason) and the exception goes on (``gcmpc-bench``: exit 128 + N)."""
    from testbench.master import Stopped, stop_reason
    from testbench.regulation import procedures as proc

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    say = log or (lambda s: None)
    plants: dict[str, dict[str, Any]] = {}
    jobs: list[Job] = []
    done: dict[int, dict[str, Any]] = {}  # index in jobs -> run_job's answer

    def write(stopped: str | None = None, final: bool = False) -> dict[str, Any]:
        res = _results(spec, plants, [done[i] for i in sorted(done)], len(jobs),
                       time.perf_counter() - t0, workers, final and stopped is None, stopped)
        write_json(out_dir / "results.json", res)
        return res

    pool = None
    try:
        write()  # an earlier suite's results.json in this folder is no longer this one's
        ctl = proc.Controllers(spec.controller_config)
        for name in spec.plants:
            put = proc.PlantUnderTest.load(resolve_plant(name))
            pdir = out_dir / put.name
            ref = proc.measure_reference_angle(put, pdir / "sis", ctl, spec.reference_controller)
            say(f"{put.name}: A = {ref.A_deg:.1f} deg handwheel (left "
                f"{ref.per_direction['left']}, right {ref.per_direction['right']}; steering "
                f"ratio {ref.vehicle.steering_ratio})")
            plants[put.name] = {"fmu": str(put.fmu), "A_deg": ref.A_deg,
                                "A_per_direction": ref.per_direction, "sis_max_ay": ref.max_ay,
                                "steering_ratio": ref.vehicle.steering_ratio,
                                "mass_kg": ref.vehicle.m,
                                "reference_controller": spec.reference_controller}
            write()
            for c in spec.controllers:
                cdir = pdir / c
                if "fmvss126" in spec.procedures:
                    jobs += [Job("fmvss126", str(put.fmu), c, str(cdir / "fmvss126"),
                                 ref.A_deg, d) for d in ("left", "right")]
                if "iso7401" in spec.procedures:
                    jobs.append(Job("iso7401", str(put.fmu), c, str(cdir / "iso7401"),
                                    ref.A_deg))
                if "iso3888_2" in spec.procedures:
                    jobs.append(Job("iso3888_2", str(put.fmu), c, str(cdir / "iso3888_2"),
                                    ref.A_deg, speeds_kmh=spec.speeds_kmh,
                                    refine_kmh=spec.refine_kmh))
        # the longest jobs first, so that two workers finish together
        order = {"iso3888_2": 0, "fmvss126": 1, "iso7401": 2}
        jobs.sort(key=lambda j: (order[j.procedure], j.controller != "gcmpc"))
        if workers <= 1:
            for i, j in enumerate(jobs):
                done[i] = run_job(j, spec.controller_config)
                say(_job_line(done[i]))
                write()
        else:
            pool = _JobPool(workers)
            futs = {pool.submit(j, spec.controller_config): i for i, j in enumerate(jobs)}
            for f in pool.completed(set(futs)):
                done[futs[f]] = f.result()
                say(_job_line(done[futs[f]]))
                write()
    except BaseException as exc:
        if pool is not None:
            pool.close(cancel=True)  # SIGTERM the workers, SIGKILL them after a grace
        write(stop_reason(exc) if isinstance(exc, KeyboardInterrupt)
              else f"{type(exc).__name__}: {exc}")
        if isinstance(exc, Stopped) and not exc.out_dirs:  # a job's runs: in the workers
            exc.out_dirs.append(out_dir)
        raise
    if pool is not None:
        pool.close()
    return write(final=True)


def _results(spec: SuiteSpec, plants: dict[str, dict[str, Any]], done: list[dict[str, Any]],
             n_jobs: int, wall_s: float, workers: int, completed: bool, stopped: str | None
             ) -> dict[str, Any]:
    """``results.json``'s content from the jobs ``done`` so far (in suite order)."""
    results: dict[str, Any] = {"suite": {"name": spec.name, "source": spec.source,
                                         "plants": list(spec.plants),
                                         "controllers": list(spec.controllers),
                                         "procedures": list(spec.procedures)},
                               "plants": plants, "fmvss126": [], "iso7401": [],
                               "iso3888_2": [], "errors": []}
    for d in done:
        j = d["job"]
        if "error" in d:
            results["errors"].append({"job": j, "error": d["error"],
                                      "traceback": d.get("traceback")})
        elif j["procedure"] == "fmvss126":
            results["fmvss126"] += d["result"]
        else:
            results[j["procedure"]].append(d["result"])
    results["completed"] = completed
    results["stopped"] = stopped
    results["jobs"] = {"done": len(done), "total": n_jobs}
    results["wall_s"] = wall_s
    results["workers"] = workers
    return results


class _JobPool(_PoolExecutor):
    """The campaign's process pool (spawned workers stopping on SIGINT / SIGTERM as
    ``gcmpc-bench run`` does; ``close(cancel=True)`` terminates them) running :func:`run_job`."""

    def submit(self, job: Job, config: dict[str, dict[str, Any]]) -> Any:  # type: ignore[override]
        from testbench.master import in_worker_run

        return self.pool.submit(in_worker_run, run_job, job, config)


def _job_line(d: dict[str, Any]) -> str:
    j = d["job"]
    head = f"{j['procedure']} {Path(j['plant']).stem}/{j['controller']} {j['direction']}".strip()
    if "error" in d:
        return f"{head}: ERROR {d['error']}"
    res = d["result"]
    if j["procedure"] == "fmvss126":
        fails = [r for r in res if r["pass"] is False]
        invalid = [r for r in res if r["pass"] is None]
        txt = f"{len(res)} runs, {len(fails)} failed" + (f", {len(invalid)} invalid"
                                                         if invalid else "")
    elif j["procedure"] == "iso7401":
        txt = "ok" if res.get("completed") else f"failed: {res.get('error')}"
    else:
        txt = f"highest passing entry speed {res['highest_pass_kmh']} km/h"
    return f"{head}: {txt} ({d['wall_s']:.1f} s)"
