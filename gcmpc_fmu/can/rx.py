"""Receive path shared by every node: classify raw frames, E2E-check them once per cycle.

:class:`Inbox` is fed raw python-can messages (:meth:`Inbox.push`) as they arrive and processed
once per node cycle (:meth:`Inbox.process_cycle`):

* extended, remote, error and FD frames and identifiers the node neither receives nor sends are
  counted as ``unknown_id`` and dropped; with authentication (:mod:`gcmpc_fmu.can.secoc`) an
  authenticated message is taken only from its secured CAN FD frame once it verifies (failures
  counted as ``auth_failed``, per message ``forged`` / ``replayed``), its plain frames are
  counted as ``unauthenticated`` and dropped, and ``SBW_SecOcSync`` frames resynchronize the
  freshness;
* a received identifier that the node itself transmits is counted as ``second_sender``;
* a frame of a received message with a data length other than 8 is counted as ``wrong_dlc``;
* the remaining frames are queued per message. At the cycle, every queued frame goes through the
  message's :class:`~gcmpc_fmu.can.e2e.E2EReceiver` in arrival order (so the counter sequence is
  followed; a message with no frame this cycle gets one ``NONEWDATA`` call), a frame the P01
  check accepts is decoded and range-checked (out of range: ``out_of_range``, and it enters the
  state machine as an error), and only the newest usable one is kept (OK and the message VALID);
  the older usable ones of a burst are counted as ``burst_dropped``.

Each message's E2E parameters come from its DBC attributes unless the node overrides them.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import can
from cantools.database.can import Database

from gcmpc_fmu.can.dbc import FRAME_LENGTH, Decoded, FrameCodec, load_dbc
from gcmpc_fmu.can.e2e import E2EConfig, E2EReceiver, RxState
from gcmpc_fmu.can.secoc import (
    MSG_SYNC,
    SECURED_LENGTH,
    SECURED_SUFFIX,
    Authenticator,
    SecOcConfig,
    SecOcReceiver,
    parse_sync,
)


@dataclass
class RxStats:
    """Node-level receive counters (unbounded; saturated at 255 when put on the bus)."""

    unknown_id: int = 0
    wrong_dlc: int = 0
    second_sender: int = 0
    burst_dropped: int = 0
    out_of_range: int = 0
    frames: int = 0
    auth_failed: int = 0  # secured frames that did not verify (forged, replayed, malformed)
    unauthenticated: int = 0  # plain frames of an authenticated message


@dataclass
class RxChannel:
    """One received message: its codec, its E2E receiver, its queue and its last valid data."""

    codec: FrameCodec
    receiver: E2EReceiver
    queue: list[bytes] = field(default_factory=list)
    last: Decoded | None = None  # newest usable frame (any cycle)
    fresh: bool = False  # ``last`` arrived in the cycle just processed
    age: int | None = None  # cycles since ``last`` arrived (0: this cycle); None: never
    secoc: SecOcReceiver | None = None
    auth_failures_cycle: int = 0  # secured / plain frames refused since the last cycle
    auth_failures: int = 0  # ... in the cycle just processed
    seen: Decoded | None = None  # newest frame with a correct CRC, usable or not (start-up)

    @property
    def state(self) -> RxState:
        return self.receiver.state

    @property
    def valid(self) -> bool:
        return self.receiver.valid and self.last is not None


class Inbox:
    """Frame classification and per-message E2E supervision of one node."""

    def __init__(
        self,
        receives: Iterable[str],
        sends: Iterable[str] = (),
        ignores: Iterable[str] = (),
        db: Database | None = None,
        e2e: E2EConfig | None = None,
        secoc: SecOcConfig | None = None,
    ) -> None:
        self.db = db or load_dbc()
        self.channels: dict[int, RxChannel] = {}
        self.by_name: dict[str, RxChannel] = {}
        for name in receives:
            codec = FrameCodec(name, self.db)
            cfg = e2e if e2e is not None else E2EConfig.from_message(codec.message, self.db)
            ch = RxChannel(codec, E2EReceiver(codec.data_id, cfg))
            self.channels[codec.frame_id] = ch
            self.by_name[name] = ch
        self.own_ids = {self.db.get_message_by_name(n).frame_id for n in sends}
        self.ignored_ids = {self.db.get_message_by_name(n).frame_id for n in ignores}
        self.secoc = secoc
        self.secured: dict[int, RxChannel] = {}  # secured frame ID -> channel
        self.plain_authenticated: set[int] = set()
        self.sync_id = self.db.get_message_by_name(MSG_SYNC).frame_id
        self._by_data_id: dict[int, RxChannel] = {}
        if secoc is not None:
            auth = Authenticator(secoc.key)
            for name in secoc.messages:
                sec_id = self.db.get_message_by_name(name + SECURED_SUFFIX).frame_id
                if name in self.by_name:
                    ch = self.by_name[name]
                    ch.secoc = SecOcReceiver(auth, ch.codec.data_id)
                    self.secured[sec_id] = ch
                    self.plain_authenticated.add(ch.codec.frame_id)
                    self._by_data_id[ch.codec.data_id] = ch
                elif name in sends:
                    self.own_ids.add(sec_id)
                else:
                    self.ignored_ids.add(sec_id)
        self.stats = RxStats()
        self.second_sender_seen = False  # set by push, cleared by the owner
        # the E2E receivers' plausibility check per message, built once: decode, keep the
        # decoded frame in ``_decoded`` (one per check), refuse (and count) out-of-range values
        self._decoded: list[Decoded] = []
        self._cycle = [(ch, functools.partial(self._check_range, ch.codec.decode))
                       for ch in self.channels.values()]  # the channels, in their order

    def _check_range(self, decode: Callable[[bytes | bytearray], Decoded],
                     data: bytes | bytearray) -> bool:
        dec = decode(data)
        self._decoded.append(dec)
        if dec.out_of_range:
            self.stats.out_of_range += 1
            return False
        return True

    def drain(self, bus: can.BusABC, timeout: float = 0.0) -> int:
        """Move every frame waiting on ``bus`` into the inbox (waiting up to ``timeout`` [s] for
        the first); return how many."""
        n = 0
        msg = bus.recv(timeout=timeout)
        while msg is not None:
            self.push(msg)
            n += 1
            msg = bus.recv(timeout=0.0)
        return n

    def push(self, msg: can.Message) -> None:
        """Classify one received frame (cheap; the E2E work is done in :meth:`process_cycle`)."""
        self.stats.frames += 1
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self.stats.unknown_id += 1
            return
        fid = msg.arbitration_id
        if fid in self.own_ids:
            self.stats.second_sender += 1
            self.second_sender_seen = True
            return
        if msg.is_fd:
            ch = self.secured.get(fid)
            if ch is not None and ch.secoc is not None:
                payload = ch.secoc.verify(bytes(msg.data))
                if payload is None:
                    self.stats.auth_failed += 1
                    ch.auth_failures_cycle += 1
                else:
                    ch.queue.append(payload)
            elif fid == self.sync_id and self.secoc is not None:
                self._sync(bytes(msg.data))
            elif fid not in self.ignored_ids and fid != self.sync_id:
                self.stats.unknown_id += 1
            return
        if fid in self.plain_authenticated:
            self.stats.unauthenticated += 1
            self.by_channel_id(fid).auth_failures_cycle += 1
            return
        ch = self.channels.get(fid)
        if ch is None:
            if fid not in self.ignored_ids:
                self.stats.unknown_id += 1
            return
        data = bytes(msg.data)
        if msg.dlc != FRAME_LENGTH or len(data) != FRAME_LENGTH:
            self.stats.wrong_dlc += 1
            return
        ch.queue.append(data)

    def by_channel_id(self, frame_id: int) -> RxChannel:
        return self.channels[frame_id]

    def _sync(self, data: bytes) -> None:
        if len(data) != SECURED_LENGTH:
            self.stats.auth_failed += 1
            return
        data_id, fv, trip, mac = parse_sync(data)
        ch = self._by_data_id.get(data_id)
        if ch is None or ch.secoc is None:
            return  # the sync of a message this node does not receive
        if not ch.secoc.sync(fv, mac, trip):
            self.stats.auth_failed += 1
            ch.auth_failures_cycle += 1

    def process_cycle(self) -> None:
        """E2E-check and decode everything queued since the last cycle."""
        stats = self.stats
        decoded = self._decoded
        for ch, check_one in self._cycle:
            newest: Decoded | None = None
            n_ok = 0
            queue, receiver = ch.queue, ch.receiver
            if not queue:
                receiver.no_data()
            else:
                for data in queue:
                    decoded.clear()
                    if receiver.check(data, check_one):
                        newest = decoded[0]
                        n_ok += 1
                    elif decoded and not decoded[0].out_of_range:
                        ch.seen = decoded[0]
                queue.clear()
            if n_ok > 1:
                stats.burst_dropped += n_ok - 1
            ch.auth_failures = ch.auth_failures_cycle
            ch.auth_failures_cycle = 0
            ch.fresh = newest is not None
            if newest is not None:
                ch.last = ch.seen = newest
                ch.age = 0
            elif ch.age is not None:
                ch.age += 1

    def get(self, name: str) -> RxChannel:
        try:
            return self.by_name[name]
        except KeyError:
            raise ValueError(f"this node does not receive {name!r}") from None
