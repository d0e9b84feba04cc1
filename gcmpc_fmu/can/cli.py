"""``gcmpc-ecu``: run the assistance ECU alone on a CAN bus.

    gcmpc-ecu --interface socketcan --channel vcan0 [--controller gcmpc] [--trigger timer|rx]
              [--duration S] [--log-dir DIR] [--period 0.02]
              [--key-file PATH | --key-env NAME] [--trip-file PATH]

``--trigger timer`` (default) runs the 20 ms wall-clock cycle (real-time mode of the bench);
``--trigger rx`` runs one cycle per received handwheel frame (lockstep with an external bench).
``--key-file`` / ``--key-env`` switch on the SecOC-style authentication (the key from a file or
an environment variable, see :func:`gcmpc_fmu.can.secoc.load_key`); without them the ECU talks
classic CAN without authentication. ``--trip-file`` keeps the ECU's SecOC trip counter between
starts (see :class:`gcmpc_fmu.can.secoc.FileTripStore`); without it a restarted ECU begins at
trip 1 again and its commands are refused by a rack that is still running. Prints
``gcmpc-ecu: ready ...`` once it listens, and a one-line summary (cycles, deadline share, mode,
receive counters) at the end.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from dataclasses import replace
from pathlib import Path

from gcmpc_fmu.can.buslog import BusRecorder
from gcmpc_fmu.can.ecu import EcuConfig, EcuNode
from gcmpc_fmu.can.secoc import FileTripStore, SecOcConfig, load_key
from gcmpc_fmu.can.transport import BusConfig, make_bus
from gcmpc_fmu.controllers import (
    available_controllers,
    controller_takes_vehicle,
    make_controller,
)
from gcmpc_fmu.settings_arg import parse_settings
from gcmpc_fmu.threads import single_blas_thread
from gcmpc_fmu.uncertain_tire import UncertaintyBox


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gcmpc-ecu", description=__doc__.splitlines()[0])
    p.add_argument("--interface", default="socketcan", help="python-can interface name")
    p.add_argument("--channel", default=None, help="channel (default: vcan0 for socketcan)")
    p.add_argument("--controller", default="gcmpc",
                   help="controller name (make_controller): gcmpc, nominal, none, ...")
    p.add_argument("--trigger", choices=("timer", "rx"), default="timer")
    p.add_argument("--period", type=float, default=0.02, help="cycle period [s]")
    p.add_argument("--deadline-ms", type=float, default=None,
                   help="compute budget of one controller step [ms] (0: none; default: the "
                        "controller's own, DasSettings.deadline)")
    p.add_argument("--add-vy", type=float, default=0.0, metavar="M_S",
                   help="the uncertainty box's additive bound on vy per step [m/s] (the run's "
                        "scenario [tires] add_vy; default 0: the Table II box alone)")
    p.add_argument("--add-r", type=float, default=0.0, metavar="RAD_S",
                   help="the box's additive bound on r per step [rad/s] ([tires] add_r)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a setting of a model-based controller, repeatable (VALUE JSON or a "
                        "Python literal, as gcmpc-bench run --set), e.g. --set horizon=7; for "
                        "fmu:PATH the settings the FMU was built with")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    p.add_argument("--log-dir", type=Path, default=None, help="record sbw-ecu.log / .blf here")
    key = p.add_mutually_exclusive_group()
    key.add_argument("--key-file", type=Path, default=None,
                     help="SecOC key file (32 hex digits): authenticated frames")
    key.add_argument("--key-env", default=None,
                     help="environment variable holding the SecOC key (32 hex digits)")
    p.add_argument("--trip-file", type=Path, default=None,
                   help="file keeping the SecOC trip counter across restarts (with a key)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.period > 0:
        print(f"gcmpc-ecu: --period must be positive, got {args.period}", file=sys.stderr)
        return 2
    try:
        settings: dict[str, object] = parse_settings(args.set)
        owned = sorted(set(settings) & {"Ts", "box", "deadline", "vehicle", "params"})
        if owned:
            raise ValueError(f"--set {owned}: given by the ECU's own options (--period, "
                             "--add-vy / --add-r, --deadline-ms), not as settings")
        if settings and not controller_takes_vehicle(args.controller):
            raise ValueError(f"--set: controller {args.controller!r} takes no settings")
        if controller_takes_vehicle(args.controller):  # a model-based controller
            settings["Ts"] = args.period  # designed for the ECU's own cycle
            if args.add_vy or args.add_r:  # the box the car-side run designs on
                settings["box"] = UncertaintyBox(add_vy=args.add_vy, add_r=args.add_r)
            if args.deadline_ms is not None:
                settings["deadline"] = args.deadline_ms / 1e3 if args.deadline_ms > 0 else None
        controller = make_controller(args.controller, **settings)
    except ValueError as exc:
        print(f"gcmpc-ecu: {exc} (available: {available_controllers()})", file=sys.stderr)
        return 2
    secoc = None
    if args.key_file is not None or args.key_env is not None:
        try:
            key = load_key(args.key_file, args.key_env)
            secoc = (SecOcConfig(key, trip_store=FileTripStore(args.trip_file))
                     if args.trip_file is not None else SecOcConfig(key))
        except ValueError as exc:
            print(f"gcmpc-ecu: {exc}", file=sys.stderr)
            return 2
    cfg = BusConfig(args.interface, args.channel)
    try:
        cfg = cfg.resolved()
        bus = make_bus(cfg)
        recorder = (
            BusRecorder(args.log_dir, cfg, stem="sbw-ecu", threaded=True) if args.log_dir else None
        )
    except (ValueError, RuntimeError) as exc:
        print(f"gcmpc-ecu: {exc}", file=sys.stderr)
        return 2
    prepare = getattr(controller, "prepare", None)
    if callable(prepare):  # every online problem set up before the first cycle
        prepare()
    ecu = EcuNode(bus, controller, replace(EcuConfig(), period=args.period, secoc=secoc))
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    timer = threading.Timer(args.duration, stop.set) if args.duration else None
    if timer is not None:
        timer.start()
    try:
        with single_blas_thread():  # see gcmpc_fmu.threads: small matrices, one thread
            # a supervisor (or a test) may wait for this line before it starts the car side
            print(f"gcmpc-ecu: ready on {cfg.interface} {cfg.channel} "
                  f"({'authenticated' if secoc else 'classic CAN'})", flush=True)
            stats = ecu.run(stop, trigger=args.trigger)
    except KeyboardInterrupt:
        stats = None
    finally:
        if timer is not None:
            timer.cancel()
        if recorder is not None:
            recorder.close()
        bus.shutdown()
    s = ecu.inbox.stats
    share = f"{stats.share_met:.4f}" if stats is not None else "n/a"
    print(
        f"gcmpc-ecu: cycles={ecu.cycles} deadline_met={share} mode={ecu.mode.name} "
        f"unknown_id={s.unknown_id} wrong_dlc={s.wrong_dlc} second_sender={s.second_sender} "
        f"burst_dropped={s.burst_dropped} out_of_range={s.out_of_range} "
        f"auth_failed={s.auth_failed} unauthenticated={s.unauthenticated}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
