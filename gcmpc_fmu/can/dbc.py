"""The steer-by-wire DBC (``can_dbc/sbw.dbc``): loading, safe encoding and checked decoding.

Physical values in the DBC are in its units (deg, deg/s, m/s, rad/s, m/s^2, N, Nm); conversion to
SI happens in the nodes. :class:`FrameCodec` is the only place a frame is built or read:

* :meth:`FrameCodec.encode` replaces NaN / Inf by a caller-given fallback, clips every signal into
  its declared ``[minimum, maximum]``, sets the message's ``*_Clamped`` flag when it did either,
  encodes with cantools (strict) and applies E2E P01 protection, so nothing out of range or
  non-finite can reach the bus;
* :meth:`FrameCodec.decode` decodes a received payload and reports the signals outside their
  declared range (a frame with a correct CRC can still carry such values: a faulty sender).

Speed: the bit packing is compiled once per message from cantools' own signal definitions
(start bit, length, sign, scale, offset; Intel order, integer signals) into shifts and masks on
one 64-bit integer, with cantools' rounding rule, because the generic cantools encode costs about
20 us per frame and a 20 ms step moves five frames. Messages the compiled packer cannot handle
(Motorola order, float signals) use cantools directly; the tests check both give identical bytes.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from enum import IntEnum
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import cantools
from cantools.database.can import Database, Message

from gcmpc_fmu.can.e2e import protect

DBC_PATH = Path(__file__).resolve().parents[2] / "can_dbc" / "sbw.dbc"

# Message names (one constant each so a typo is an import error, not a KeyError at run time).
MSG_CMD = "SBW_RoadWheelCmd"
MSG_HANDWHEEL = "SBW_Handwheel"
MSG_MOTION = "SBW_VehicleMotion"
MSG_FEEDBACK = "SBW_RackFeedback"
MSG_STATUS = "SBW_EcuStatus"
MSG_DIAG = "SBW_EcuDiag"
FRAME_LENGTH = 8
_NO_FALLBACK: dict[str, float] = {}


@lru_cache(maxsize=4)
def load_dbc(path: str | Path = DBC_PATH) -> Database:
    """Load the DBC with cantools in strict mode (overlapping / overflowing signals are errors)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"DBC file not found: {p}")
    db = cantools.database.load_file(str(p), strict=True)
    if not isinstance(db, Database):
        raise TypeError(f"{p} is not a CAN database")
    return db


def data_id_of(message: Message) -> int:
    """The E2E data ID of a message (its ``E2EDataID`` attribute)."""
    try:
        return int(message.dbc.attributes["E2EDataID"].value)
    except (AttributeError, KeyError):
        raise ValueError(f"message {message.name} has no E2EDataID attribute") from None


def choices_enum(enum_name: str, message: str, signal: str,
                 db: Database | None = None) -> type[IntEnum]:
    """An IntEnum built from a signal's DBC value table (``VAL_``): the DBC is the single source
    of the vocabulary. Member names are the DBC names in upper snake case
    (``FollowCommand`` -> ``FOLLOW_COMMAND``)."""
    sig = (db or load_dbc()).get_message_by_name(message).get_signal_by_name(signal)
    if not sig.choices:
        raise ValueError(f"{message}.{signal} has no value table in the DBC")
    members = {
        re.sub(r"(?<=[a-z0-9])(?=[A-Z])", "_", str(name)).upper(): int(value)
        for value, name in sorted(sig.choices.items())
    }
    return IntEnum(enum_name, members)  # type: ignore[return-value]


class Decoded(NamedTuple):
    """A decoded frame: physical signal values and the names of signals outside their range."""

    name: str
    signals: dict[str, float]
    out_of_range: tuple[str, ...]


class FrameCodec:
    """Encode / decode one DBC message with E2E P01, keeping the transmit counter."""

    def __init__(self, name: str, db: Database | None = None) -> None:
        self.db = db or load_dbc()
        try:
            self.message: Message = self.db.get_message_by_name(name)
        except KeyError:
            raise ValueError(f"message {name!r} is not in the DBC") from None
        if self.message.length != FRAME_LENGTH:
            raise ValueError(f"{name}: only 8-byte classic CAN frames are supported")
        self.name = name
        self.frame_id: int = self.message.frame_id
        self.data_id = data_id_of(self.message)
        prefix = self.message.signals[0].name.split("_", 1)[0]
        self._crc = f"{prefix}_CRC"
        self._counter = f"{prefix}_Counter"
        self._clamped = f"{prefix}_Clamped"
        self._has_clamped = any(s.name == self._clamped for s in self.message.signals)
        self._tx_counter = 0
        self._limits = {
            s.name: (float(s.minimum), float(s.maximum)) for s in self.message.signals
        }
        self._fast = all(
            s.byte_order == "little_endian" and not s.is_float for s in self.message.signals
        )
        self._names = frozenset(self._limits)
        # (name, lo, hi) of the value signals (E2E fields are set by ``encode``)
        self._value_limits = [(n, lo, hi) for n, (lo, hi) in self._limits.items()
                              if n not in (self._crc, self._counter)]
        # (name, start, length, signed, scale, offset, mask)
        self._layout = [
            (s.name, s.start, s.length, s.is_signed, float(s.scale), float(s.offset),
             (1 << s.length) - 1)
            for s in self.message.signals
        ]
        self._pack_layout = [(n, st, sc == 1.0 and off == 0.0, sc, off, mask)
                             for n, st, _ln, _sg, sc, off, mask in self._layout]
        self._unpack_layout = [
            (*lay, self._limits[lay[0]][0] - 1e-9, self._limits[lay[0]][1] + 1e-9)
            for lay in self._layout
        ]
        self._encode: Callable[[dict[str, float], dict[str, float]],
                               tuple[bytearray, list[str]]] | None = None
        if self._fast:
            self._unpack = self._compile_unpack()  # type: ignore[method-assign]
            self._pack = self._compile_pack()  # type: ignore[method-assign]
            self._encode = self._compile_encode()

    @property
    def clamped_signal(self) -> str | None:
        return self._clamped if self._has_clamped else None

    def sanitize(
        self, values: dict[str, float], fallback: dict[str, float] | None = None
    ) -> tuple[dict[str, float], list[str]]:
        """Complete, de-NaN and clip ``values``; return them and the names that were changed.

        Missing signals take their fallback (or 0 clipped into range); NaN / Inf take the
        fallback; everything is clipped into the declared range. E2E fields are left to
        :meth:`encode`.
        """
        if not values.keys() <= self._names:
            unknown = set(values) - self._names
            raise ValueError(f"{self.name}: unknown signal(s) {sorted(unknown)}")
        fb = fallback or {}
        out: dict[str, float] = {self._crc: 0, self._counter: 0}
        changed: list[str] = []
        isfinite = math.isfinite
        for name, lo, hi in self._value_limits:
            v = values.get(name)
            given = v is not None
            if not given:
                v = fb.get(name, 0.0)
            v = float(v)  # type: ignore[arg-type]
            if not isfinite(v):
                v = float(fb.get(name, 0.0))
                if not isfinite(v):
                    v = 0.0
                changed.append(name)
            if v < lo or v > hi:
                v = lo if v < lo else hi
                if given:
                    changed.append(name)
            out[name] = v
        if self._has_clamped and changed:
            out[self._clamped] = 1
        return out, changed

    def encode(
        self, values: dict[str, float], fallback: dict[str, float] | None = None
    ) -> tuple[bytes, list[str]]:
        """Sanitize, encode, protect (next counter); return the 8 bytes and the clamped names."""
        if self._encode is not None:  # sanitize + pack in one compiled function
            if not values.keys() <= self._names:
                self.sanitize(values)  # raises: unknown signal(s)
            data, changed = self._encode(values, fallback or _NO_FALLBACK)
        else:
            clean, changed = self.sanitize(values, fallback)
            data = bytearray(self.message.encode(clean, strict=True))
        protect(data, self.data_id, self._tx_counter)
        self._tx_counter = (self._tx_counter + 1) % 15
        return bytes(data), changed

    def decode(self, data: bytes | bytearray) -> Decoded:
        """Decode 8 bytes (no E2E check here) and list the signals outside their range."""
        if len(data) != FRAME_LENGTH:
            raise ValueError(f"{self.name}: expected {FRAME_LENGTH} bytes, got {len(data)}")
        if self._fast:
            return self._unpack(bytes(data))
        sig = self.message.decode(bytes(data), decode_choices=False, scaling=True)
        values = {k: float(v) for k, v in sig.items()}  # type: ignore[arg-type]
        bad = tuple(
            k
            for k, v in values.items()
            if not (self._limits[k][0] - 1e-9 <= v <= self._limits[k][1] + 1e-9)
        )
        return Decoded(self.name, values, bad)

    def _pack(self, values: dict[str, float]) -> bytearray:
        """Intel-order integer packing with cantools' scaling and rounding (values in range)."""
        word = 0
        for name, start, unit, scale, offset, mask in self._pack_layout:
            v = values[name]
            if unit:  # scale 1, offset 0: flags, counters, integer signals
                raw = round(v)
            else:
                v -= offset
                q, r = divmod(v, scale)
                raw = round(q if r == 0 else v / scale)
            word |= (raw & mask) << start
        return bytearray(word.to_bytes(FRAME_LENGTH, "little"))

    def _compile_pack(self) -> Callable[[dict[str, float]], bytearray]:
        """The loop of :meth:`_pack` unrolled for this message (the same arithmetic)."""
        lines = ["def pack(values):", "    w = 0"]
        for name, start, unit, scale, offset, mask in self._pack_layout:
            lines.append(f"    v = values[{name!r}]")
            if unit:
                lines.append(f"    w |= (round(v) & {mask}) << {start}")
            else:
                lines.append(f"    v -= {offset!r}")
                lines.append(f"    q, r = divmod(v, {scale!r})")
                lines.append(f"    raw = round(q if r == 0 else v / {scale!r})")
                lines.append(f"    w |= (raw & {mask}) << {start}")
        lines.append(f"    return bytearray(w.to_bytes({FRAME_LENGTH}, 'little'))")
        scope: dict[str, object] = {}
        exec("\n".join(lines), scope)  # only numbers and repr()-quoted names of the DBC
        return scope["pack"]  # type: ignore[return-value]

    def _compile_encode(self) -> Callable[[dict[str, float], dict[str, float]],
                                          tuple[bytearray, list[str]]]:
        """:meth:`sanitize` followed by :meth:`_pack`, unrolled for this message into one
        function (the same rules and arithmetic, no intermediate dict): ``(values, fallback)``
        -> (the 8 bytes before E2E protection, the names changed)."""
        lines = ["def encode(values, fb):", "    changed = []"]
        value_names = {n for n, _, _ in self._value_limits}
        for i, (name, lo, hi) in enumerate(self._value_limits):
            lines += [
                f"    v = values.get({name!r})",
                "    given = v is not None",
                "    if not given:",
                f"        v = fb.get({name!r}, 0.0)",
                "    v = float(v)",
                "    if not -_INF < v < _INF:  # NaN or +-inf",
                f"        v = float(fb.get({name!r}, 0.0))",
                "        if not -_INF < v < _INF:",
                "            v = 0.0",
                f"        changed.append({name!r})",
                f"    if v < {lo!r} or v > {hi!r}:",
                f"        v = {lo!r} if v < {lo!r} else {hi!r}",
                "        if given:",
                f"            changed.append({name!r})",
                f"    s{i} = v",
            ]
        index = {n: i for i, (n, _, _) in enumerate(self._value_limits)}
        if self._has_clamped:
            lines += ["    if changed:", f"        s{index[self._clamped]} = 1"]
        lines.append("    w = 0")
        for name, start, unit, scale, offset, mask in self._pack_layout:
            if name not in value_names:  # CRC and counter: 0 here, set by protect
                continue
            v = f"s{index[name]}"
            if unit:
                lines.append(f"    w |= (round({v}) & {mask}) << {start}")
            else:
                lines.append(f"    v = {v} - {offset!r}")
                lines.append(f"    q, r = divmod(v, {scale!r})")
                lines.append(f"    raw = round(q if r == 0 else v / {scale!r})")
                lines.append(f"    w |= (raw & {mask}) << {start}")
        lines.append(f"    return bytearray(w.to_bytes({FRAME_LENGTH}, 'little')), changed")
        scope: dict[str, object] = {"_INF": math.inf}
        exec("\n".join(lines), scope)  # only numbers and repr()-quoted names of the DBC
        return scope["encode"]  # type: ignore[return-value]

    def _compile_unpack(self) -> Callable[[bytes], Decoded]:
        """The loop of :meth:`_unpack` unrolled for this message into one function (the same
        arithmetic, literal shifts, masks, scales and limits: a third of the loop's cost)."""
        lines = ["def unpack(data):", "    w = _from(data, 'little')", "    bad = []"]
        names = []
        checks = 0
        for i, (name, start, length, signed, scale, offset, mask, lo, hi) in enumerate(
                self._unpack_layout):
            if signed:
                lines.append(f"    r = (w >> {start}) & {mask}")
                lines.append(f"    if r >> {length - 1}: r -= {1 << length}")
                lines.append(f"    v{i} = r * {scale!r} + {offset!r}")
            else:
                lines.append(f"    v{i} = ((w >> {start}) & {mask}) * {scale!r} + {offset!r}")
            raw_lo, raw_hi = (-(1 << (length - 1)), (1 << (length - 1)) - 1) if signed \
                else (0, mask)
            ends = (raw_lo * scale + offset, raw_hi * scale + offset)
            if min(ends) < lo or max(ends) > hi:  # else no raw value can leave the range
                lines.append(f"    if v{i} < {lo!r} or v{i} > {hi!r}: bad.append({name!r})")
                checks += 1
            names.append(f"{name!r}: v{i}")
        bad = "tuple(bad)" if checks else "()"
        if not checks:
            lines.remove("    bad = []")
        lines.append(f"    return _Decoded(_name, {{{', '.join(names)}}}, {bad})")
        scope: dict[str, object] = {"_from": int.from_bytes, "_Decoded": Decoded,
                                    "_name": self.name}
        exec("\n".join(lines), scope)  # only numbers and repr()-quoted names of the DBC
        return scope["unpack"]  # type: ignore[return-value]

    def _unpack(self, data: bytes) -> Decoded:
        word = int.from_bytes(data, "little")
        out: dict[str, float] = {}
        bad: list[str] = []
        for name, start, length, signed, scale, offset, mask, lo, hi in self._unpack_layout:
            raw = (word >> start) & mask
            if signed and raw >> (length - 1):
                raw -= 1 << length
            v = raw * scale + offset
            out[name] = v
            if v < lo or v > hi:
                bad.append(name)
        return Decoded(self.name, out, tuple(bad))
