"""Transmit side shared by every node: the python-can frame of an encoded payload.

Without authentication a payload goes out as a classic 8-byte frame on its message's identifier.
With :class:`~gcmpc_fmu.can.secoc.SecOcConfig` the authenticated messages go out secured
(:class:`~gcmpc_fmu.can.secoc.SecOcSender`) as 12-byte CAN FD frames on the ``...Sec``
identifier, with a ``SBW_SecOcSync`` frame every ``SYNC_EVERY`` frames.
"""

from __future__ import annotations

import can
from cantools.database.can import Database

from gcmpc_fmu.can.dbc import FrameCodec, load_dbc
from gcmpc_fmu.can.secoc import (
    MSG_SYNC,
    SECURED_SUFFIX,
    Authenticator,
    SecOcConfig,
    SecOcSender,
)

# the attributes python-can's Message constructor sets (its __slots__ but __weakref__)
_MESSAGE_FIELDS = frozenset({"timestamp", "arbitration_id", "is_extended_id", "is_remote_frame",
                             "is_error_frame", "channel", "is_fd", "is_rx", "bitrate_switch",
                             "error_state_indicator", "data", "dlc"})


class TxFrame(can.Message):
    """A node's frame (standard identifier, data, classic or FD): a ``can.Message`` with the
    attribute values python-can's constructor gives it for these arguments, set directly (the
    constructor's generic argument handling is a third of a frame's send cost). Used only while
    python-can's Message has exactly these attributes (:data:`FAST_FRAMES`), else ``can.Message``
    itself is built."""

    __slots__ = ()

    def __init__(self, arbitration_id: int, data: bytes, is_fd: bool = False) -> None:
        self.timestamp = 0.0
        self.arbitration_id = arbitration_id
        self.is_extended_id = False
        self.is_remote_frame = False
        self.is_error_frame = False
        self.channel = None
        self.is_fd = is_fd
        self.is_rx = True
        self.bitrate_switch = False
        self.error_state_indicator = False
        self.data = bytearray(data)
        self.dlc = len(self.data)


FAST_FRAMES = frozenset(getattr(can.Message, "__slots__", ())) - {"__weakref__"} \
    == _MESSAGE_FIELDS


def frame(arbitration_id: int, data: bytes, is_fd: bool = False) -> can.Message:
    """The ``can.Message`` of a node's frame (see :class:`TxFrame`)."""
    if FAST_FRAMES:
        return TxFrame(arbitration_id, data, is_fd)
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False,
                       is_fd=is_fd)


class TxPort:
    """One node's transmitter on one bus."""

    def __init__(self, bus: can.BusABC, secoc: SecOcConfig | None = None,
                 db: Database | None = None) -> None:
        self.bus = bus
        self.db = db or load_dbc()
        self.secoc = secoc
        self._auth = Authenticator(secoc.key) if secoc is not None else None
        self._senders: dict[int, tuple[int, SecOcSender]] = {}  # plain ID -> (secured ID, tx)
        self._sync_id = self.db.get_message_by_name(MSG_SYNC).frame_id
        # this start's SecOC trip counter (the store persists it): freshness never repeats
        self._trip = secoc.trip_store.next_trip() if secoc is not None else 0
        self.sent = 0
        self.exhausted = 0  # secured frames not sent: the sender's freshness is used up

    def _sender(self, codec: FrameCodec) -> tuple[int, SecOcSender] | None:
        if self.secoc is None or codec.name not in self.secoc.messages:
            return None
        s = self._senders.get(codec.frame_id)
        if s is None:
            assert self._auth is not None
            sec = self.db.get_message_by_name(codec.name + SECURED_SUFFIX)
            s = (sec.frame_id, SecOcSender(self._auth, codec.data_id, self._trip,
                                            self.secoc.trip_store.next_trip))
            self._senders[codec.frame_id] = s
        return s

    def send(self, codec: FrameCodec, data: bytes) -> None:
        """Send the 8 encoded bytes of ``codec``'s message, secured when it is authenticated."""
        s = self._sender(codec) if self.secoc is not None else None
        if s is None:
            self.bus.send(frame(codec.frame_id, data))
        else:
            sec_id, tx = s
            if tx.sync_due():  # before the frame: the first frame of a trip is then accepted
                self.bus.send(frame(self._sync_id, tx.sync(), is_fd=True))
            secured = tx.secure(data)
            if secured is None:  # FRESHNESS_EXHAUSTED: nothing goes out
                self.exhausted += 1
                return
            self.bus.send(frame(sec_id, secured, is_fd=True))
        self.sent += 1
