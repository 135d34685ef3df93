"""Whole messages without arrays or strings, packed and unpacked with one ``struct``
call each: the bytes pymavlink's ``pack`` gives and the message objects its ``decode``
gives, at a fraction of their cost.

pymavlink's ``pack`` builds a header object and a CRC object per message, and its
``decode`` parses the header and checks the CRC a second time after ``FrameReader``
has done both; a command, its ACK, a lockstep marker or a heartbeat costs 10-20 us
either way. Every frame of a lockstep run carries dozens of them (a 251-vehicle fleet:
about 55 commands and 55 ACKs a frame). Of the dialect's 301 messages 178 are plain
(every field a scalar number); those take the short path here, the rest pymavlink's.
The bytes and the decoded fields are the same either way (``tests/test_mavcodec.py``
compares every plain message both ways).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from operator import attrgetter
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavcodec.framer import frame_v2

if TYPE_CHECKING:
    from mavcodec.reader import Frame

_V1 = 0xFE
_SIGNATURE_LEN = 13


@dataclass(frozen=True, slots=True)
class _Layout:
    cls: Any
    msg_id: int
    unpacker: struct.Struct
    wire_values: Any
    """The message's field values in wire order (``ordered_fieldnames``), as a tuple."""
    order: tuple[int, ...]
    """For each constructor argument (``fieldnames``), its index in the wire tuple."""
    crc_extra: bytes


def _is_plain(cls: Any) -> bool:
    return all(n == 1 for n in cls.lengths) and not any(
        t.startswith("char") for t in cls.fieldtypes
    )


def _layout(cls: Any) -> _Layout:
    wire = list(cls.ordered_fieldnames)
    getter = attrgetter(*wire)
    values = getter if len(wire) > 1 else (lambda msg: (getter(msg),))
    return _Layout(
        cls,
        int(cls.id),
        cls.unpacker,
        values,
        tuple(wire.index(name) for name in cls.fieldnames),
        bytes([cls.crc_extra]),
    )


_PLAIN: dict[int, _Layout] = {
    msg_id: _layout(cls) for msg_id, cls in mavlink.mavlink_map.items() if _is_plain(cls)
}
"""Message id -> layout, for the dialect's plain messages."""
_BY_CLASS: dict[type, _Layout] = {layout.cls: layout for layout in _PLAIN.values()}
"""The same by message class (a message's ``id`` may be one of its fields: WATER_DEPTH)."""


def is_plain(msg_id: int) -> bool:
    return msg_id in _PLAIN


def body(msg: Any) -> bytes | None:
    """The payload of a plain message at full length, in wire order (``frame_v2``
    frames it); None for any other."""
    layout = _BY_CLASS.get(type(msg))
    if layout is None:
        return None
    return layout.unpacker.pack(*layout.wire_values(msg))


def pack(msg: Any, seq: int, sysid: int, compid: int) -> bytes | None:
    """The MAVLink 2 frame (unsigned) of a plain message; None for any other (pack it
    with pymavlink)."""
    layout = _BY_CLASS.get(type(msg))
    if layout is None:
        return None
    body = layout.unpacker.pack(*layout.wire_values(msg))
    return frame_v2(layout.msg_id, layout.crc_extra, body, seq, sysid, compid)


def decode(frame: Frame) -> Any | None:
    """The pymavlink message object of a checked frame of a plain message, with the
    header fields pymavlink's ``decode`` sets; None for any other (decode it with
    pymavlink)."""
    layout = _PLAIN.get(frame.msg_id)
    if layout is None:
        return None
    wire = layout.unpacker.unpack(frame.payload)
    msg = layout.cls(*[wire[k] for k in layout.order])
    raw = bytearray(frame.raw)
    sig_len = _SIGNATURE_LEN if frame.signed else 0
    msg._signed = False  # as pymavlink's decode without a key (signing is checked apart)
    msg._msgbuf = raw
    msg._payload = raw[6 : -(2 + sig_len)]
    msg._crc = raw[-(2 + sig_len)] | (raw[-(1 + sig_len)] << 8)
    if raw[0] == _V1:
        incompat, compat, mlen = 0, 0, raw[1]
    else:
        incompat, compat, mlen = raw[2], raw[3], raw[1]
    msg._header = mavlink.MAVLink_header(
        frame.msg_id, incompat, compat, mlen, frame.seq, frame.sysid, frame.compid
    )
    return msg
