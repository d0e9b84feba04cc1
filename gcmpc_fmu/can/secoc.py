"""SecOC-style authentication of the safety-relevant frames: truncated AES-CMAC plus freshness.

Authenticated messages (``AUTHENTICATED``: the road-wheel command, the handwheel and the vehicle
motion) travel as CAN FD frames of 12 bytes on their own identifier (the DBC's ``...Sec``
message, ``SecOCPlainMessage`` names the plain one): bytes 0..7 are the E2E-protected payload of
the plain message, byte 8 the 8 low bits of the freshness value, bytes 9..11 the 24 most
significant bits of

    MAC = AES-CMAC(key, data ID (2 bytes, big endian) || payload (8 bytes) || FV (4 bytes))

with the plain message's ``E2EDataID`` and ``FV`` a 32-bit counter per message, +1 per frame
(:class:`SecOcSender`). The receiver (:class:`SecOcReceiver`) rebuilds the full FV from the
truncated one as the smallest value above the last accepted FV with those low bits, accepts the
frame when it is at most ``ACCEPTANCE_WINDOW`` ahead and the MAC verifies, and only then moves
its FV forward: a replayed frame (an older FV) or a forged one (no key) fails, and is counted
(as ``replayed`` when its MAC verifies under an FV already used, else ``forged``).

Synchronization (as SecOC's freshness management): every ``SYNC_EVERY`` frames each sender also
sends ``SBW_SecOcSync`` with its message's data ID, the full 32-bit FV and a MAC over
``data ID || "SYNC" || FV``; a receiver that lost track (more than the window lost) takes the
FV of a verified sync frame that is ahead of its own, never one behind (a replayed sync fails).

The 16-byte key comes from a file (16 raw bytes, or 32 hex digits) or an environment variable
(32 hex digits) named on the command line (:func:`load_key`); tests use a test key. Classic CAN
without authentication stays selectable (no key: 8-byte frames on the plain identifiers).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

KEY_BYTES = 16
MAC_BYTES = 3  # 24-bit truncated MAC
FV_BITS = 32
FV_TRUNC_MASK = 0xFF  # 8 freshness bits in the frame
SECURED_LENGTH = 12  # 8 payload + 1 freshness + 3 MAC bytes: a CAN FD length
ACCEPTANCE_WINDOW = 64  # FVs a frame may be ahead of the last accepted one
SYNC_EVERY = 50  # frames between two sync frames of one message (1 s at 20 ms)
MSG_SYNC = "SBW_SecOcSync"
AUTHENTICATED = ("SBW_RoadWheelCmd", "SBW_Handwheel", "SBW_VehicleMotion")
SECURED_SUFFIX = "Sec"


def load_key(path: str | Path | None = None, env: str | None = None) -> bytes:
    """The 16-byte AES key from ``path`` (raw or hex) or the environment variable ``env`` (hex)."""
    if (path is None) == (env is None):
        raise ValueError("give exactly one of a key file or a key environment variable")
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise ValueError(f"SecOC key file not found: {p}")
        raw = p.read_bytes()
        if len(raw) == KEY_BYTES:
            return raw
        text = raw.decode("ascii", errors="replace")
        where = str(p)
    else:
        assert env is not None
        if env not in os.environ:
            raise ValueError(f"SecOC key environment variable {env!r} is not set")
        text, where = os.environ[env], f"${env}"
    hexd = re.sub(r"\s+", "", text)
    if not re.fullmatch(r"[0-9a-fA-F]{32}", hexd):
        raise ValueError(f"SecOC key in {where} must be 16 raw bytes or 32 hex digits")
    return bytes.fromhex(hexd)


class Authenticator:
    """AES-CMAC with one key (the initialized context is copied per MAC: 3 us instead of 14)."""

    def __init__(self, key: bytes) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"SecOC key must be {KEY_BYTES} bytes, got {len(key)}")
        self._base = cmac.CMAC(algorithms.AES(bytes(key)))

    def mac(self, data_id: int, payload: bytes, fv: int) -> bytes:
        c = self._base.copy()
        c.update(data_id.to_bytes(2, "big") + bytes(payload) + fv.to_bytes(4, "big"))
        return c.finalize()[:MAC_BYTES]

    def sync_mac(self, data_id: int, fv: int) -> bytes:
        c = self._base.copy()
        c.update(data_id.to_bytes(2, "big") + b"SYNC" + fv.to_bytes(4, "big"))
        return c.finalize()[:MAC_BYTES]


def sync_frame(auth: Authenticator, data_id: int, fv: int) -> bytes:
    """The 12 data bytes of ``SBW_SecOcSync``: data ID, FV (little endian as the DBC's Intel
    signals), 3 reserved bytes, the MAC."""
    return (data_id.to_bytes(2, "little") + fv.to_bytes(4, "little") + bytes(3)
            + auth.sync_mac(data_id, fv))


class SecOcSender:
    """Freshness counter and securing of one transmitted message."""

    def __init__(self, auth: Authenticator, data_id: int) -> None:
        self.auth, self.data_id = auth, data_id
        self.fv = 0  # last FV used

    def secure(self, payload: bytes) -> bytes:
        self.fv = (self.fv + 1) % (1 << FV_BITS)
        return (bytes(payload) + bytes([self.fv & FV_TRUNC_MASK])
                + self.auth.mac(self.data_id, payload, self.fv))

    def sync_due(self) -> bool:
        return self.fv % SYNC_EVERY == 1

    def sync(self) -> bytes:
        return sync_frame(self.auth, self.data_id, self.fv)


@dataclass
class SecOcCounts:
    ok: int = 0
    forged: int = 0
    replayed: int = 0
    malformed: int = 0  # wrong length
    syncs: int = 0
    sync_rejected: int = 0

    @property
    def failed(self) -> int:
        return self.forged + self.replayed + self.malformed + self.sync_rejected


class SecOcReceiver:
    """Freshness state and verification of one received message."""

    def __init__(self, auth: Authenticator, data_id: int) -> None:
        self.auth, self.data_id = auth, data_id
        self.fv = 0  # last accepted FV
        self.counts = SecOcCounts()

    def verify(self, data: bytes) -> bytes | None:
        """The 8-byte payload of a secured frame that verifies, else None (counted)."""
        if len(data) != SECURED_LENGTH:
            self.counts.malformed += 1
            return None
        payload, tfv, mac = data[:8], data[8], data[9:]
        fv = (self.fv & ~FV_TRUNC_MASK) | tfv
        if fv <= self.fv:
            fv += FV_TRUNC_MASK + 1
        if fv - self.fv <= ACCEPTANCE_WINDOW and self.auth.mac(self.data_id, payload, fv) == mac:
            self.fv = fv
            self.counts.ok += 1
            return bytes(payload)
        old = fv - (FV_TRUNC_MASK + 1)  # the same low bits one epoch back: already used?
        if 0 < old <= self.fv and self.auth.mac(self.data_id, payload, old) == mac:
            self.counts.replayed += 1
        else:
            self.counts.forged += 1
        return None

    def sync(self, fv: int, mac: bytes) -> bool:
        """A sync frame for this message: take its FV when it verifies and is not behind (equal:
        the receiver is in sync)."""
        if fv >= self.fv and self.auth.sync_mac(self.data_id, fv) == mac:
            self.fv = fv
            self.counts.syncs += 1
            return True
        self.counts.sync_rejected += 1
        return False


@dataclass(frozen=True)
class SecOcConfig:
    """Authentication on: the key and the messages it protects."""

    key: bytes = field(repr=False)
    messages: tuple[str, ...] = AUTHENTICATED

    def __post_init__(self) -> None:
        if len(self.key) != KEY_BYTES:
            raise ValueError(f"SecOC key must be {KEY_BYTES} bytes, got {len(self.key)}")
