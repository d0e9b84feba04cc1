"""The campaign file (TOML) and the enumeration of its runs.

Layout (every field but the maneuvers optional; units in the names or comments)::

    [campaign]
    name = "slalom-robustness"
    seed = 20240601                 # campaign seed: every run's seed derives from it
    runs_per_cell = 10
    controllers = ["gcmpc", "nominal", "none"]
    speeds = [10.0, 15.0]           # m/s initial speeds; omitted: each maneuver's own
    friction = [1.0, 0.7]           # multiples of the plant's nominal mu
    friction_to_controller = "never" # never (default): the friction level is not told, the
                                    # controllers design for the nominal mu; auto: tell them
    plant = "path/to/plant.fmu"     # default: the bundled SingleTrack FMU (``fmi`` = "2" | "3")
    interface = "path/to/plant.toml"  # the plant interface (default: the FMU model's bundled one)
    bus = "local"                   # control path: "none" (default: the controller in-process)
                                    # or the lockstep CAN bridge on an in-process bus ("local",
                                    # "virtual"), as gcmpc-bench run --bus

    [[maneuvers]]
    scenario = "slalom"             # bundled name or a path (relative to the campaign file)
    name = "slalom-4s"              # label (default: the scenario name)
    duration = 4.0                  # s, or: distance = 90.0 (m, duration = distance / speed)
    plant = "..."                   # this maneuver's plant FMU
    driver = { amplitude_deg = 8 }  # overrides of the scenario's [driver] table
    vx = 14.0                       # m/s, initial speed (used when [campaign] has no speeds)

    [[tires]]                       # tire-uncertainty samplings (default: the scenarios' own)
    variation = "uniform"           # uniform | constant | vertex | switching | nominal
    correlation_time = 0.375        # s (uniform; or hold = knot spacing [s])
    [[tires]]
    variation = "switching"
    dwell = 0.5                     # s between vertex switches

    [box]                           # replaces the scenarios' uncertainty box (fractions)
    C = 0.2
    mu = 0.1
    Rmu = 0.1

    [controller_config.gcmpc]       # settings of make_controller("gcmpc", ...) (the vehicle,
                                    # the box and the period are the run setup's)
    backend = "daqp"

    [can]                           # CAN path settings of every run (needs a bus), over the
    loss = 0.05                     # scenario's own [can] table: fault injection (loss, delay
    burst = 3                       # probabilities per frame, burst frames, burst_period s,
                                    # fault_direction), rack_hold_cycles, ...; seed: the fault
                                    # draws' seed (default: the run's seed)

Runs are numbered ``0 .. n_runs - 1`` in the order maneuver, tire sampling, speed, friction,
replicate, controller (innermost), so :meth:`CampaignSpec.run` rebuilds any run from the campaign
and its index alone. The seed of run ``i`` comes from ``numpy.random.SeedSequence(campaign seed,
spawn_key=(i // n_controllers,))``: runs that differ only in the controller share their tire
realization (common random numbers: controllers are compared on the same draws).

With a ``bus``, each run's scenario gets a ``[can]`` table: the scenario's own, then the
campaign's ``[can]``, and the fault seed (the campaign's ``[can] seed``, else the run's seed), so
the run's ``scenario.toml`` replays it with ``gcmpc-bench run --bus <bus>`` (the same CAN path:
:mod:`testbench.can_path_factory`).

A friction level ``k`` multiplies the scenario's own ``[tires] friction`` (default 1); the run
setup (:mod:`testbench.run_setup`) applies it to the nominal vehicle of the plant interface's
``[vehicle]`` table (``mu = k mu_nominal``) and sets the plant's ``mu`` parameter role to that
value. The bench's limits use that vehicle. The friction is NOT told to the controllers by
default (``friction_to_controller = "never"``, :data:`DEFAULT_FRICTION_TO_CONTROLLER`: a real
car's road friction is not known in advance, issue #14): a model-based controller designs for
the interface's nominal friction and the run records ``friction_told = False``; with "auto" a
model-based controller (registered with ``takes_vehicle=True``) designs for the run's vehicle,
friction included (``friction_told = True``), unless the maneuver's scenario itself says
``[tires] friction_known = false``. The run's scenario carries the outcome as its
``friction_known`` (written to the run's ``scenario.toml``), so ``gcmpc-bench run`` of that file
replays the run.
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gcmpc_fmu.uncertain_tire import UncertaintyBox
from gcmpc_fmu.vehicle import VehicleParams
from testbench.scenario import (
    NOMINAL_BOX,
    Scenario,
    ScenarioError,
    check_length,
    load_scenario,
)
from testbench.tire_variation import VARIATIONS, hold_for_correlation_time

# A campaign's default: the road friction is not told to the controllers (issue #14)
DEFAULT_FRICTION_TO_CONTROLLER = "never"


# the most runs one campaign (or one falsification) may enumerate: each run's spec is built in
# the client (~1.5 kB and 0.1 ms each: tracemalloc over the 20,000 specs of a one-maneuver
# campaign), so 10^5 runs take ~150 MB before the first one starts
# (and ~2.5 h on two workers at 0.09 s per run); split a larger study into campaigns of their
# own seeds
MAX_RUNS = 10**5


class CampaignError(ValueError):
    """A campaign file is missing or malformed; the message names the field."""


@dataclass(frozen=True)
class TireSampling:
    """One tire-uncertainty sampling: a variation kind and its time parameter."""

    variation: str
    hold: float | None = None  # s: knot spacing (uniform) or dwell (switching); None: scenario's
    correlation_time: float | None = None  # s, uniform only (as given in the file)

    @property
    def label(self) -> str:
        if self.variation == "uniform" and self.correlation_time is not None:
            return f"uniform(Tc={self.correlation_time:g}s)"
        if self.variation in ("uniform", "switching") and self.hold is not None:
            return f"{self.variation}({self.hold:g}s)"
        return self.variation


@dataclass(frozen=True)
class ManeuverSpec:
    scenario_path: str
    label: str
    duration: float | None = None  # s
    distance: float | None = None  # m
    plant: str | None = None
    driver: dict[str, Any] = field(default_factory=dict)
    vx: float | None = None  # m/s, this maneuver's initial speed when the campaign has no speeds


@dataclass(frozen=True)
class RunSpec:
    """Everything one run needs (picklable: it travels to the workers)."""

    index: int
    sample: int  # index // n_controllers: the tire realization shared across controllers
    replicate: int
    seed: int
    maneuver: str
    controller: str
    tire: str
    speed: float  # m/s initial speed
    friction: float  # the campaign's friction level (the scenario holds the run's friction)
    scenario: Scenario
    controller_config: dict[str, Any]
    friction_told: bool | None  # None: the controller does not model friction ("none")
    plant: str | None  # None: the campaign's default plant, resolved by the runner
    interface: str | None = None  # plant interface TOML; None: the FMU model's bundled one
    bus: str = "none"  # control path: "none" (in-process) or an in-process CAN interface

    @property
    def cell(self) -> tuple[str, str, str, float, float]:
        return (self.maneuver, self.controller, self.tire, self.speed, self.friction)

    def describe(self) -> dict[str, Any]:
        """The run's coordinates (JSON-friendly), as stored with its result."""
        return {"index": self.index, "sample": self.sample, "replicate": self.replicate,
                "seed": self.seed, "maneuver": self.maneuver, "controller": self.controller,
                "tire": self.tire, "speed": self.speed, "friction": self.friction,
                "friction_told": self.friction_told, "controller_config": self.controller_config,
                "scenario": self.scenario.name, "duration": self.scenario.duration,
                "plant_override": self.plant, "interface": self.interface, "bus": self.bus,
                "can": dict(self.scenario.can) if self.bus != "none" else None}


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    seed: int
    runs_per_cell: int
    controllers: tuple[str, ...]
    maneuvers: tuple[ManeuverSpec, ...]
    tires: tuple[TireSampling | None, ...]  # None: each scenario's own variation
    speeds: tuple[float | None, ...]  # None: each scenario's own vx0
    friction: tuple[float, ...]
    controller_config: dict[str, dict[str, Any]]
    box: UncertaintyBox | None = None
    plant: str | None = None
    interface: str | None = None
    fmi: str = "2"
    friction_to_controller: str = DEFAULT_FRICTION_TO_CONTROLLER
    bus: str = "none"  # "none" or an in-process CAN interface (CAN_BUSES)
    can: dict[str, Any] = field(default_factory=dict)  # the [can] table of every run
    source: str = "<dict>"
    fingerprint: str = ""

    @property
    def n_cells(self) -> int:
        return (len(self.maneuvers) * len(self.tires) * len(self.speeds) * len(self.friction)
                * len(self.controllers))

    @property
    def n_runs(self) -> int:
        return self.n_cells * self.runs_per_cell

    def run_seed(self, index: int) -> int:
        """The seed of run ``index`` (a uint32, usable as ``gcmpc-bench run --seed``)."""
        sample = index // len(self.controllers)
        ss = np.random.SeedSequence(self.seed, spawn_key=(sample,))
        return int(ss.generate_state(1, dtype=np.uint32)[0])

    def run(self, index: int) -> RunSpec:
        """Rebuild run ``index`` from the campaign alone."""
        if not 0 <= index < self.n_runs:
            raise IndexError(f"run index {index} out of range 0..{self.n_runs - 1}")
        n_c, n_r = len(self.controllers), self.runs_per_cell
        i = index
        ci, i = i % n_c, i // n_c
        rep, i = i % n_r, i // n_r
        fi, i = i % len(self.friction), i // len(self.friction)
        si, i = i % len(self.speeds), i // len(self.speeds)
        ti, mi = i % len(self.tires), i // len(self.tires)
        man, ctrl, tire = self.maneuvers[mi], self.controllers[ci], self.tires[ti]
        friction = self.friction[fi]
        base = _load(man.scenario_path)
        speed = self.speeds[si]
        if speed is None:
            speed = man.vx if man.vx is not None else base.vx0
        sc = effective_scenario(base, man, tire, speed, friction, self.box)
        return build_run(self, man, sc, ctrl, index=index, sample=index // n_c,
                         replicate=rep, seed=self.run_seed(index),
                         tire=tire.label if tire else sc.tire_variation, speed=speed,
                         friction=friction)

    def runs(self) -> list[RunSpec]:
        return [self.run(i) for i in range(self.n_runs)]

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "seed": self.seed, "runs_per_cell": self.runs_per_cell,
                "controllers": list(self.controllers), "n_runs": self.n_runs,
                "n_cells": self.n_cells, "source": self.source,
                "fingerprint": self.fingerprint}


_SCENARIO_CACHE: dict[str, Scenario] = {}


def _load(path: str) -> Scenario:
    if path not in _SCENARIO_CACHE:
        _SCENARIO_CACHE[path] = load_scenario(path)
    return _SCENARIO_CACHE[path]


def effective_scenario(base: Scenario, man: ManeuverSpec, tire: TireSampling | None,
                       speed: float, friction: float, box: UncertaintyBox | None) -> Scenario:
    """The scenario a run executes: ``base`` with the maneuver's and the cell's overrides."""
    step = base.step
    if man.distance is not None:
        duration = math.ceil(man.distance / speed / step - 1e-9) * step
    elif man.duration is not None:
        duration = man.duration
    else:
        duration = base.duration
    duration = round(round(duration / step) * step, 9)
    changes: dict[str, Any] = {"vx0": float(speed), "duration": duration,
                               "driver_spec": {**base.driver_spec, **man.driver}}
    if tire is not None:
        changes["tire_variation"] = tire.variation
        if tire.hold is not None:
            changes["tire_hold"] = tire.hold
    if box is not None:
        changes["box"] = box
    if friction != 1.0:
        changes["friction"] = base.friction * friction
    return base.with_overrides(**changes)


# the CAN interfaces a campaign run may use: in-process buses (each run its own network, so
# parallel runs do not see each other's frames)
CAN_BUSES = ("local", "virtual")


def build_run(campaign: CampaignSpec, man: ManeuverSpec, sc: Scenario, controller: str, *,
              index: int, sample: int, replicate: int, seed: int, tire: str, speed: float,
              friction: float, can: dict[str, Any] | None = None) -> RunSpec:
    """The run of ``controller`` on the scenario ``sc`` (the maneuver's, with the cell's and the
    run's overrides) under ``campaign``'s settings: its ``[can]`` table with the fault ``seed``
    when the campaign has a bus (``can``: entries over the campaign's ``[can]``, e.g. the
    falsifier's CAN dimensions), whether the controller is told the friction (never when the
    maneuver's scenario withholds it; a withheld friction is written into the run's scenario,
    so that its ``scenario.toml`` replays it), the controller's settings and the plant. The one
    builder of campaign and falsification runs."""
    if campaign.bus != "none":
        sc = sc.with_overrides(can=can_table(sc, {**campaign.can, **(can or {})}, seed))
    told = friction_told(controller, campaign.friction_to_controller)
    if told and not sc.friction_known:  # the maneuver's scenario withholds it
        told = False
    if told is False:
        sc = sc.with_overrides(friction_known=False)
    return RunSpec(index=index, sample=sample, replicate=replicate, seed=seed,
                   maneuver=man.label, controller=controller, tire=tire, speed=float(speed),
                   friction=float(friction), scenario=sc,
                   controller_config=dict(campaign.controller_config.get(controller, {})),
                   friction_told=told, plant=man.plant or campaign.plant,
                   interface=campaign.interface, bus=campaign.bus)


def can_table(sc: Scenario, extra: dict[str, Any], seed: int) -> dict[str, Any]:
    """The ``[can]`` table of a run with a CAN path: the scenario's, then ``extra`` (the
    campaign's ``[can]``, the falsifier's CAN dimensions), the fault ``seed`` unless ``extra``
    fixes one."""
    return {**sc.can, "seed": int(seed), **extra}


def friction_told(controller: str, mode: str = "auto") -> bool | None:
    """Whether the controller is told the friction level under ``mode`` ("auto": a model-based
    controller, registered with ``takes_vehicle``, gets the run's vehicle, friction included;
    "never": it is not told). None for a controller that models nothing (the pass-through).
    A campaign's mode defaults to :data:`DEFAULT_FRICTION_TO_CONTROLLER`."""
    from testbench.run_setup import controller_takes_vehicle

    try:
        models_vehicle = controller_takes_vehicle(controller)
    except ValueError:
        return False
    if not models_vehicle:
        return None
    return mode != "never"


# ---------------------------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------------------------
def _number(v: Any, where: str, positive: bool = True) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise CampaignError(f"{where}: expected a number, got {v!r}")
    if positive and not v > 0:
        raise CampaignError(f"{where}: must be > 0, got {v!r}")
    return float(v)


def read_toml(path: Path, what: str, error: type[Exception]) -> dict[str, Any]:
    """The TOML file ``path`` (a ``what`` file: "campaign", "falsification"); ``error`` names a
    missing file or invalid TOML."""
    if not path.exists():
        raise error(f"{what} file {path} not found")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what} {path}: not valid TOML: {exc}") from None


def load_campaign(path: str | Path) -> CampaignSpec:
    path = Path(path)
    data = read_toml(path, "campaign", CampaignError)
    return campaign_from_dict(data, base_dir=path.parent, source=str(path))


def campaign_from_dict(data: dict[str, Any], base_dir: Path = Path("."),
                       source: str = "<dict>") -> CampaignSpec:
    where = f"campaign {source}"
    known = {"campaign", "maneuvers", "tires", "box", "controller_config", "can"}
    extra = set(data) - known
    if extra:
        raise CampaignError(f"{where}: unknown table(s) {sorted(extra)}; known: {sorted(known)}")
    c = data.get("campaign", {})
    known_c = {"name", "seed", "runs_per_cell", "controllers", "speeds", "friction",
               "friction_to_controller", "plant", "interface", "fmi", "bus"}
    extra = set(c) - known_c
    if extra:
        raise CampaignError(f"{where} [campaign]: unknown field(s) {sorted(extra)}")
    seed = c.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise CampaignError(f"{where} [campaign] seed: expected an integer >= 0, got {seed!r}")
    n = c.get("runs_per_cell", 1)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise CampaignError(f"{where} [campaign] runs_per_cell: expected an integer >= 1, "
                            f"got {n!r}")
    if not isinstance(c.get("controllers", []), list):
        raise CampaignError(f"{where} [campaign] controllers: expected a list of names, got "
                            f"{c['controllers']!r}")
    controllers = tuple(str(x) for x in c.get("controllers", ["none"]))
    if not controllers or len(set(controllers)) != len(controllers):
        raise CampaignError(f"{where} [campaign] controllers: need distinct names, "
                            f"got {list(controllers)}")
    speeds: tuple[float | None, ...] = tuple(
        _number(v, f"{where} [campaign] speeds") for v in c.get("speeds", [])) or (None,)
    friction = tuple(_number(v, f"{where} [campaign] friction")
                     for v in c.get("friction", [1.0]))
    if not friction:
        raise CampaignError(f"{where} [campaign] friction: empty list")
    ftc = str(c.get("friction_to_controller", DEFAULT_FRICTION_TO_CONTROLLER))
    if ftc not in ("auto", "never"):
        raise CampaignError(f"{where} [campaign] friction_to_controller: 'auto' or 'never', "
                            f"got {ftc!r}")
    bus, can = parse_can(c, data.get("can"), where)
    fmi = str(c.get("fmi", "2"))
    if fmi not in ("2", "3"):
        raise CampaignError(f"{where} [campaign] fmi: '2' or '3', got {fmi!r}")

    def resolve(p: str) -> str:
        q = Path(p)
        if q.suffix and not q.is_absolute():
            q = base_dir / q
        return str(q)

    plant = resolve(str(c["plant"])) if "plant" in c else None
    interface = resolve(str(c["interface"])) if "interface" in c else None
    if interface is not None and not Path(interface).is_file():
        raise CampaignError(f"{where} [campaign] interface: {interface} not found")
    mans = data.get("maneuvers", [])
    if not isinstance(mans, list) or not mans:
        raise CampaignError(f"{where}: needs at least one [[maneuvers]] table")
    maneuvers: list[ManeuverSpec] = []
    scenarios: list[Scenario] = []
    texts: list[str] = []
    for k, m in enumerate(mans):
        w = f"{where} [[maneuvers]] #{k + 1}"
        if "scenario" not in m:
            raise CampaignError(f"{w}: missing required field 'scenario'")
        extra = set(m) - {"scenario", "name", "duration", "distance", "plant", "driver", "vx"}
        if extra:
            raise CampaignError(f"{w}: unknown field(s) {sorted(extra)}")
        spath = resolve(str(m["scenario"]))
        try:
            sc = _load(spath)
        except ScenarioError as exc:
            raise CampaignError(f"{w}: {exc}") from None
        if "duration" in m and "distance" in m:
            raise CampaignError(f"{w}: give duration or distance, not both")
        dur = _number(m["duration"], f"{w} duration") if "duration" in m else None
        dist = _number(m["distance"], f"{w} distance") if "distance" in m else None
        drv = dict(m.get("driver", {}))
        man = ManeuverSpec(scenario_path=spath, label=str(m.get("name", sc.name)),
                           duration=dur, distance=dist,
                           plant=resolve(str(m["plant"])) if "plant" in m else None, driver=drv,
                           vx=_number(m["vx"], f"{w} vx") if "vx" in m else None)
        try:  # the driver overrides must build
            sc.with_overrides(driver_spec={**sc.driver_spec, **drv}).driver(
                VehicleParams().steering_ratio)
        except ValueError as exc:
            raise CampaignError(f"{w} driver: {exc}") from None
        maneuvers.append(man)
        scenarios.append(sc)
        texts.append(Path(sc.source).read_text() if Path(sc.source).exists() else sc.source)
    labels = [m.label for m in maneuvers]
    if len(set(labels)) != len(labels):
        raise CampaignError(f"{where}: maneuver names must be distinct, got {labels} "
                            "(set name = ... on repeated scenarios)")
    tires: list[TireSampling | None] = []
    for k, t in enumerate(data.get("tires", [])):
        w = f"{where} [[tires]] #{k + 1}"
        var = str(t.get("variation", ""))
        if var not in VARIATIONS:
            raise CampaignError(f"{w} variation: {var!r} is not one of {', '.join(VARIATIONS)}")
        extra = set(t) - {"variation", "correlation_time", "hold", "dwell"}
        if extra:
            raise CampaignError(f"{w}: unknown field(s) {sorted(extra)}")
        tc = hold = None
        if var == "uniform":
            if "correlation_time" in t and "hold" in t:
                raise CampaignError(f"{w}: give correlation_time or hold, not both")
            if "correlation_time" in t:
                tc = _number(t["correlation_time"], f"{w} correlation_time")
                hold = hold_for_correlation_time(tc)
            elif "hold" in t:
                hold = _number(t["hold"], f"{w} hold")
        elif var == "switching":
            hold = _number(t.get("dwell", t.get("hold", 0.5)), f"{w} dwell")
        tires.append(TireSampling(var, hold=hold, correlation_time=tc))
    if not tires:
        tires = [None]
    tlabels = [t.label if t else "scenario" for t in tires]
    if len(set(tlabels)) != len(tlabels):
        raise CampaignError(f"{where}: repeated tire samplings {tlabels}")
    box = None
    if "box" in data:
        b = data["box"]
        try:
            box = UncertaintyBox(C=float(b.get("C", NOMINAL_BOX.C)),
                                 mu=float(b.get("mu", NOMINAL_BOX.mu)),
                                 R_mu=float(b.get("Rmu", NOMINAL_BOX.R_mu)))
        except (ValueError, TypeError) as exc:
            raise CampaignError(f"{where} [box]: {exc}") from None
    raw_cfg = data.get("controller_config", {})
    if not isinstance(raw_cfg, dict) or not all(isinstance(v, dict) for v in raw_cfg.values()):
        raise CampaignError(f"{where} [controller_config]: expected tables "
                            "[controller_config.<controller>]")
    cfg = {str(k): dict(v) for k, v in raw_cfg.items()}
    unknown_cfg = set(cfg) - set(controllers)
    if unknown_cfg:
        raise CampaignError(f"{where} [controller_config]: {sorted(unknown_cfg)} not among the "
                            f"controllers {list(controllers)}")
    for name in controllers:
        check_controller(name, cfg.get(name, {}), where)
    if plant is not None:  # (a maneuver's own plant is checked by its runs: a failed run each)
        check_plant(plant, interface, f"{where} [campaign] plant")
    n_cells = (len(maneuvers) * len(tires) * len(speeds) * len(friction) * len(controllers))
    if n_cells * n > MAX_RUNS:
        raise CampaignError(f"{where}: {n_cells} cells x {n} runs_per_cell = {n_cells * n} "
                            f"runs; at most {MAX_RUNS} in one campaign (split it: campaigns "
                            "of their own seeds)")
    for k, (m, sc) in enumerate(zip(maneuvers, scenarios, strict=True)):
        w = f"{where} [[maneuvers]] #{k + 1}"
        holds = [t.hold for t in tires if t is not None and t.hold is not None]
        hold = min(holds + ([sc.tire_hold] if sc.tire_variation in ("uniform", "switching")
                            else []), default=None)
        for v in speeds:
            speed = v if v is not None else (m.vx if m.vx is not None else sc.vx0)
            dur = (m.distance / speed if m.distance is not None else
                   m.duration if m.duration is not None else sc.duration)
            try:
                check_length(dur, sc.step, hold, w)
            except ScenarioError as exc:
                raise CampaignError(str(exc)) from None
    h = hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode())
    for t in texts:
        h.update(t.encode())
    return CampaignSpec(
        name=str(c.get("name", Path(source).stem)), seed=int(seed), runs_per_cell=n,
        controllers=controllers, maneuvers=tuple(maneuvers), tires=tuple(tires),
        speeds=speeds, friction=friction, controller_config=cfg, box=box, plant=plant,
        interface=interface, fmi=fmi,
        friction_to_controller=ftc, bus=bus, can=can, source=source,
        fingerprint=h.hexdigest()[:16])


# the controllers whose settings are DasSettings / DesignSpec fields ("gcmpc-c" and
# "gcmpc-kernel" build the "gcmpc" DAS from them; "gcmpc-adaptive" has settings of its own)
DAS_CONTROLLERS = ("gcmpc", "nominal", "gcmpc-c", "gcmpc-kernel")


def check_controller(name: str, config: dict[str, Any], where: str) -> None:
    """Refuse, at load, a controller name the registry does not know, settings for a controller
    that takes none (the pass-through: they would be ignored), and settings of the DAS
    controllers (:data:`DAS_CONTROLLERS`: the factories that take the keywords of
    :func:`gcmpc_fmu.das.make_gcmpc`) that are not its fields or not of their type
    (:class:`gcmpc_fmu.das.DasSettings`; an ``fmu:`` controller's settings are those its FMU
    was built with, the same fields), so that a file is refused, not N runs failed."""
    from gcmpc_fmu.controllers import controller_takes_vehicle

    try:
        model_based = controller_takes_vehicle(name)
    except ValueError as exc:
        raise CampaignError(f"{where} [campaign] controllers: {exc}") from None
    if not model_based and config:
        raise CampaignError(f"{where} [controller_config.{name}]: {name!r} takes no settings, "
                            f"got {sorted(config)}")
    if (name in DAS_CONTROLLERS or name.startswith("fmu:")) and config:
        import dataclasses

        from gcmpc_fmu.das import DasSettings
        from gcmpc_fmu.schedule import DesignSpec

        das = {f.name for f in dataclasses.fields(DasSettings)}
        spec = {f.name for f in dataclasses.fields(DesignSpec)}
        bad = sorted(set(config) - das - spec)
        if bad:
            raise CampaignError(f"{where} [controller_config.{name}] {bad}: not settings of "
                                f"{name!r} "
                                f"(DasSettings fields {sorted(das)}, DesignSpec fields "
                                f"{sorted(spec)})")
        try:
            DasSettings(**{k: v for k, v in config.items() if k in das})
        except (ValueError, TypeError) as exc:
            raise CampaignError(f"{where} [controller_config.{name}]: {exc}") from None


def check_plant(path: str, interface: str | None, where: str) -> None:
    """Refuse, at load, a plant FMU that is missing or that the bench cannot drive."""
    from testbench.plant_interface import InterfaceError, PlantInterface
    from testbench.run_setup import SetupError, plant_interface_for

    try:
        plant_interface_for(Path(path),
                            PlantInterface.load(interface) if interface is not None else None)
    except (SetupError, InterfaceError) as exc:
        raise CampaignError(f"{where}: {exc}") from None


def parse_can(c: dict[str, Any], table: Any, where: str) -> tuple[str, dict[str, Any]]:
    """``[campaign] bus`` and the ``[can]`` table, checked as the CAN path checks them."""
    bus = str(c.get("bus", "none"))
    if bus != "none" and bus not in CAN_BUSES:
        raise CampaignError(f"{where} [campaign] bus: 'none' or an in-process CAN interface "
                            f"({', '.join(CAN_BUSES)}), got {bus!r}")
    if table is None:
        return bus, {}
    if not isinstance(table, dict):
        raise CampaignError(f"{where} [can]: expected a table, got {table!r}")
    can = dict(table)
    if bus == "none":
        raise CampaignError(f"{where} [can]: CAN settings need a CAN path: set [campaign] bus "
                            f"= \"local\" (or {', '.join(CAN_BUSES[1:])})")
    from testbench.can_path import CanPathConfig

    try:
        CanPathConfig.from_mapping({**can, "interface": bus})
    except (ValueError, TypeError) as exc:
        raise CampaignError(f"{where} [can]: {exc}") from None
    bad = sorted(set(can) & {"interface", "channel", "ecu", "mode", "period"})
    if bad:
        raise CampaignError(f"{where} [can]: {bad} belong to the run setup (the bus is "
                            "[campaign] bus, lockstep, the ECU in the worker, the period the "
                            "scenario's step)")
    return bus, can


# ---------------------------------------------------------------------------------------------
# A run's scenario as a TOML file (for the replay command)
# ---------------------------------------------------------------------------------------------
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):  # an inline table
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}"
                               for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to a scenario TOML")


def scenario_toml(sc: Scenario) -> str:
    """A scenario file that :func:`testbench.scenario.load_scenario` reads back to ``sc``
    (up to ``source``)."""
    tables: dict[str, dict[str, Any]] = {
        "scenario": {"name": sc.name, "description": sc.description, "duration": sc.duration,
                     "step": sc.step},
        "initial": {"vx": sc.vx0, "vy": sc.vy0, "r": sc.r0},
        "longitudinal": {"ax": sc.ax, **{k: getattr(sc, k) for k in ("speed_gain", "ax_limit")
                                         if hasattr(sc, k)}},
        "driver": dict(sc.driver_spec),
        "tires": {"variation": sc.tire_variation, "hold": sc.tire_hold, "C": sc.box.C,
                  "mu": sc.box.mu, "Rmu": sc.box.R_mu, "friction": sc.friction,
                  "friction_known": sc.friction_known,
                  # the box's additive channel (docs/guarantee.md), only where it has one
                  **{k: getattr(sc.box, k) for k in ("add_vy", "add_r") if getattr(sc.box, k)},
                  **sc.tire_schedule,
                  **({"uncertainty": _uncertainty_ref(sc.uncertainty_file)}
                     if sc.uncertainty_file else {})},
        "plant": dict(sc.plant_parameters),
        "can": dict(sc.can),
    }
    lines = [f"# generated from {sc.source}"]
    for name, table in tables.items():
        if not table:
            continue
        lines.append(f"\n[{name}]")
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in table.items())
        if name == "tires":  # array of tables: after the [tires] keys, before the next table
            for start, end, scale in sc.friction_patches:
                lines += ["\n[[tires.friction_patch]]", f"start_s = {_toml_value(start)}",
                          f"end_s = {_toml_value(end)}", f"scale = {_toml_value(scale)}"]
    return "\n".join(lines) + "\n"


def _uncertainty_ref(v: str) -> str:
    """A scenario's uncertainty file as an absolute path ("scenario" kept): the run's
    scenario.toml lives elsewhere than the scenario it came from."""
    return v if v == "scenario" else str(Path(v).resolve())
