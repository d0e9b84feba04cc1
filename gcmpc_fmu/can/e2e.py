"""AUTOSAR E2E profile 1: protection, the P01 check and the E2E state machine (E2E_SM).

Layout (E2E_P01, data-ID mode BOTH): byte 0 is the CRC, the low nibble of byte 1 the alive counter
(0..14; 15 is not a valid P01 counter). The CRC is CRC-8 SAE J1850 (polynomial 0x1D) over the data
ID's low byte, its high byte and bytes 1..7 of the frame, computed by the maintained
``autosar-e2e`` package (``e2e.p01``); the data ID itself is never transmitted, so a frame received
under the wrong identifier (masquerade) fails the CRC.

Receive side, per message, three layers as the AUTOSAR E2E library defines them:

* :class:`P01Check` is ``E2E_P01Check``: called once per received frame and once for every
  receive cycle that brought no frame (``NONEWDATA``). At *every* call the tolerated counter jump
  ``MaxDeltaCounter`` grows by one (up to 14), so each cycle without data widens the tolerance;
  a correct frame resets it to ``MaxDeltaCounterInit``. Statuses: ``WRONGCRC`` (or counter 15,
  AUTOSAR's input error), ``INITIAL`` (first correct frame), ``OK`` (+1), ``OKSOMELOST``
  (+2 .. +MaxDeltaCounter), ``REPEATED`` (+0), ``WRONGSEQUENCE`` (a larger jump; the counter
  reference is taken over when ``SyncCounterInit`` > 0), ``SYNC`` (a correct frame after more
  than ``MaxNoNewOrRepeatedData`` cycles without new data, and the ``SyncCounterInit`` frames
  after such a frame or after a wrong sequence).
* :func:`map_status` is ``E2E_P01MapStatusToSM`` with the legacy (pre-R4.2) profile behaviour:
  OK / OKSOMELOST / INITIAL -> ``OK``, WRONGCRC -> ``ERROR``, REPEATED -> ``REPEATED``,
  NONEWDATA -> ``NONEWDATA``, WRONGSEQUENCE / SYNC -> ``WRONGSEQUENCE``.
* :class:`StateMachine` is ``E2E_SMCheck``: the last ``WindowSize`` profile statuses; ``OkCount``
  and ``ErrorCount`` are the numbers of ``OK`` and ``ERROR`` in the window (REPEATED,
  WRONGSEQUENCE and NONEWDATA count as neither). NODATA -> INIT on the first status that is not
  ERROR / NONEWDATA; INIT -> VALID when ErrorCount <= MaxErrorStateInit and OkCount >=
  MinOkStateInit, -> INVALID when ErrorCount > MaxErrorStateInit; VALID stays VALID while
  ErrorCount <= MaxErrorStateValid and OkCount >= MinOkStateValid, else INVALID; INVALID -> VALID
  when ErrorCount <= MaxErrorStateInvalid and OkCount >= MinOkStateInvalid.

:class:`E2EReceiver` chains the three for one message and keeps the counters. A frame is *usable*
by the application when its profile status is ``OK`` and the state machine is ``VALID`` after it.
A correct frame whose content is implausible (a signal outside its declared range: a faulty
sender) enters the window as ``ERROR`` (the application's verdict replaces the profile's).

The parameters of each message are DBC attributes (``E2EMaxDeltaCounterInit``, ...,
``E2EMaxErrorStateInvalid``), read by :meth:`E2EConfig.from_message`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, fields
from enum import Enum, IntEnum
from typing import Any

from e2e.p01 import E2E_P01_DATAID_BOTH, e2e_p01_check, e2e_p01_protect

COUNTER_MODULO = 15  # P01 counter runs 0..14
COUNTER_MAX = 14

# The P01 calls per frame without keyword arguments (a keyword triples the call's cost): the
# library's defaults are data-ID mode BOTH and, for protect, the counter incremented (mod 15)
# before the CRC. Checked once here: a frame protected with the mode spelled out passes the
# default check, and the default protect of the predecessor gives the same bytes.
_check = e2e_p01_check
_protect = e2e_p01_protect
_a = bytearray(b"\x00\x07\x11\x22\x33\x44\x55\x66")
_b = bytearray(b"\x00\x06\x11\x22\x33\x44\x55\x66")
e2e_p01_protect(_a, 0x1A5C, data_id_mode=E2E_P01_DATAID_BOTH, increment_counter=False)
_protect(_b, 0x1A5C)
if not (_a == _b and _check(bytearray(_a), 0x1A5C)):
    raise ImportError("autosar-e2e's P01 defaults changed (data-ID mode BOTH, counter increment)")
del _a, _b


class E2EStatus(Enum):
    """``E2E_P01CheckStatusType``: the result of one call of the P01 check."""

    OK = "ok"
    NONEWDATA = "no_new_data"
    WRONGCRC = "wrong_crc"
    SYNC = "sync"
    INITIAL = "initial"
    REPEATED = "repeated"
    OKSOMELOST = "ok_some_lost"
    WRONGSEQUENCE = "wrong_sequence"

    __hash__ = object.__hash__  # members are singletons: identity hash (Enum's is slow)


class ProfileStatus(Enum):
    """``E2E_PCheckStatusType``: the profile-independent status the state machine counts."""

    OK = "ok"
    REPEATED = "repeated"
    WRONGSEQUENCE = "wrong_sequence"
    ERROR = "error"
    NONEWDATA = "no_new_data"

    __hash__ = object.__hash__


class RxState(IntEnum):
    """``E2E_SMStateType`` (values as in the DBC value table ``RxState``)."""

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
    # the library's defaults (data-ID mode BOTH, counter incremented mod 15 before the CRC):
    # the counter's predecessor goes in, ``counter`` comes out; a call without keyword
    # arguments costs a third of one with them (tests/test_can_e2e.py checks the equality)
    data[1] = (data[1] & 0xF0) | (counter - 1) % COUNTER_MODULO
    _protect(data, data_id)


def crc_ok(data: bytes | bytearray, data_id: int) -> bool:
    """True when byte 0 is the P01 CRC of the frame under ``data_id`` and the counter is valid."""
    if len(data) < 2 or (data[1] & 0x0F) == 0x0F:
        return False
    return bool(_check(bytearray(data), data_id))


def counter_of(data: bytes | bytearray) -> int:
    return data[1] & 0x0F


# DBC attribute name of each E2EConfig field
DBC_ATTRIBUTES = {
    "max_delta_counter_init": "E2EMaxDeltaCounterInit",
    "max_no_new_or_repeated_data": "E2EMaxNoNewOrRepeatedData",
    "sync_counter_init": "E2ESyncCounterInit",
    "window_size": "E2EWindowSize",
    "min_ok_state_init": "E2EMinOkStateInit",
    "max_error_state_init": "E2EMaxErrorStateInit",
    "min_ok_state_valid": "E2EMinOkStateValid",
    "max_error_state_valid": "E2EMaxErrorStateValid",
    "min_ok_state_invalid": "E2EMinOkStateInvalid",
    "max_error_state_invalid": "E2EMaxErrorStateInvalid",
}


@dataclass(frozen=True)
class E2EConfig:
    """``E2E_P01ConfigType`` counter parameters and ``E2E_SMConfigType`` (AUTOSAR names)."""

    max_delta_counter_init: int = 1
    max_no_new_or_repeated_data: int = 4
    sync_counter_init: int = 1
    window_size: int = 10
    min_ok_state_init: int = 2
    max_error_state_init: int = 1
    min_ok_state_valid: int = 2
    max_error_state_valid: int = 2
    min_ok_state_invalid: int = 5
    max_error_state_invalid: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise ValueError(f"{f.name} must be a non-negative integer, got {v!r}")
        if not 1 <= self.max_delta_counter_init <= COUNTER_MAX:
            raise ValueError(
                f"max_delta_counter_init must be 1..14, got {self.max_delta_counter_init}")
        if self.max_no_new_or_repeated_data > COUNTER_MAX or self.sync_counter_init > COUNTER_MAX:
            raise ValueError("max_no_new_or_repeated_data and sync_counter_init must be <= 14")
        if self.window_size < 1:
            raise ValueError(f"window_size must be >= 1, got {self.window_size}")
        for name in ("init", "valid", "invalid"):
            lo = getattr(self, f"min_ok_state_{name}")
            hi = getattr(self, f"max_error_state_{name}")
            if not 1 <= lo <= self.window_size or hi >= self.window_size:
                raise ValueError(
                    f"min_ok_state_{name} must be 1..window_size and max_error_state_{name} "
                    f"< window_size, got {lo}, {hi} (window {self.window_size})")

    @classmethod
    def from_message(cls, message: Any, db: Any = None) -> E2EConfig:
        """From a cantools message's DBC attributes; an attribute the message does not set takes
        the network's ``BA_DEF_DEF_`` default (``db``), else the dataclass default."""
        attrs = message.dbc.attributes if message.dbc is not None else {}
        defs = db.dbc.attribute_definitions if db is not None and db.dbc is not None else {}
        kw: dict[str, int] = {}
        for field_name, attr in DBC_ATTRIBUTES.items():
            if attr in attrs:
                kw[field_name] = int(attrs[attr].value)
            elif attr in defs and defs[attr].default_value is not None:
                kw[field_name] = int(defs[attr].default_value)
        return cls(**kw)


# enum members as module constants: an attribute lookup on an Enum class is slow
(_E_OK, _E_NONEWDATA, _E_WRONGCRC, _E_SYNC, _E_INITIAL, _E_REPEATED, _E_OKSOMELOST,
 _E_WRONGSEQUENCE) = tuple(E2EStatus)


class P01Check:
    """``E2E_P01Check`` state (``E2E_P01CheckStateType``) and the check itself."""

    def __init__(self, config: E2EConfig) -> None:
        self.config = config
        self.last_valid_counter = 0
        self.max_delta_counter = 0
        self.wait_for_first_data = True
        self.lost_data = 0
        self.status = _E_NONEWDATA
        self.sync_counter = 0
        self.no_new_or_repeated = 0

    def check(self, data: bytes | bytearray | None, data_id: int) -> E2EStatus:
        """One call: ``data`` is the received frame, or None for a cycle without a frame."""
        cfg = self.config
        if self.max_delta_counter < COUNTER_MAX:
            self.max_delta_counter += 1
        if data is None:
            if self.no_new_or_repeated < COUNTER_MAX:
                self.no_new_or_repeated += 1
            self.status = _E_NONEWDATA
            return self.status
        # crc_ok and counter_of inline (called for every received frame)
        if len(data) < 2 or (data[1] & 0x0F) == 0x0F or not _check(bytearray(data), data_id):
            self.status = _E_WRONGCRC
            return self.status
        received = data[1] & 0x0F
        if self.wait_for_first_data:
            self.wait_for_first_data = False
            self.max_delta_counter = cfg.max_delta_counter_init
            self.last_valid_counter = received
            self.status = _E_INITIAL
            return self.status
        delta = (received - self.last_valid_counter) % COUNTER_MODULO
        if delta == 0:
            if self.no_new_or_repeated < COUNTER_MAX:
                self.no_new_or_repeated += 1
            self.status = _E_REPEATED
        elif delta <= self.max_delta_counter:
            self.max_delta_counter = cfg.max_delta_counter_init
            self.last_valid_counter = received
            self.lost_data = delta - 1
            if self.no_new_or_repeated <= cfg.max_no_new_or_repeated_data:
                self.no_new_or_repeated = 0
                if self.sync_counter > 0:
                    self.sync_counter -= 1
                    self.status = _E_SYNC
                else:
                    self.status = _E_OK if delta == 1 else _E_OKSOMELOST
            else:
                self.no_new_or_repeated = 0
                self.sync_counter = cfg.sync_counter_init
                self.status = _E_SYNC
        else:
            self.no_new_or_repeated = 0
            self.sync_counter = cfg.sync_counter_init
            if self.sync_counter > 0:
                self.max_delta_counter = cfg.max_delta_counter_init
                self.last_valid_counter = received
            self.status = _E_WRONGSEQUENCE
        return self.status


_MAP = {
    E2EStatus.OK: ProfileStatus.OK,
    E2EStatus.OKSOMELOST: ProfileStatus.OK,
    E2EStatus.INITIAL: ProfileStatus.OK,
    E2EStatus.WRONGCRC: ProfileStatus.ERROR,
    E2EStatus.REPEATED: ProfileStatus.REPEATED,
    E2EStatus.NONEWDATA: ProfileStatus.NONEWDATA,
    E2EStatus.WRONGSEQUENCE: ProfileStatus.WRONGSEQUENCE,
    E2EStatus.SYNC: ProfileStatus.WRONGSEQUENCE,
}


_OKSOMELOST = _E_OKSOMELOST


def map_status(status: E2EStatus) -> ProfileStatus:
    """``E2E_P01MapStatusToSM`` with the legacy profile behaviour (see the module docstring)."""
    return _MAP[status]


class StateMachine:
    """``E2E_SMCheck`` over a sliding window of profile statuses."""

    def __init__(self, config: E2EConfig) -> None:
        self.config = config
        self.state = RxState.NODATA
        self.window: deque[ProfileStatus] = deque(maxlen=config.window_size)
        self.ok_count = 0
        self.error_count = 0

    def _add(self, status: ProfileStatus) -> tuple[int, int]:
        w = self.window
        if len(w) == w.maxlen:  # the oldest status leaves the window
            old = w[0]
            self.ok_count -= old is _P_OK
            self.error_count -= old is _P_ERROR
        w.append(status)
        self.ok_count += status is _P_OK
        self.error_count += status is _P_ERROR
        return self.ok_count, self.error_count

    def check(self, status: ProfileStatus) -> RxState:
        c = self.config
        state = self.state
        if state is _S_VALID:  # the common case, with _add inline
            w = self.window
            if len(w) == w.maxlen:  # the oldest status leaves the window
                old = w[0]
                self.ok_count -= old is _P_OK
                self.error_count -= old is _P_ERROR
            w.append(status)
            ok = self.ok_count = self.ok_count + (status is _P_OK)
            err = self.error_count = self.error_count + (status is _P_ERROR)
            if not (err <= c.max_error_state_valid and ok >= c.min_ok_state_valid):
                self.state = _S_INVALID
        elif state is _S_NODATA:
            if status is not _P_ERROR and status is not _P_NONEWDATA:
                self._add(status)
                self.state = _S_INIT
        elif state is _S_INIT:
            ok, err = self._add(status)
            if err <= c.max_error_state_init and ok >= c.min_ok_state_init:
                self.state = _S_VALID
            elif err > c.max_error_state_init:
                self.state = _S_INVALID
        else:
            ok, err = self._add(status)
            if err <= c.max_error_state_invalid and ok >= c.min_ok_state_invalid:
                self.state = _S_VALID
        return self.state


# enum members as module constants: an attribute lookup on an Enum class is slow
_P_OK, _P_ERROR, _P_NONEWDATA = ProfileStatus.OK, ProfileStatus.ERROR, ProfileStatus.NONEWDATA
_S_NODATA, _S_INIT, _S_VALID, _S_INVALID = RxState.NODATA, RxState.INIT, RxState.VALID, \
    RxState.INVALID


@dataclass
class RxCounters:
    """Counters of one message (unbounded here; saturated when put on the bus)."""

    ok: int = 0
    ok_some_lost: int = 0
    initial: int = 0
    sync: int = 0
    no_new_data: int = 0
    wrong_crc: int = 0
    repeated: int = 0
    wrong_sequence: int = 0
    rejected: int = 0  # correct frames with implausible content (application verdict)
    timeouts: int = 0  # times more than MaxNoNewOrRepeatedData cycles passed without new data
    lost: int = 0  # frames skipped by counter jumps that were still accepted (LostData)
    invalid_entries: int = 0  # transitions into the state INVALID

    @property
    def errors(self) -> int:
        return self.wrong_crc + self.repeated + self.wrong_sequence + self.rejected + self.timeouts

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


_COUNT_FIELD = {
    E2EStatus.OK: "ok", E2EStatus.OKSOMELOST: "ok_some_lost", E2EStatus.INITIAL: "initial",
    E2EStatus.SYNC: "sync", E2EStatus.NONEWDATA: "no_new_data", E2EStatus.WRONGCRC: "wrong_crc",
    E2EStatus.REPEATED: "repeated", E2EStatus.WRONGSEQUENCE: "wrong_sequence",
}


class E2EReceiver:
    """P01 check + status mapping + state machine of one message, with its counters."""

    def __init__(self, data_id: int, config: E2EConfig | None = None) -> None:
        self.data_id = data_id
        self.config = config or E2EConfig()
        self.p01 = P01Check(self.config)
        self.sm = StateMachine(self.config)
        self.counters = RxCounters()
        self.last_status = E2EStatus.NONEWDATA
        self.last_profile_status = ProfileStatus.NONEWDATA
        self.recent_statuses: deque[E2EStatus] = deque(maxlen=32)  # one per call

    @property
    def state(self) -> RxState:
        return self.sm.state

    @property
    def valid(self) -> bool:
        return self.sm.state == RxState.VALID

    def check(self, data: bytes | bytearray | None,
              plausible: Callable[[bytes | bytearray], bool] | None = None) -> bool:
        """Check one frame (None: a cycle without a frame); return True when the frame is usable.

        ``plausible`` is called on a frame the P01 check accepted (OK / OKSOMELOST / INITIAL);
        False counts it as rejected and enters ``ERROR`` into the state machine's window.
        """
        p01 = self.p01
        before = p01.no_new_or_repeated
        st = p01.check(data, self.data_id)
        c = self.counters
        c.__dict__[_COUNT_FIELD[st]] += 1
        if before <= self.config.max_no_new_or_repeated_data < p01.no_new_or_repeated:
            c.timeouts += 1
        ps = _MAP[st]
        if st is _OKSOMELOST:
            c.lost += p01.lost_data
        if ps is _P_OK and plausible is not None and data is not None and not plausible(data):
            c.rejected += 1
            ps = _P_ERROR
        was = self.sm.state
        now = self.sm.check(ps)
        if now is _S_INVALID and was is not _S_INVALID:
            c.invalid_entries += 1
        self.last_status = st
        self.last_profile_status = ps
        self.recent_statuses.append(st)
        return ps is _P_OK and now is _S_VALID

    def no_data(self) -> None:
        """A receive cycle that brought no frame of this message."""
        self.check(None)
