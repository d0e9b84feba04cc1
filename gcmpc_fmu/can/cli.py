"""``gcmpc-ecu``: run the assistance ECU alone on a CAN bus.

    gcmpc-ecu --interface socketcan --channel vcan0 [--controller gcmpc] [--trigger timer|rx]
              [--duration S] [--log-dir DIR] [--period 0.02]

``--trigger timer`` (default) runs the 20 ms wall-clock cycle (real-time mode of the bench);
``--trigger rx`` runs one cycle per received handwheel frame (lockstep with an external bench).
Prints one line when it listens on the bus (``gcmpc-ecu: running on ...``) and a one-line summary
(cycles, deadline share, mode, receive counters) at the end.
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
from gcmpc_fmu.can.transport import BusConfig, make_bus
from gcmpc_fmu.controller import available_controllers, make_controller
from gcmpc_fmu.threads import single_blas_thread


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gcmpc-ecu", description=__doc__.splitlines()[0])
    p.add_argument("--interface", default="socketcan", help="python-can interface name")
    p.add_argument("--channel", default=None, help="channel (default: vcan0 for socketcan)")
    p.add_argument("--controller", default="gcmpc",
                   help="controller name (make_controller): gcmpc, nominal, none, ...")
    p.add_argument("--trigger", choices=("timer", "rx"), default="timer")
    p.add_argument("--period", type=float, default=0.02, help="cycle period [s]")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    p.add_argument("--log-dir", type=Path, default=None, help="record sbw-ecu.log / .blf here")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not args.period > 0:
        print(f"gcmpc-ecu: --period must be positive, got {args.period}", file=sys.stderr)
        return 2
    try:
        controller = make_controller(args.controller)
    except ValueError as exc:
        print(f"gcmpc-ecu: {exc} (available: {available_controllers()})", file=sys.stderr)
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
    ecu = EcuNode(bus, controller, replace(EcuConfig(), period=args.period))
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    timer = threading.Timer(args.duration, stop.set) if args.duration else None
    if timer is not None:
        timer.start()
    # one line when the ECU listens: a bench or script can start sending after it
    print(f"gcmpc-ecu: running on {cfg.interface} {cfg.channel} (trigger {args.trigger})",
          flush=True)
    try:
        with single_blas_thread():  # see gcmpc_fmu.threads: small matrices, one thread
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
        f"burst_dropped={s.burst_dropped} out_of_range={s.out_of_range}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
