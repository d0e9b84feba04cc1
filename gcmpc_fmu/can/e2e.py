"""AUTOSAR E2E profile 1 protection and the per-message receive state machine.

Layout (E2E_P01, data-ID mode BOTH): byte 0 is the CRC, the low nibble of byte 1 the alive counter
(0..14; 15 is not a valid P01 counter). The CRC is CRC-8 SAE J1850 (polynomial 0x1D) over the data
ID's low byte, its high byte and bytes 1..7 of the frame, computed by the maintained
``autosar-e2e`` package (``e2e.p01``); the data ID itself is never transmitted, so a frame received
under the wrong identifier (masquerade) fails the CRC.

Receive side, per message, :class:`E2EReceiver`:

* :meth:`E2EReceiver.check` classifies each received frame (:class:`E2EStatus`): wrong CRC (or
  counter 15), the first frame after no data / a timeout (``INITIAL``), ``OK`` (counter + 1),
  ``OK_SOME_LOST`` (counter + 2 .. + ``max_delta_counter``), ``REPEATED`` (same counter: a frozen
  sender) and ``WRONG_SEQUENCE`` (a jump above ``max_delta_counter``; the receiver resynchronizes
  on that counter).
* the state (:class:`RxState`) is ``NODATA`` until the first CRC-correct frame, ``INIT`` while the
  run of consecutive accepted frames is shorter than ``min_ok_init``, ``VALID`` once it is long
  enough, ``INVALID`` after any error (wrong CRC, repeated, wrong sequence, a plausibility failure
  reported through :meth:`E2EReceiver.reject`, or a timeout); from ``INVALID`` it needs
  ``min_ok_recover`` consecutive accepted frames to be ``VALID`` again.
* :meth:`E2EReceiver.end_cycle` is called once per receiver cycle; after more than
  ``timeout_cycles`` cycles without an accepted frame the message times out: state ``INVALID``,
  the counter reference is forgotten (the next frame is ``INITIAL``).

This is a simplification of AUTOSAR's E2E_P01Check plus E2E_SM (no sliding error window: one
error invalidates), documented in ``docs/can.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, IntEnum

from e2e.p01 import E2E_P01_DATAID_BOTH, e2e_p01_check, e2e_p01_protect

COUNTER_MODULO = 15  # P01 counter runs 0..14


class E2EStatus(Enum):
    """Classification of one received frame."""

    INITIAL = "initial"
    OK = "ok"
    OK_SOME_LOST = "ok_some_lost"
    REPEATED = "repeated"
    WRONG_SEQUENCE = "wrong_sequence"
    WRONG_CRC = "wrong_crc"

    @property
    def accepted(self) -> bool:
        return self in (E2EStatus.INITIAL, E2EStatus.OK, E2EStatus.OK_SOME_LOST)


class RxState(IntEnum):
    """Receive state of one message (values as in the DBC value table ``RxState``)."""

    NODATA = 0
    INIT = 1
    VALID = 2
    INVALID = 3


def protect(data: bytearray, data_id: int, counter: int) -> None:
    """Write ``counter`` (0..14) into the low nibble of byte 1 and the P01 CRC into byte 0."""
    if not 0 <= counter < COUNTER_MODULO:
        raise ValueError(f"E2E P01 counter must be 0..14, got {counter}")
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"E2E data ID must be a 16-bit unsigned integer, got {data_id}")
    if len(data) < 2:
        raise ValueError(f"E2E P01 needs at least 2 bytes, got {len(data)}")
    data[1] = (data[1] & 0xF0) | counter
    e2e_p01_protect(data, data_id, data_id_mode=E2E_P01_DATAID_BOTH, increment_counter=False)


def crc_ok(data: bytes | bytearray, data_id: int) -> bool:
    """True when byte 0 is the P01 CRC of the frame under ``data_id`` and the counter is valid."""
    if len(data) < 2 or (data[1] & 0x0F) == 0x0F:
        return False
    return bool(e2e_p01_check(bytearray(data), data_id, data_id_mode=E2E_P01_DATAID_BOTH))


def counter_of(data: bytes | bytearray) -> int:
    return data[1] & 0x0F


@dataclass(frozen=True)
class E2EConfig:
    """Receiver parameters: counter tolerance, state-machine thresholds, timeout in cycles."""

    max_delta_counter: int = 2
    min_ok_init: int = 1
    min_ok_recover: int = 2
    timeout_cycles: int = 3

    def __post_init__(self) -> None:
        if not 1 <= self.max_delta_counter < COUNTER_MODULO:
            raise ValueError(f"max_delta_counter must be 1..14, got {self.max_delta_counter}")
        if self.min_ok_init < 1 or self.min_ok_recover < 1:
            raise ValueError("min_ok_init and min_ok_recover must be >= 1")
        if self.timeout_cycles < 1:
            raise ValueError(f"timeout_cycles must be >= 1, got {self.timeout_cycles}")


@dataclass
class RxCounters:
    """Error counters of one message (unbounded here; saturated when put on the bus)."""

    wrong_crc: int = 0
    repeated: int = 0
    wrong_sequence: int = 0
    rejected: int = 0  # plausibility failures reported by the application
    timeouts: int = 0
    lost: int = 0  # frames skipped by counter jumps that were still accepted

    @property
    def errors(self) -> int:
        return self.wrong_crc + self.repeated + self.wrong_sequence + self.rejected + self.timeouts


class E2EReceiver:
    """E2E P01 check and receive state machine of one message (see the module docstring)."""

    def __init__(self, data_id: int, config: E2EConfig | None = None) -> None:
        self.data_id = data_id
        self.config = config or E2EConfig()
        self.state = RxState.NODATA
        self.counters = RxCounters()
        self._last_counter: int | None = None
        self._streak = 0
        self._had_error = False
        self._cycles_since_ok = 0
        self._accepted_this_cycle = False

    def check(self, data: bytes | bytearray) -> E2EStatus:
        """Classify one frame and update the state; the caller uses its data only if accepted."""
        if not crc_ok(data, self.data_id):
            self.counters.wrong_crc += 1
            self._error()
            return E2EStatus.WRONG_CRC
        c = counter_of(data)
        if self._last_counter is None:
            status = E2EStatus.INITIAL
        else:
            delta = (c - self._last_counter) % COUNTER_MODULO
            if delta == 0:
                self.counters.repeated += 1
                self._error()
                return E2EStatus.REPEATED
            if delta > self.config.max_delta_counter:
                self.counters.wrong_sequence += 1
                self._last_counter = c  # resynchronize on the new sequence
                self._error()
                return E2EStatus.WRONG_SEQUENCE
            status = E2EStatus.OK if delta == 1 else E2EStatus.OK_SOME_LOST
            self.counters.lost += delta - 1
        self._last_counter = c
        self._streak += 1
        self._cycles_since_ok = 0
        self._accepted_this_cycle = True
        needed = self.config.min_ok_recover if self._had_error else self.config.min_ok_init
        if self._streak >= needed:
            self.state = RxState.VALID
        elif self.state == RxState.NODATA:
            self.state = RxState.INIT
        return status

    def reject(self) -> None:
        """The application found an accepted frame implausible (e.g. a signal out of range)."""
        self.counters.rejected += 1
        self._error()

    def end_cycle(self) -> None:
        """Advance the timeout supervision by one receiver cycle."""
        if not self._accepted_this_cycle and self.state != RxState.NODATA:
            self._cycles_since_ok += 1
            if self._cycles_since_ok > self.config.timeout_cycles and (
                self.state != RxState.INVALID or self._last_counter is not None
            ):
                self.counters.timeouts += 1
                self._last_counter = None
                self._error()
        self._accepted_this_cycle = False

    @property
    def valid(self) -> bool:
        return self.state == RxState.VALID

    def _error(self) -> None:
        self._streak = 0
        if self.state != RxState.NODATA:
            self.state = RxState.INVALID
            self._had_error = True
