"""The falsification file (TOML), and a point of its search space -> a campaign run.

Layout (units in the comments)::

    [falsify]
    name = "slalom-nominal"
    seed = 1                        # CMA-ES, random baseline and run seeds derive from it
    budget = 200                    # evaluations per search, and as many uniform random runs
    controllers = ["nominal"]       # one search per maneuver x controller
    popsize = 10                    # CMA-ES population (a batch); default 4 + 3 ln d
    sigma0 = 0.3                    # CMA-ES initial step, in unit-cube coordinates
    margins = ["rear_slip/true"]    # objective: min of these robustness margins (default: all)
    friction_to_controller = "auto" # as a campaign's: tell model-based controllers the friction
    friction_step = 0.01            # friction levels on a grid (a told controller is built once
                                    # per level and worker, ~1-3 s); 0: continuous
    plant = "..."                   # plant FMU; fmi = "2" | "3" (as a campaign's)
    worst = 3                       # worst runs written per search
    bus = "local"                   # control path (as a campaign's): "none" or the lockstep CAN
                                    # bridge on an in-process bus; default "local" when the
                                    # space has CAN dimensions, else "none"

    [[maneuvers]]                   # as a campaign's [[maneuvers]] (scenario, name, duration...)
    scenario = "slalom"
    duration = 6.0

    [tires]                         # the tire trajectory inside the box (see .space)
    mode = "piecewise"              # piecewise | vertex | nominal
    segments = 4

    [search]                        # ranges [lo, hi] of the other dimensions (see .space)
    friction = [0.9, 1.1]
    speed = [8.0, 12.0]
    driver = { amplitude_deg = [6.0, 14.0], frequency_hz = [0.3, 0.8] }
    can = { loss = [0.0, 0.3], burst = [0, 10] }   # CAN faults (see .space)

    [can]                           # fixed CAN settings of every run (as a campaign's [can]);
    burst_period = 1.0              # seed = N fixes the fault draws' seed (default: the run's)
    [box]                           # as a campaign's (replaces the scenarios' box)
    [controller_config.gcmpc]       # as a campaign's

The maneuvers, box, controller configs, plant and friction semantics are parsed by the campaign
spec (:func:`testbench.campaign.spec.campaign_from_dict`), so a run here is a campaign run
(:class:`~testbench.campaign.spec.RunSpec`) executed by the campaign engine.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from gcmpc_fmu.vehicle import VehicleParams
from testbench.campaign.spec import (
    MAX_RUNS,
    CampaignError,
    CampaignSpec,
    RunSpec,
    TireSampling,
    _load,
    build_run,
    campaign_from_dict,
    effective_scenario,
    read_toml,
)
from testbench.falsify.space import (
    TIRE_MODES,
    FalsifyError,
    RunDraft,
    SearchSpace,
    TireSpace,
    parse_ranges,
)
from testbench.robustness import MARGINS
from testbench.scenario import ScenarioError, check_length

PHASES = ("search", "random")


@dataclass(frozen=True)
class Search:
    """One falsification: a maneuver and a controller."""

    id: int
    maneuver: int  # index into the campaign's maneuvers
    controller: str
    label: str  # "<maneuver>-<controller>", the folder name


@dataclass(frozen=True)
class FalsifySpec:
    name: str
    seed: int
    budget: int
    controllers: tuple[str, ...]
    campaign: CampaignSpec  # maneuvers, box, plant, controller configs, friction semantics
    space: SearchSpace
    popsize: int | None
    sigma0: float
    margins: tuple[str, ...] | None  # None: every margin the run has (robustness "min")
    worst: int
    source: str
    fingerprint: str

    @property
    def searches(self) -> list[Search]:
        out = []
        for mi, man in enumerate(self.campaign.maneuvers):
            for c in self.controllers:
                out.append(Search(len(out), mi, c, f"{man.label}-{c}"))
        return out

    def objective(self, summary: dict[str, Any]) -> float:
        """The score to minimize: robustness min over ``margins`` (NaN when missing)."""
        rob = summary.get("robustness") or {}
        if self.margins is None:
            v = rob.get("min")
            return float(v) if isinstance(v, int | float) and math.isfinite(v) else math.nan
        vals = [rob.get(m) for m in self.margins]
        vals = [float(v) for v in vals if isinstance(v, int | float) and math.isfinite(v)]
        return min(vals) if vals else math.nan

    def run_seed(self, search: Search, phase: str, index: int) -> int:
        ss = np.random.SeedSequence(self.seed,
                                    spawn_key=(search.id, PHASES.index(phase), index))
        return int(ss.generate_state(1, dtype=np.uint32)[0])

    def run(self, search: Search, phase: str, index: int, u: np.ndarray) -> RunSpec:
        """The campaign run of point ``u`` (evaluation ``index`` of ``phase``)."""
        man = self.campaign.maneuvers[search.maneuver]
        base = _load(man.scenario_path)
        draft = RunDraft()
        self.space.apply(u, draft)
        speed = draft.speed if draft.speed is not None else (
            man.vx if man.vx is not None else base.vx0)
        man2 = replace(man, driver={**man.driver, **draft.driver})
        tires = self.space.tires
        sampling = TireSampling("nominal" if tires.mode == "nominal" else "schedule")
        sc = effective_scenario(base, man2, sampling, speed, draft.friction, self.campaign.box)
        changes = dict(draft.scenario)
        if tires.mode != "nominal":
            changes["tire_schedule"] = tires.schedule(self.space.tire_coordinates(u),
                                                      sc.duration, sc.box)
        sc = sc.with_overrides(**changes, name=f"{sc.name}-falsify")
        return build_run(self.campaign, man, sc, search.controller, index=index, sample=index,
                         replicate=0, seed=self.run_seed(search, phase, index),
                         tire=f"{tires.mode}({tires.segments})" if tires.mode != "nominal"
                         else "nominal", speed=speed, friction=draft.friction, can=draft.can)

    def store_key(self, search: Search, phase: str) -> _StoreKey:
        return _StoreKey(f"{self.name}/{search.label}/{phase}",
                         f"{self.fingerprint}-{search.id}-{phase}")

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "seed": self.seed, "budget": self.budget,
                "controllers": list(self.controllers), "dimensions": self.space.names,
                "popsize": self.popsize, "sigma0": self.sigma0,
                "margins": list(self.margins) if self.margins else None,
                "source": self.source, "fingerprint": self.fingerprint}


@dataclass(frozen=True)
class _StoreKey:
    """What :class:`testbench.campaign.store.RunStore` needs of a spec: a name and a
    fingerprint (a store holds one phase of one search)."""

    name: str
    fingerprint: str

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "fingerprint": self.fingerprint}


def _int(v: Any, where: str, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise FalsifyError(f"{where}: expected an integer >= {lo}, got {v!r}")
    return int(v)


def load_falsify(path: str | Path) -> FalsifySpec:
    path = Path(path)
    data = read_toml(path, "falsification", FalsifyError)
    return falsify_from_dict(data, base_dir=path.parent, source=str(path))


def falsify_from_dict(data: dict[str, Any], base_dir: Path = Path("."),
                      source: str = "<dict>", budget: int | None = None) -> FalsifySpec:
    where = f"falsification {source}"
    known = {"falsify", "maneuvers", "tires", "search", "box", "controller_config", "can"}
    extra = set(data) - known
    if extra:
        raise FalsifyError(f"{where}: unknown table(s) {sorted(extra)}; known: {sorted(known)}")
    f = dict(data.get("falsify", {}))
    known_f = {"name", "seed", "budget", "controllers", "popsize", "sigma0", "margins",
               "friction_to_controller", "plant", "fmi", "worst", "friction_step", "bus"}
    extra = set(f) - known_f
    if extra:
        raise FalsifyError(f"{where} [falsify]: unknown field(s) {sorted(extra)}")
    seed = _int(f.get("seed", 0), f"{where} [falsify] seed", 0)
    n = _int(budget if budget is not None else f.get("budget", 200),
             f"{where} budget", 1)
    popsize = (_int(f["popsize"], f"{where} [falsify] popsize", 2) if "popsize" in f else None)
    sigma0 = f.get("sigma0", 0.3)
    if isinstance(sigma0, bool) or not isinstance(sigma0, int | float) or not 0 < sigma0 <= 1:
        raise FalsifyError(f"{where} [falsify] sigma0: expected a number in (0, 1], "
                           f"got {sigma0!r}")
    margins = None
    if "margins" in f:
        margins = tuple(str(m) for m in f["margins"])
        bad = [m for m in margins if m not in MARGINS and not m.startswith("regulation/")]
        if not margins or bad:
            raise FalsifyError(f"{where} [falsify] margins: {bad or 'empty'}; known: "
                               f"{', '.join(MARGINS)}, regulation/<criterion>")
    worst = _int(f.get("worst", 3), f"{where} [falsify] worst", 1)
    camp = {"campaign": {"name": str(f.get("name", Path(source).stem)), "seed": seed,
                         "controllers": list(f.get("controllers", ["gcmpc"]))},
            "maneuvers": data.get("maneuvers", [])}
    for k in ("friction_to_controller", "plant", "fmi", "bus"):
        if k in f:
            camp["campaign"][k] = f[k]
    for k in ("box", "controller_config", "can"):
        if k in data:
            camp[k] = data[k]
    has_can = "can" in dict(data.get("search", {}))
    if has_can and "bus" not in f:  # CAN dimensions: the lockstep CAN path on the local bus
        camp["campaign"]["bus"] = "local"
    if has_can and str(f.get("bus")) == "none":
        raise FalsifyError(f"{where} [search] can: CAN fault dimensions need a CAN path, "
                           "but [falsify] bus = \"none\"")
    try:
        cspec = campaign_from_dict(camp, base_dir=base_dir, source=source)
    except CampaignError as exc:  # named as this file names it ([falsify], not [campaign])
        raise FalsifyError(str(exc).replace(f"campaign {source} [campaign]",
                                            f"{where} [falsify]")) from None
    t = dict(data.get("tires", {}))
    extra = set(t) - {"mode", "segments"}
    if extra:
        raise FalsifyError(f"{where} [tires]: unknown field(s) {sorted(extra)}")
    mode = str(t.get("mode", "piecewise"))
    if mode not in TIRE_MODES:
        raise FalsifyError(f"{where} [tires] mode: {mode!r} is not one of {', '.join(TIRE_MODES)}")
    tires = TireSpace(mode, _int(t.get("segments", 4), f"{where} [tires] segments", 1))
    fstep = f.get("friction_step", 0.01)
    if isinstance(fstep, bool) or not isinstance(fstep, int | float) or fstep < 0:
        raise FalsifyError(f"{where} [falsify] friction_step: expected a number >= 0, "
                           f"got {fstep!r}")
    ranges = parse_ranges(dict(data.get("search", {})), where,
                          {"friction": float(fstep)} if fstep > 0 else None)
    for r in ranges:  # the physical side of an interval: a car that moves, a road with grip
        if r.name in ("speed", "friction") and not r.lo > 0.0:
            raise FalsifyError(f"{where} [search] {r.name}: must be > 0 over the whole range, "
                               f"got [{r.lo:g}, {r.hi:g}]")
        if r.name == "speed":
            for k, man in enumerate(cspec.maneuvers):
                if man.distance is not None:  # the slowest run is the longest
                    sc = _load(man.scenario_path)
                    try:
                        check_length(man.distance / r.lo, sc.step, None,
                                     f"{where} [[maneuvers]] #{k + 1} at speed {r.lo:g} m/s")
                    except ScenarioError as exc:
                        raise FalsifyError(str(exc)) from None
    space = SearchSpace(ranges, tires)
    n_searches = len(cspec.maneuvers) * len(cspec.controllers)
    if n * n_searches * len(PHASES) > MAX_RUNS:
        raise FalsifyError(f"{where}: budget {n} x {n_searches} search(es) x {len(PHASES)} "
                           f"phases = {n * n_searches * len(PHASES)} runs; at most {MAX_RUNS}")
    if "seed" in cspec.can and not isinstance(cspec.can["seed"], int):
        raise FalsifyError(f"{where} [can] seed: expected an integer, got {cspec.can['seed']!r}")
    clash = sorted({r.name[4:] for r in ranges if r.name.startswith("can.")} & set(cspec.can))
    if clash:
        raise FalsifyError(f"{where} [can] {clash}: also search dimensions (can.<name>); "
                           "give each in one place")
    if space.dim == 0:
        raise FalsifyError(f"{where}: empty search space (no [search] range, tires nominal)")
    for r in ranges:  # every driver range must build at both ends
        if r.name.startswith("driver."):
            for man in cspec.maneuvers:
                sc = _load(man.scenario_path)
                for v in (r.lo, r.hi):
                    try:  # built as the campaign spec checks its maneuvers' drivers
                        sc.with_overrides(driver_spec={**sc.driver_spec, **man.driver,
                                                       r.name[7:]: v}).driver(
                            VehicleParams().steering_ratio)
                    except ValueError as exc:
                        raise FalsifyError(f"{where} [search] {r.name} = {v}: {exc}") from None
    h = hashlib.sha256(json.dumps({**data, "falsify": {**f, "budget": None}},
                                  sort_keys=True, default=str).encode())
    h.update(cspec.fingerprint.encode())
    return FalsifySpec(name=cspec.name, seed=seed, budget=n, controllers=cspec.controllers,
                       campaign=cspec, space=space, popsize=popsize, sigma0=float(sigma0),
                       margins=margins, worst=worst, source=source,
                       fingerprint=h.hexdigest()[:16])
