"""Execution of a campaign: a process pool on this machine, or a Dask cluster.

The client enumerates the runs not yet finished (:class:`RunStore` records), submits
:func:`execute_run` for each to the executor (``concurrent.futures.ProcessPoolExecutor`` by
default; with ``dask`` the same function goes to ``dask.distributed`` futures, on a
``LocalCluster`` for ``"local"`` or the scheduler at a ``tcp://`` address), and appends each
run's record as it completes. A run that fails (plant / FMU error, solver error, an exception in
the worker, a worker process that dies) is recorded as failed with its error; the campaign goes
on. An interrupted campaign (Ctrl-C, kill) resumes with ``resume=True``: finished runs (ok or
failed) are not redone (``retry_failed`` re-runs the failed ones).

A run with a ``bus`` (:attr:`RunSpec.bus`) goes through the lockstep CAN bridge built from its
scenario's ``[can]`` table by :func:`testbench.can_path_factory.make_path_factory`, as
``gcmpc-bench run --bus <bus>`` builds it. Each worker process keeps its controller designs
(:func:`_controller`) for all the runs it does.

Workers write the run's folder (``timeseries.csv``, ``summary.json``, ``scenario.toml``; the bus
log ``sbw.log`` / ``sbw.blf`` on the CAN path; with ``keep_timeseries="none"`` only the scenario
and the summary: the traces are not even formatted) at the path the client gives; on a remote
Dask cluster without a shared filesystem those files stay on the workers, the client keeps the
summaries (in ``runs.jsonl``) and the report replays the runs whose traces it draws.
"""

from __future__ import annotations

import contextlib
import os
import time
import traceback
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from testbench.bundled_plant import default_plant
from testbench.campaign.spec import CampaignSpec, RunSpec, scenario_toml
from testbench.campaign.store import RunStore
from testbench.can_path_factory import make_path_factory
from testbench.plant_interface import PlantInterface
from testbench.run_setup import RunSetup, build_setup, make_controller_for

# a run's traces, dropped unless keep_timeseries keeps them (the summary is always kept)
TRACES = ("timeseries.csv", "sbw.log", "sbw.blf")


@dataclass
class CampaignResult:
    out_dir: Path
    n_runs: int
    n_skipped: int  # finished before this call (resume)
    n_ok: int  # completed in this call
    n_failed: int  # failed in this call
    wall_s: float

    @property
    def n_done(self) -> int:
        return self.n_ok + self.n_failed


# Controllers reused across the runs of one worker process: a scheduled GCMPC sets up its 63
# online problems once (about 0.6 s) instead of once per run; the master resets it per run.
_CONTROLLERS: dict[str, Any] = {}
_MAX_CONTROLLERS = 16  # oldest dropped first


def _controller(setup: RunSetup) -> Any:
    """The setup's controller, built once per design (name, vehicle, box, step, settings)."""
    key = repr((setup.controller, setup.design_vehicle, setup.box, setup.step,
                sorted(setup.controller_settings.items())))
    if key not in _CONTROLLERS:
        if len(_CONTROLLERS) >= _MAX_CONTROLLERS:  # bounded: a search over friction levels
            _CONTROLLERS.pop(next(iter(_CONTROLLERS)))
        _CONTROLLERS[key] = make_controller_for(setup)
    return _CONTROLLERS[key]


def setup_of(run: RunSpec, plant: str) -> RunSetup:
    """The setup of a campaign run: as ``gcmpc-bench run`` builds it, from the run's scenario,
    the plant and its interface, and the controller choice."""
    iface = PlantInterface.load(run.interface) if run.interface else None
    return build_setup(run.scenario, plant, run.controller, seed=run.seed, interface=iface,
                       controller_settings=run.controller_config,
                       tell_friction=run.friction_told is not False)


def execute_run(run: RunSpec, plant: str, run_dir: str, keep_timeseries: str = "all"
                ) -> dict[str, Any]:
    """Run one campaign run (in a worker process); return its summary. Never raises: anything
    that escapes the bench is turned into a failed summary."""
    t0 = time.perf_counter()
    try:
        from testbench.master import run_scenario

        setup = setup_of(run, plant)
        ctrl = _controller(setup)
        out = Path(run_dir)
        out.mkdir(parents=True, exist_ok=True)
        (out / "scenario.toml").write_text(scenario_toml(run.scenario))
        # the CAN path as gcmpc-bench run --bus <bus> builds it from the scenario's [can] table
        # (lockstep, the ECU in this process); traces (time series, bus log) are not even
        # written when none are kept
        keep = keep_timeseries != "none"
        factory = make_path_factory(run.bus, None, False, "inprocess", dict(run.scenario.can),
                                    log=keep)
        res = run_scenario(setup, out, controller=ctrl, path_factory=factory, timeseries=keep)
        summary = res.summary
        if keep_timeseries == "none" or (keep_timeseries == "failed" and res.ok):
            for name in TRACES:
                (out / name).unlink(missing_ok=True)
        # the worker's whole time for the run, setup included (run_scenario's own "total"
        # starts at the first step): the campaign benchmark's split
        summary["wall_time_s"]["worker"] = time.perf_counter() - t0
        return summary
    except Exception as exc:  # the bench itself failed outside its own error handling
        return {"completed": False, "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(limit=6),
                "wall_time_s": {"total": time.perf_counter() - t0}}


def make_record(run: RunSpec, summary: dict[str, Any], run_dir: Path, attempts: int = 1
                ) -> dict[str, Any]:
    ok = bool(summary.get("completed"))
    return {**run.describe(), "status": "ok" if ok else "failed",
            "error": None if ok else summary.get("error") or "unknown failure",
            "attempts": attempts, "run_dir": str(run_dir), "summary": summary}


# ---------------------------------------------------------------------------------------------
# Executors: both hand out futures with .result(); completion order is whatever comes first
# ---------------------------------------------------------------------------------------------
class _PoolExecutor:
    """``concurrent.futures`` process pool; a pool broken by a dying worker is replaced and its
    unfinished runs resubmitted (a run that kills its worker twice is recorded as failed).

    The workers stop on SIGINT / SIGTERM as ``gcmpc-bench run`` does
    (:func:`testbench.master.worker_signals`: the run in progress writes its summary, saying
    it was stopped, and closes its files; then the worker exits). ``close(cancel=True)`` (the
    client interrupted or terminated) sends them SIGTERM and waits up to
    :attr:`STOP_GRACE_S` for them, then kills the rest: no worker outlives the client."""

    STOP_GRACE_S = 5.0

    def __init__(self, workers: int) -> None:
        import multiprocessing as mp

        self.workers = workers
        self._ctx = mp.get_context("spawn")  # no fork of a process holding threads / FMUs
        self.pool = self._new_pool()

    def _new_pool(self) -> ProcessPoolExecutor:
        from testbench.master import worker_signals

        return ProcessPoolExecutor(max_workers=self.workers, mp_context=self._ctx,
                                   initializer=worker_signals)

    def submit(self, *args: Any) -> Future[Any]:
        from testbench.master import in_worker_run

        return self.pool.submit(in_worker_run, execute_run, *args)

    def renew(self) -> None:
        self.pool.shutdown(wait=False, cancel_futures=True)
        self.pool = self._new_pool()

    def completed(self, futures: set[Any]) -> Iterator[Any]:
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            yield from done

    def wait_some(self, futures: set[Any]) -> set[Any]:
        """Block until at least one of ``futures`` is done; return the done ones."""
        return set(wait(futures, return_when=FIRST_COMPLETED)[0])

    def close(self, cancel: bool = False) -> None:
        procs = list((getattr(self.pool, "_processes", None) or {}).values())
        self.pool.shutdown(wait=not cancel, cancel_futures=cancel)
        if cancel:  # shutdown(wait=False) leaves a running worker running (for ever, once the
            end_processes(procs, self.STOP_GRACE_S)  # client is gone): stop them


def end_processes(procs: Iterable[Any], grace: float) -> None:
    """SIGTERM each of ``procs`` (``multiprocessing`` processes) still alive, wait up to
    ``grace`` s for them all, SIGKILL the ones left."""
    procs = [p for p in procs if p.is_alive()]
    for p in procs:
        with contextlib.suppress(OSError, ValueError):  # gone meanwhile / already closed
            p.terminate()
    end = time.monotonic() + grace
    for p in procs:
        p.join(max(0.0, end - time.monotonic()))
    for p in procs:
        if p.is_alive():
            p.kill()
            p.join(1.0)


LOCAL_CLUSTER_CONFIG = {"distributed.worker.profile.enabled": False,
                        "distributed.admin.system-monitor.gil.enabled": False,
                        "distributed.worker.memory.monitor-interval": "1s"}


class _DaskExecutor:
    """``dask.distributed`` futures on a LocalCluster (``"local"``) or a scheduler address."""

    def __init__(self, address: str, workers: int) -> None:
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError as exc:
            raise RuntimeError("--dask needs dask.distributed: pip install "
                               "'gcmpc-fmu[dask]'") from exc
        self.cluster = None
        if address == "local":
            import dask

            # the workers' own samplers cost CPU the runs need on a small machine: the
            # statistical profiler (every 10 ms), the GIL monitor (every 1 ms), the memory
            # monitor (every 100 ms); set before the cluster starts, its workers inherit it
            dask.config.set(LOCAL_CLUSTER_CONFIG)
            self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                        processes=True, dashboard_address=None)
            self.client = Client(self.cluster)
        else:
            self.client = Client(address)

    def submit(self, run: RunSpec, *args: Any) -> Any:
        return self.client.submit(execute_run, run, *args, pure=False,
                                  key=f"gcmpc-run-{run.index}-{time.time_ns()}")

    def renew(self) -> None:
        return None

    def completed(self, futures: set[Any]) -> Iterator[Any]:
        from dask.distributed import as_completed

        yield from as_completed(list(futures))

    def wait_some(self, futures: set[Any]) -> set[Any]:
        """Block until at least one of ``futures`` is done; return the done ones."""
        from dask.distributed import wait as dask_wait

        return set(dask_wait(list(futures), return_when="FIRST_COMPLETED").done)

    def close(self, cancel: bool = False) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _progress(total: int, initial: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="run", desc="campaign", disable=not enabled,
                dynamic_ncols=True, smoothing=0.1)


def resolve_plant(spec: CampaignSpec, plant: str | Path | None) -> str:
    """The default plant FMU: the argument, the campaign's ``plant``, else the bundled one."""
    if plant is not None:
        return str(plant)
    if spec.plant is not None:
        return spec.plant
    return str(default_plant(fmi=spec.fmi))


def run_campaign(
    spec: CampaignSpec,
    out_dir: Path,
    workers: int | None = None,
    dask: str | None = None,
    resume: bool = False,
    plant: str | Path | None = None,
    progress: bool = True,
    retry_failed: bool = False,
    keep_timeseries: str = "all",
    indices: Iterable[int] | None = None,
) -> CampaignResult:
    """Run every unfinished run of ``spec`` into ``out_dir``; see the module docstring.

    ``workers``: processes (pool) or LocalCluster workers (default: the CPU count); ``dask``:
    None (process pool), ``"local"`` or a scheduler address; ``keep_timeseries``: "all",
    "failed" or "none" (the summaries are always kept); ``indices``: restrict to these runs.
    """
    if keep_timeseries not in ("all", "failed", "none"):
        raise ValueError(f"keep_timeseries must be all | failed | none, got {keep_timeseries!r}")
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    store = RunStore(out_dir)
    done = store.open(spec, resume)
    if retry_failed:
        done = {i: r for i, r in done.items() if r.get("status") == "ok"}
    wanted = range(spec.n_runs) if indices is None else sorted(set(indices))
    todo = [i for i in wanted if i not in done]
    plant_default = resolve_plant(spec, plant) if todo else ""
    t0 = time.perf_counter()
    n_ok = n_failed = 0
    bar = _progress(len(wanted), len(wanted) - len(todo), progress)
    bar.set_postfix(failed=sum(1 for i in wanted if done.get(i, {}).get("status") == "failed"))
    failed_total = sum(1 for i in wanted if done.get(i, {}).get("status") == "failed")
    ex: _PoolExecutor | _DaskExecutor = (_DaskExecutor(dask, workers) if dask
                                         else _PoolExecutor(workers))
    attempts: dict[int, int] = {}
    runs = {i: spec.run(i) for i in todo}

    def submit(i: int) -> Any:
        attempts[i] = attempts.get(i, 0) + 1
        run = runs[i]
        fut = ex.submit(run, run.plant or plant_default, str(store.run_dir(i)), keep_timeseries)
        index_of[fut] = i
        return fut

    index_of: dict[Any, int] = {}
    try:
        pending = {submit(i) for i in todo}
        while pending:
            broken: list[int] = []
            for fut in ex.completed(pending):
                pending.discard(fut)
                i = index_of.pop(fut)
                try:
                    summary = fut.result()
                except BrokenProcessPool:
                    broken.append(i)
                    continue
                except Exception as exc:  # dask: KilledWorker, a lost worker, ...
                    summary = {"completed": False, "error": f"{type(exc).__name__}: {exc}"}
                rec = make_record(runs[i], summary, store.run_dir(i), attempts[i])
                store.append(rec)
                if rec["status"] == "ok":
                    n_ok += 1
                else:
                    n_failed += 1
                    failed_total += 1
                bar.update(1)
                bar.set_postfix(failed=failed_total)
            if broken:  # a worker died: new pool, retry once, then record the failure
                ex.renew()
                for i in broken:
                    if attempts[i] >= 2:
                        rec = make_record(runs[i], {
                            "completed": False,
                            "error": "worker process died while running this run (crash in "
                                     "the FMU or the solver, or killed)"},
                            store.run_dir(i), attempts[i])
                        store.append(rec)
                        n_failed += 1
                        failed_total += 1
                        bar.update(1)
                    else:
                        pending.add(submit(i))
    except BaseException:
        ex.close(cancel=True)
        bar.close()
        raise
    ex.close()
    bar.close()
    return CampaignResult(out_dir=Path(out_dir), n_runs=len(wanted),
                          n_skipped=len(wanted) - len(todo), n_ok=n_ok, n_failed=n_failed,
                          wall_s=time.perf_counter() - t0)


def replay_run(spec: CampaignSpec, index: int, out_dir: Path, plant: str | Path | None = None
               ) -> dict[str, Any]:
    """Re-run run ``index`` in this process into ``out_dir`` (time series kept); return its
    summary. Same inputs as in the campaign, so the same physics (see ``physics_view``)."""
    run = spec.run(index)
    base = resolve_plant(spec, plant)
    return execute_run(run, run.plant or base, str(out_dir), "all")
