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
from collections.abc import Callable, Iterable, Iterator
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
        finite = [x for x in self.scores if math.isfinite(x)]
        return min(finite) if finite else math.nan


@dataclass
class SearchResult:
    search: Search
    phases: dict[str, PhaseResult]


Job = tuple[RunSpec, str, Path]  # (run, plant FMU, run folder)
OnDone = Callable[[RunSpec, dict[str, Any], int], None]  # (run, summary, attempts)


class Evaluator:
    """Runs batches of campaign runs on the campaign engine's process pool or Dask cluster,
    one executor (and so one set of worker processes, with their designs) for every batch."""

    def __init__(self, workers: int | None = None, dask: str | None = None,
                 keep_timeseries: str = "none") -> None:
        self.workers = workers or os.cpu_count() or 1
        self.keep = keep_timeseries
        self.ex: _PoolExecutor | _DaskExecutor = (_DaskExecutor(dask, self.workers) if dask
                                                  else _PoolExecutor(self.workers))
        self._in_flight: dict[Any, tuple[Job, OnDone]] = {}  # future -> job, its callback
        self._attempts: dict[tuple[str, int], int] = {}

    @staticmethod
    def _key(job: Job) -> tuple[str, int]:
        return (str(job[2]), job[0].index)

    def _submit(self, job: Job, on_done: OnDone) -> None:
        run, plant, run_dir = job
        key = self._key(job)
        self._attempts[key] = self._attempts.get(key, 0) + 1
        self._in_flight[self.ex.submit(run, plant, str(run_dir), self.keep)] = (job, on_done)

    def run(self, jobs: list[Job], on_done: OnDone,
            filler: Iterator[tuple[Job, OnDone]] | None = None) -> None:
        """Execute ``(run, plant, run_dir)`` jobs; call ``on_done(run, summary, attempts)`` as
        each completes (a worker that dies: new pool, one retry, then a failed summary).

        ``filler``: jobs with their own callbacks that keep idle workers busy while the batch's
        last runs finish (a batch barrier otherwise leaves them idle): one is submitted whenever
        fewer runs than workers are in flight. A filler still running when the batch is done
        stays in flight; it completes during the next call or :meth:`drain`."""
        waiting = {self._key(j) for j in jobs}
        for j in jobs:
            self._submit(j, on_done)
        while waiting:
            while filler is not None and len(self._in_flight) < self.workers:
                nxt = next(filler, None)
                if nxt is None:
                    filler = None
                else:
                    self._submit(*nxt)
            waiting.difference_update(self._collect())

    def drain(self) -> None:
        """Wait for every run still in flight and report it."""
        while self._in_flight:
            self._collect()

    def _collect(self) -> list[tuple[str, int]]:
        """Wait until runs in flight complete, report them; return their keys. A worker that
        died breaks the pool: it is renewed and the runs in flight resubmitted once (a run
        whose worker died twice is reported failed)."""
        done = self.ex.wait_some(set(self._in_flight))
        finished = []
        broken = False
        for fut in done:
            job, on_done = self._in_flight.pop(fut)
            key = self._key(job)
            try:
                summary = fut.result()
            except BrokenProcessPool:
                broken = True
                self._in_flight[fut] = (job, on_done)
                continue
            except Exception as exc:  # dask: KilledWorker, a lost worker, ...
                summary = {"completed": False, "error": f"{type(exc).__name__}: {exc}"}
            on_done(job[0], summary, self._attempts[key])
            finished.append(key)
        if broken:  # every future of the old pool is lost: resubmit them on a new one
            self.ex.renew()
            lost = list(self._in_flight.values())
            self._in_flight.clear()
            for job, on_done in lost:
                key = self._key(job)
                if self._attempts[key] >= 2:
                    on_done(job[0], {"completed": False, "error": "worker process died while "
                                     "running this run"}, self._attempts[key])
                    finished.append(key)
                else:
                    self._submit(job, on_done)
        return finished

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
            phase_of: dict[str, _Phase] = {}
            for phase in phases:
                store = RunStore(out_dir / s.label / phase)
                done = store.open(spec.store_key(s, phase), resume=True)
                if ev is None and len(done) < spec.budget:
                    ev = Evaluator(workers, dask, keep_timeseries)
                res.phases[phase] = PhaseResult()
                phase_of[phase] = _Phase(spec, s, phase, store, done, default_plant,
                                         res.phases[phase], bar)
            # the random points do not depend on any score: they fill the workers that the
            # CMA-ES generations' barrier leaves idle, and the rest runs after the search
            rand = phase_of.get("random")
            filler = rand.jobs(range(spec.budget)) if rand is not None else None
            if "search" in phase_of:
                ph = phase_of["search"]
                es = _cma(spec, s)
                n = 0
                while n < spec.budget:
                    X = es.ask()
                    k = min(len(X), spec.budget - n)
                    scores = ph.evaluate(list(range(n, n + k)),
                                         [np.asarray(x) for x in X[:k]], ev, filler)
                    if k == len(X):
                        es.tell(X, scores)
                    n += k
            if rand is not None:
                assert filler is not None
                rest = list(filler)
                if rest:
                    assert ev is not None
                    ev.run([j for j, _ in rest], rand.on_done)
                if ev is not None:
                    ev.drain()
                rand.collect(range(spec.budget))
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


class _Phase:
    """One phase of one search: its store, the runs of its points, their scores."""

    def __init__(self, spec: FalsifySpec, s: Search, phase: str, store: RunStore,
                 done: dict[int, dict[str, Any]], plant: str, pr: PhaseResult,
                 bar: Any) -> None:
        self.spec, self.s, self.phase, self.store, self.done = spec, s, phase, store, done
        self.plant, self.pr, self.bar = plant, pr, bar
        self.points: dict[int, np.ndarray] = {}

    def _stored_score(self, i: int, u: np.ndarray) -> float | None:
        rec = self.done.get(i)
        if rec is None:
            return None
        if not np.allclose(rec.get("u", []), u, rtol=0.0, atol=1e-12):
            raise FalsifyError(
                f"{self.store.out_dir}: stored evaluation {i} is at another point than the "
                "one asked now (the optimizer's sequence changed: cma version?); use "
                "another --out")
        return float(rec["score"])

    def _job(self, i: int, u: np.ndarray) -> Job:
        run = self.spec.run(self.s, self.phase, i, u)
        self.points[i] = u
        return (run, run.plant or self.plant, self.store.run_dir(i))

    def on_done(self, run: RunSpec, summary: dict[str, Any], attempts: int) -> None:
        spec, i = self.spec, run.index
        u = self.points[i]
        score = spec.objective(summary)
        if not math.isfinite(score):
            score = FAILED_SCORE
        rec = make_record(run, summary, self.store.run_dir(i), attempts)
        rec.update({"phase": self.phase, "search": self.s.label, "u": [float(x) for x in u],
                    "params": spec.space.decode(u), "score": score,
                    "tire_schedule": run.scenario.tire_schedule})
        self.store.append(rec)
        self.done[i] = rec
        self.pr.evaluated += 1
        self._set(i, score)
        self.bar.update(1)
        self.bar.set_postfix_str(f"{self.phase} min {self.pr.best:.3f}", refresh=False)

    def _set(self, i: int, score: float) -> None:
        while len(self.pr.scores) <= i:
            self.pr.scores.append(math.nan)
        self.pr.scores[i] = score

    def jobs(self, indices: Iterable[int]) -> Iterator[tuple[Job, OnDone]]:
        """The random phase's runs not yet stored (lazily: a filler)."""
        for i in indices:
            u = self.spec.space.check(random_point(self.spec, self.s, i))
            if self._stored_score(i, u) is None:
                yield self._job(i, u), self.on_done

    def collect(self, indices: Iterable[int]) -> None:
        """Scores of stored evaluations (the phase's result, in index order)."""
        for i in indices:
            rec = self.done[i]
            if i >= len(self.pr.scores) or not math.isfinite(self.pr.scores[i]):
                self._set(i, float(rec["score"]))
                self.bar.update(1)

    def evaluate(self, indices: list[int], points: list[np.ndarray], ev: Evaluator | None,
                 filler: Iterator[tuple[Job, OnDone]] | None = None) -> list[float]:
        """Scores of the points (stored ones read back, the others run as one batch)."""
        jobs = []
        for i, u in zip(indices, points, strict=True):
            u = self.spec.space.check(u)
            stored = self._stored_score(i, u)
            if stored is not None:
                self._set(i, stored)
                self.bar.update(1)
            else:
                jobs.append(self._job(i, u))
        if jobs:
            assert ev is not None
            ev.run(jobs, self.on_done, filler)
        return [self.pr.scores[i] for i in indices]
