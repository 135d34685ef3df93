"""Vectorized MAVLink 2 framing of one message type for many vehicles at once.

pymavlink builds and packs one message object at a time (~20 us each); a fleet of a
thousand vehicles at 10 Hz sends ~40,000 telemetry packets a second. For the fixed
layout messages that stream fast, the payloads of every vehicle due at a tick are
filled into one numpy structured array (wire field order from pymavlink's own
``native_format``), and each row is framed with the MAVLink 2 header, trailing-zero
truncation and the X.25 CRC with the message's CRC_EXTRA. The result is byte for
byte what pymavlink's ``pack`` gives (tested).
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
from fastcrc.crc16 import mcrf4xx
from numpy.typing import NDArray

_NUMPY_OF = {
    "B": "u1",
    "b": "i1",
    "H": "<u2",
    "h": "<i2",
    "I": "<u4",
    "i": "<i4",
    "Q": "<u8",
    "q": "<i8",
    "f": "<f4",
    "d": "<f8",
}
_HEADER = struct.Struct("<BBBBBBBHB")
FRAME_COMPILED_MIN = 6
"""Rows framed in one compiled call from this many on (``mavcodec.batch``); fewer
are framed here, as the call costs about what framing three rows in Python does."""
_CRC = struct.Struct("<H")


def crc_x25(data: bytes) -> int:
    """CRC-16/MCRF4XX, MAVLink's X.25 checksum."""
    return int(mcrf4xx(data, 0xFFFF))


def frame_v2(
    msg_id: int, crc_extra: bytes, payload: bytes, seq: int, sysid: int, compid: int
) -> bytes:
    """One unsigned MAVLink 2 frame: the payload's trailing zeros cut (one byte kept),
    the header, and the X.25 CRC with the message's CRC_EXTRA."""
    body = payload.rstrip(b"\x00") or b"\x00"
    header = _HEADER.pack(0xFD, len(body), 0, 0, seq, sysid, compid, msg_id & 0xFFFF, msg_id >> 16)
    return header + body + _CRC.pack(mcrf4xx(header[1:] + body + crc_extra, 0xFFFF))


def payload_dtype(msg_cls: Any) -> np.dtype[np.void]:
    """The numpy layout of a message's full-length payload (wire field order, little
    endian), for a message without array fields: rows of it are payloads as they are
    framed (``Framer``) or read (``np.frombuffer`` of frames' payloads)."""
    if any(n > 1 for n in msg_cls.lengths):
        raise ValueError(f"{msg_cls.msgname} has array fields: not supported here")
    fmt = bytes(msg_cls.native_format).decode()[1:]
    return np.dtype(
        [(name, _NUMPY_OF[c]) for name, c in zip(msg_cls.ordered_fieldnames, fmt, strict=True)]
    )


class Framer:
    """Frames payloads of one message type (no arrays in it) for many systems."""

    def __init__(self, msg_cls: Any, component: int = 1) -> None:
        self.msg_cls = msg_cls
        self.dtype = payload_dtype(msg_cls)
        self.msgid = int(msg_cls.id)
        self.crc_extra = bytes([msg_cls.crc_extra])
        self.component = component

    def empty(self, n: int) -> NDArray[np.void]:
        return np.zeros(n, dtype=self.dtype)

    def frame(
        self, payloads: NDArray[np.void], sysids: NDArray[np.int64], seqs: NDArray[np.int64]
    ) -> list[bytes]:
        """One MAVLink 2 packet per row (``FRAME_COMPILED_MIN`` rows or more in one
        compiled call, ``mavcodec.batch``: the same bytes)."""
        raw = payloads.tobytes()
        size = self.dtype.itemsize
        msgid, crc_extra, compid = self.msgid, self.crc_extra, self.component
        if seqs.size >= FRAME_COMPILED_MIN:
            from mavcodec.batch import frame_all

            return frame_all(
                raw, size, sysids.astype(np.int64, copy=False),
                seqs.astype(np.int64, copy=False), msgid, crc_extra[0], compid,
            )  # fmt: skip
        return [
            frame_v2(msgid, crc_extra, raw[k * size : (k + 1) * size], seq, sysid, compid)
            for k, (seq, sysid) in enumerate(zip(seqs.tolist(), sysids.tolist(), strict=True))
        ]
