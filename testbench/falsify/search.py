"""The falsifier's loop: CMA-ES (``cma``) against uniform random sampling, same budget, on the
campaign engine's executors, stored and resumable.

For each search (maneuver x controller) two phases run into their own append-only store
(:class:`testbench.campaign.store.RunStore`, ``OUT/<search>/<phase>/runs.jsonl``):

- ``search``: CMA-ES in the unit cube (bounds ``[0, 1]``, start at the centre, step ``sigma0``),
  minimizing the run's objective (:meth:`FalsifySpec.objective`, robustness ``min``). A
  generation is one batch: its ``popsize`` runs go to the executor together. The normal draws come
  from ``numpy.random.default_rng(SeedSequence(seed, spawn_key=(search, 3)))``, so the sequence of
  asked points is a function of the file and of the scores alone;
- ``random``: point ``i`` is ``default_rng(SeedSequence(seed, spawn_key=(search, 2, i)))
  .uniform(size=d)``, the same budget, in batches.

Resume: a rerun (same file; a larger ``--budget`` extends it) re-asks CMA-ES the same points and
takes the stored score for every evaluation already in the store (checking that the stored point
is the one asked), so only the missing evaluations run. A run that fails scores its robustness
up to the failure when it has rows, else ``FAILED_SCORE`` (no information; recorded as failed).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from testbench.campaign.runner import (
    _DaskExecutor,
    _PoolExecutor,
    make_record,
    resolve_plant,
)
from testbench.campaign.spec import RunSpec
from testbench.campaign.store import RunStore
from testbench.falsify.space import FalsifyError
from testbench.falsify.spec import FalsifySpec, Search

FAILED_SCORE = 1.0  # score of a run without any robustness figure (the best possible margin)


@dataclass
class PhaseResult:
    scores: list[float] = field(default_factory=list)  # by evaluation index
    evaluated: int = 0  # in this call (the others came from the store)

    @property
    def best(self) -> float:
        return min(self.scores) if self.scores else math.nan


@dataclass
class SearchResult:
    search: Search
    phases: dict[str, PhaseResult]


class Evaluator:
    """Runs batches of campaign runs on the campaign engine's process pool or Dask cluster."""

    def __init__(self, workers: int | None = None, dask: str | None = None,
                 keep_timeseries: str = "none") -> None:
        self.workers = workers or os.cpu_count() or 1
        self.keep = keep_timeseries
        self.ex: _PoolExecutor | _DaskExecutor = (_DaskExecutor(dask, self.workers) if dask
                                                  else _PoolExecutor(self.workers))

    def run(self, jobs: list[tuple[RunSpec, str, Path]],
            on_done: Callable[[RunSpec, dict[str, Any], int], None]) -> None:
        """Execute ``(run, plant, run_dir)`` jobs; call ``on_done(run, summary, attempts)`` as
        each completes (a worker that dies: new pool, one retry, then a failed summary)."""
        attempts: dict[int, int] = {}
        of: dict[Any, tuple[RunSpec, str, Path]] = {}

        def submit(job: tuple[RunSpec, str, Path]) -> Any:
            run, plant, run_dir = job
            attempts[run.index] = attempts.get(run.index, 0) + 1
            fut = self.ex.submit(run, plant, str(run_dir), self.keep)
            of[fut] = job
            return fut

        pending = {submit(j) for j in jobs}
        while pending:
            broken = []
            for fut in self.ex.completed(pending):
                pending.discard(fut)
                job = of.pop(fut)
                try:
                    summary = fut.result()
                except BrokenProcessPool:
                    broken.append(job)
                    continue
                except Exception as exc:  # dask: KilledWorker, a lost worker, ...
                    summary = {"completed": False, "error": f"{type(exc).__name__}: {exc}"}
                on_done(job[0], summary, attempts[job[0].index])
            if broken:
                self.ex.renew()
                for job in broken:
                    if attempts[job[0].index] >= 2:
                        on_done(job[0], {"completed": False, "error": "worker process died "
                                         "while running this run"}, attempts[job[0].index])
                    else:
                        pending.add(submit(job))

    def close(self, cancel: bool = False) -> None:
        self.ex.close(cancel=cancel)


def random_point(spec: FalsifySpec, search: Search, index: int) -> np.ndarray:
    ss = np.random.SeedSequence(spec.seed, spawn_key=(search.id, 2, index))
    return np.random.default_rng(ss).uniform(size=spec.space.dim)


def _cma(spec: FalsifySpec, search: Search) -> Any:
    import cma

    rng = np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=(search.id, 3)))
    opts: dict[str, Any] = {"bounds": [0.0, 1.0], "seed": math.nan, "verbose": -9,
                            "randn": lambda n, d: rng.standard_normal((n, d)),
                            "verb_disp": 0, "verb_log": 0, "tolfun": 0.0, "tolx": 0.0,
                            "tolfunhist": 0.0, "tolstagnation": 10**9, "maxiter": 10**9}
    if spec.popsize is not None:
        opts["popsize"] = spec.popsize
    return cma.CMAEvolutionStrategy(0.5 * np.ones(spec.space.dim), spec.sigma0, opts)


def run_falsification(spec: FalsifySpec, out_dir: Path, workers: int | None = None,
                      dask: str | None = None, plant: str | Path | None = None,
                      progress: bool = True, keep_timeseries: str = "none",
                      phases: tuple[str, ...] = ("search", "random")) -> list[SearchResult]:
    """Run (or continue) every search of ``spec`` into ``out_dir``; see the module docstring."""
    from tqdm import tqdm

    if spec.space.dim < 2 and "search" in phases:
        raise FalsifyError("CMA-ES needs a search space of at least 2 dimensions")
    out_dir = Path(out_dir)
    default_plant = resolve_plant(spec.campaign, plant)
    ev: Evaluator | None = None
    results = []
    try:
        for s in spec.searches:
            bar = tqdm(total=spec.budget * len(phases), desc=s.label, unit="run",
                       disable=not progress, dynamic_ncols=True, smoothing=0.1)
            res = SearchResult(s, {})
            for phase in phases:
                store = RunStore(out_dir / s.label / phase)
                done = store.open(spec.store_key(s, phase), resume=True)
                if ev is None and len(done) < spec.budget:
                    ev = Evaluator(workers, dask, keep_timeseries)
                pr = PhaseResult()
                res.phases[phase] = pr
                evaluate = _batch_evaluator(spec, s, phase, store, done, ev, default_plant, pr,
                                            bar)
                if phase == "search":
                    es = _cma(spec, s)
                    n = 0
                    while n < spec.budget:
                        X = es.ask()
                        k = min(len(X), spec.budget - n)
                        scores = evaluate(list(range(n, n + k)), [np.asarray(x) for x in X[:k]])
                        if k == len(X):
                            es.tell(X, scores)
                        n += k
                else:
                    idx = list(range(spec.budget))
                    evaluate(idx, [random_point(spec, s, i) for i in idx])
                bar.set_postfix({p: f"{r.best:.3f}" for p, r in res.phases.items()})
            bar.close()
            results.append(res)
    except BaseException:
        if ev is not None:
            ev.close(cancel=True)
        raise
    if ev is not None:
        ev.close()
    return results


def _batch_evaluator(spec: FalsifySpec, s: Search, phase: str, store: RunStore,
                     done: dict[int, dict[str, Any]], ev: Evaluator | None, plant: str,
                     pr: PhaseResult, bar: Any) -> Callable[[list[int], list[np.ndarray]],
                                                            list[float]]:
    def evaluate(indices: list[int], points: list[np.ndarray]) -> list[float]:
        scores: dict[int, float] = {}
        jobs = []
        runs = {}
        for i, u in zip(indices, points, strict=True):
            u = spec.space.check(u)
            rec = done.get(i)
            if rec is not None:
                if not np.allclose(rec.get("u", []), u, rtol=0.0, atol=1e-12):
                    raise FalsifyError(
                        f"{store.out_dir}: stored evaluation {i} is at another point than the "
                        "one asked now (the optimizer's sequence changed: cma version?); use "
                        "another --out")
                scores[i] = float(rec["score"])
                bar.update(1)
                continue
            run = spec.run(s, phase, i, u)
            runs[i] = (run, u)
            jobs.append((run, run.plant or plant, store.run_dir(i)))

        def on_done(run: RunSpec, summary: dict[str, Any], attempts: int) -> None:
            u = runs[run.index][1]
            score = spec.objective(summary)
            if not math.isfinite(score):
                score = FAILED_SCORE
            rec = make_record(run, summary, store.run_dir(run.index), attempts)
            rec.update({"phase": phase, "search": s.label, "u": [float(x) for x in u],
                        "params": spec.space.decode(u), "score": score,
                        "tire_schedule": run.scenario.tire_schedule})
            store.append(rec)
            done[run.index] = rec
            scores[run.index] = score
            pr.evaluated += 1
            bar.update(1)
            best = min([*scores.values(), *(x for x in pr.scores if math.isfinite(x))])
            bar.set_postfix_str(f"{phase} min {best:.3f}", refresh=False)

        if jobs:
            assert ev is not None
            ev.run(jobs, on_done)
        out = [scores[i] for i in indices]
        for i in indices:
            while len(pr.scores) <= i:
                pr.scores.append(math.nan)
            pr.scores[i] = scores[i]
        return out

    return evaluate
