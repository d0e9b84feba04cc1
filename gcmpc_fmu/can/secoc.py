"""SecOC-style authentication of the safety-relevant frames: truncated AES-CMAC plus freshness.

Authenticated messages (``AUTHENTICATED``: the road-wheel command, the handwheel, the vehicle
motion and the rack feedback) travel as CAN FD frames of 12 bytes on their own identifier (the
DBC's ``...Sec`` message, ``SecOCPlainMessage`` names the plain one): bytes 0..7 are the
E2E-protected payload of the plain message, byte 8 the 8 low bits of the freshness value,
bytes 9..11 the 24 most significant bits of

    MAC = AES-CMAC(key, data ID (2 bytes) || payload (8 bytes) || trip (3 bytes) || FV (4 bytes))

(big endian) with the plain message's ``E2EDataID``. The freshness is, as in AUTOSAR SecOC's
freshness value manager, a trip counter and a message counter: ``trip`` is the sender node's
trip counter, +1 at every start of its :class:`~gcmpc_fmu.can.tx.TxPort` and kept by a
:class:`TripStore` (:class:`FileTripStore` persists it; the default :class:`MemoryTripStore`
only within one process), and ``FV`` a 32-bit message counter per message and trip, +1 per
frame (:class:`SecOcSender`). The receiver (:class:`SecOcReceiver`) rebuilds the full FV from the
truncated one as the smallest value above the last accepted FV with those low bits, accepts the
frame when it is at most ``ACCEPTANCE_WINDOW`` ahead and the MAC verifies under its current
trip, and only then moves its FV forward: a replayed frame (an older FV) or a forged one (no key)
fails, and is counted (as ``replayed`` when its MAC verifies under an FV already used, else
``forged``).

Synchronization: before the first frame of a trip and before every ``SYNC_EVERY``-th frame
after it, each sender also sends ``SBW_SecOcSync`` with its message's data ID, its trip, the last
message counter it used and a MAC over ``data ID || "SYNC" || trip || FV``. A receiver takes a
verified sync that is ahead of it: a newer trip (the sender restarted: the receiver follows at
once) or the same trip and an FV not behind its own (it lost more than the window); a sync of an
older trip or behind in the trip is refused (a replayed sync fails). When a message counter
reaches 2**32 - 1 the sender takes a new trip; when the trips are used up it goes silent
(``FRESHNESS_EXHAUSTED``). A frame that would need an FV past 2**32 - 1 is refused and counted
(``exhausted``): nothing in the receive path raises.

The 16-byte key is 32 hex digits (whitespace ignored; nothing else, raw binary files are
refused) in a file or an environment variable named on the command line (:func:`load_key`);
tests use a test key. Classic CAN without authentication stays selectable (no key: 8-byte
frames on the plain identifiers).
"""

from __future__ import annotations

import os
import re
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

KEY_BYTES = 16
MAC_BYTES = 3  # 24-bit truncated MAC
FV_BITS = 32  # message counter bits (per trip)
FV_MAX = (1 << FV_BITS) - 1  # last message counter of a trip; the next frame starts a new trip
TRIP_BITS = 24  # trip counter bits (the sync frame's 3 formerly reserved bytes)
TRIP_MAX = (1 << TRIP_BITS) - 1  # last trip: after it the sender is FRESHNESS_EXHAUSTED
FV_TRUNC_MASK = 0xFF  # 8 freshness bits in the frame
SECURED_LENGTH = 12  # 8 payload + 1 freshness + 3 MAC bytes: a CAN FD length
ACCEPTANCE_WINDOW = 64  # FVs a frame may be ahead of the last accepted one
SYNC_EVERY = 50  # frames between two sync frames of one message (1 s at 20 ms)
MAC_FAILURE_WINDOW = 50  # secured frames and syncs (of one message) the MAC-failure count looks at
MAC_FAILURE_LIMIT = 5  # MAC failures in that window that raise ``SecOcReceiver.mac_alarm``
MSG_SYNC = "SBW_SecOcSync"
AUTHENTICATED = (
    "SBW_RoadWheelCmd", "SBW_Handwheel", "SBW_VehicleMotion", "SBW_RackFeedback",
)
SECURED_SUFFIX = "Sec"
FRESHNESS_EXHAUSTED = "freshness_exhausted"  # named sender state: last trip used up, silent


def load_key(path: str | Path | None = None, env: str | None = None) -> bytes:
    """The 16-byte AES key as 32 hex digits (whitespace ignored) in the file ``path`` or the
    environment variable ``env``. Raw binary key files are refused: a 16-byte file could just as
    well be a truncated hex key (16 of the 32 digits), and would then silently be a wrong key."""
    if (path is None) == (env is None):
        raise ValueError("give exactly one of a key file or a key environment variable")
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"SecOC key file not found: {p}")
        raw = p.read_bytes()
        try:
            text = raw.decode("ascii")
        except UnicodeDecodeError:
            raise ValueError(f"SecOC key file {p} is not hex text (binary, {len(raw)} bytes): "
                             f"the key file must hold 32 hex digits") from None
        where = str(p)
    else:
        assert env is not None
        if env not in os.environ:
            raise ValueError(f"SecOC key environment variable {env!r} is not set")
        text, where = os.environ[env], f"${env}"
    hexd = re.sub(r"\s+", "", text)
    if not re.fullmatch(r"[0-9a-fA-F]*", hexd):
        raise ValueError(f"SecOC key in {where} must be 32 hex digits (found non-hex characters)")
    if len(hexd) != 2 * KEY_BYTES:
        raise ValueError(f"SecOC key in {where} must be 32 hex digits, found {len(hexd)}")
    return bytes.fromhex(hexd)


class TripStore(Protocol):
    """Where a node keeps its trip counter between starts (``next_trip``: +1, persist, return)."""

    def next_trip(self) -> int: ...


class MemoryTripStore:
    """Trip counter in this process only (tests, the bench: every TxPort start is a new trip).
    A node that really restarts (a new process) needs :class:`FileTripStore`."""

    def __init__(self, last: int = 0) -> None:
        self.last = last

    def next_trip(self) -> int:
        self.last += 1
        return self.last


class FileTripStore:
    """Trip counter persisted in a small text file (one decimal number), written atomically
    (temporary file, fsync, rename) before the new trip is used. A missing file is trip 0; an
    unreadable one is an error (never silently 0: that would reuse old freshness values)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def next_trip(self) -> int:
        last = 0
        if self.path.exists():
            text = self.path.read_text(encoding="ascii", errors="replace").strip()
            if not text.isdigit():
                raise ValueError(f"SecOC trip counter file {self.path} is corrupt: {text[:20]!r}")
            last = int(text)
        trip = last + 1
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "w", encoding="ascii") as f:
            f.write(f"{trip}\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        return trip


class Authenticator:
    """AES-CMAC with one key (the initialized context is copied per MAC: 3 us instead of 14)."""

    def __init__(self, key: bytes) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"SecOC key must be {KEY_BYTES} bytes, got {len(key)}")
        self._base = cmac.CMAC(algorithms.AES(bytes(key)))

    def mac(self, data_id: int, payload: bytes, fv: int, trip: int = 0) -> bytes:
        """MAC over data ID (2 bytes) || payload || trip (3 bytes) || message counter (4 bytes),
        all big endian (``trip`` and ``fv`` must be in range: the callers check)."""
        c = self._base.copy()
        c.update(data_id.to_bytes(2, "big") + bytes(payload) + trip.to_bytes(3, "big")
                 + fv.to_bytes(4, "big"))
        return c.finalize()[:MAC_BYTES]

    def sync_mac(self, data_id: int, fv: int, trip: int = 0) -> bytes:
        c = self._base.copy()
        c.update(data_id.to_bytes(2, "big") + b"SYNC" + trip.to_bytes(3, "big")
                 + fv.to_bytes(4, "big"))
        return c.finalize()[:MAC_BYTES]


def sync_frame(auth: Authenticator, data_id: int, fv: int, trip: int = 0) -> bytes:
    """The 12 data bytes of ``SBW_SecOcSync``: data ID, message counter, trip counter (little
    endian as the DBC's Intel signals), the MAC."""
    return (data_id.to_bytes(2, "little") + fv.to_bytes(4, "little") + trip.to_bytes(3, "little")
            + auth.sync_mac(data_id, fv, trip))


def parse_sync(data: bytes) -> tuple[int, int, int, bytes]:
    """(data ID, message counter, trip counter, MAC) of a 12-byte sync frame."""
    return (int.from_bytes(data[0:2], "little"), int.from_bytes(data[2:6], "little"),
            int.from_bytes(data[6:9], "little"), bytes(data[9:12]))


class SecOcSender:
    """Freshness (trip counter, message counter) and securing of one transmitted message.

    ``trip`` is the node's trip counter of this start (from its :class:`TripStore`), ``renew``
    the store's ``next_trip``: when the message counter is used up the sender takes a new trip
    (and announces it with a sync before its next frame). When the trips are used up too
    (``renew`` gives more than ``TRIP_MAX``, or there is no ``renew``) the sender is in the named
    state ``FRESHNESS_EXHAUSTED``: :meth:`secure` returns None and nothing more is sent (the
    receivers see the message lost and take their input-lost reactions; a new key is needed)."""

    def __init__(self, auth: Authenticator, data_id: int, trip: int = 0,
                 renew: Callable[[], int] | None = None) -> None:
        self.auth, self.data_id = auth, data_id
        self.renew = renew
        self.exhausted = not 0 <= trip <= TRIP_MAX
        self.trip = trip if not self.exhausted else TRIP_MAX
        self.fv = 0  # last message counter used in this trip
        self.trips_renewed = 0

    @property
    def state(self) -> str:
        return FRESHNESS_EXHAUSTED if self.exhausted else "ok"

    def secure(self, payload: bytes) -> bytes | None:
        if self.exhausted:
            return None
        self.fv += 1
        out = (bytes(payload) + bytes([self.fv & FV_TRUNC_MASK])
               + self.auth.mac(self.data_id, payload, self.fv, self.trip))
        if self.fv >= FV_MAX:  # message counter used up: the next frame is in a new trip
            trip = self.renew() if self.renew is not None else TRIP_MAX + 1
            if trip <= self.trip or trip > TRIP_MAX:
                self.exhausted = True
            else:
                self.trip, self.fv = trip, 0
                self.trips_renewed += 1
        return out

    def sync_due(self) -> bool:
        """A sync goes out before the next frame (the first frame of a trip and every
        ``SYNC_EVERY``-th after it)."""
        return not self.exhausted and self.fv % SYNC_EVERY == 0

    def sync(self) -> bytes:
        return sync_frame(self.auth, self.data_id, self.fv, self.trip)


@dataclass
class SecOcCounts:
    ok: int = 0
    forged: int = 0  # MAC did not verify (after the receiver was synchronized once)
    replayed: int = 0
    malformed: int = 0  # wrong length
    syncs: int = 0
    sync_rejected: int = 0
    new_trips: int = 0  # syncs that moved the receiver to a newer trip (a sender restart)
    exhausted: int = 0  # frames whose freshness would pass the end of the trip: refused
    unsynced: int = 0  # frames refused before any frame or sync of this message verified
    mac_alarms: int = 0  # times ``mac_alarm`` was raised (MAC_FAILURE_LIMIT reached)

    @property
    def failed(self) -> int:
        return (self.forged + self.replayed + self.malformed + self.sync_rejected
                + self.exhausted + self.unsynced)


class SecOcReceiver:
    """Freshness state (trip, last message counter) and verification of one received message.

    Within a trip a frame must be ahead of the last accepted one; a verified sync with a newer
    trip moves the receiver to that trip (the sender restarted), one with an older trip or behind
    in the same trip is refused. MAC failures (forged frames, syncs with a wrong MAC) of the last
    ``MAC_FAILURE_WINDOW`` frames are counted in ``recent_mac_failures``; ``mac_alarm`` is True
    while there are ``MAC_FAILURE_LIMIT`` or more (for the ECU / monitor to read). No input
    makes :meth:`verify` or :meth:`sync` raise."""

    def __init__(self, auth: Authenticator, data_id: int) -> None:
        self.auth, self.data_id = auth, data_id
        self.trip = 0  # trip of the last accepted frame / sync
        self.fv = 0  # last accepted message counter in that trip
        self.counts = SecOcCounts()
        self._window: deque[int] = deque(maxlen=MAC_FAILURE_WINDOW)
        self.recent_mac_failures = 0

    @property
    def mac_alarm(self) -> bool:
        return self.recent_mac_failures >= MAC_FAILURE_LIMIT

    def _note(self, mac_failed: int) -> None:
        w = self._window
        if len(w) == MAC_FAILURE_WINDOW:
            self.recent_mac_failures -= w[0]
        w.append(mac_failed)
        before = self.recent_mac_failures
        self.recent_mac_failures += mac_failed
        if before < MAC_FAILURE_LIMIT <= self.recent_mac_failures:
            self.counts.mac_alarms += 1

    def _mac_failed(self) -> None:
        if self.counts.ok == 0 and self.counts.syncs == 0:
            self.counts.unsynced += 1  # not synchronized yet: a genuine sender in a newer trip
            self._note(0)
        else:
            self.counts.forged += 1
            self._note(1)

    def verify(self, data: bytes) -> bytes | None:
        """The 8-byte payload of a secured frame that verifies, else None (counted)."""
        if len(data) != SECURED_LENGTH:
            self.counts.malformed += 1
            self._note(0)
            return None
        payload, tfv, mac = data[:8], data[8], data[9:]
        fv = (self.fv & ~FV_TRUNC_MASK) | tfv
        if fv <= self.fv:
            fv += FV_TRUNC_MASK + 1
        if fv > FV_MAX:  # past the end of the trip: only a new trip (sync) goes on
            self.counts.exhausted += 1
            self._note(0)
            return None
        if fv - self.fv <= ACCEPTANCE_WINDOW and self.auth.mac(self.data_id, payload, fv,
                                                               self.trip) == mac:
            self.fv = fv
            self.counts.ok += 1
            self._note(0)
            return bytes(payload)
        old = fv - (FV_TRUNC_MASK + 1)  # the same low bits one epoch back: already used?
        if 0 < old <= self.fv and self.auth.mac(self.data_id, payload, old, self.trip) == mac:
            self.counts.replayed += 1
            self._note(0)
        else:
            self._mac_failed()
        return None

    def sync(self, fv: int, mac: bytes, trip: int = 0) -> bool:
        """A sync frame for this message: take its (trip, FV) when it verifies and is not behind
        (a newer trip, or the same trip and an FV not below the receiver's; equal: in sync)."""
        in_range = 0 <= fv <= FV_MAX and 0 <= trip <= TRIP_MAX
        ahead = trip > self.trip or (trip == self.trip and fv >= self.fv)
        if in_range and ahead and self.auth.sync_mac(self.data_id, fv, trip) == mac:
            if trip > self.trip:
                self.counts.new_trips += 1
            self.trip, self.fv = trip, fv
            self.counts.syncs += 1
            self._note(0)
            return True
        self.counts.sync_rejected += 1
        mac_ok = in_range and self.auth.sync_mac(self.data_id, fv, trip) == mac
        self._note(0 if mac_ok else 1)
        return False


@dataclass(frozen=True)
class SecOcConfig:
    """Authentication on: the key and the messages it protects."""

    key: bytes = field(repr=False)
    messages: tuple[str, ...] = AUTHENTICATED
    # the nodes' trip counters (each TxPort takes a new trip when it starts); a node that is a
    # process of its own and restarts needs a FileTripStore, else its trips start again at 1
    trip_store: TripStore = field(default_factory=MemoryTripStore, compare=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES:
            raise ValueError(f"SecOC key must be {KEY_BYTES} bytes, got {len(self.key)}")
