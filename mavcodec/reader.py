"""Splitting datagrams and streams into checked MAVLink frames.

``FrameReader.frames`` gives ``Frame`` values: header fields and the payload, its
length and CRC checked (with the message's CRC_EXTRA, fastcrc) and the payload
zero-extended to the message's full wire length, so a caller can unpack the few
messages it reads often with one ``struct`` call. ``FrameReader.decode`` (and
``datagram``) turn frames into pymavlink message objects for everything else (the
plain ones, every field a scalar, unpacked here: ``mavcodec.plain``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, overload

import numpy as np
from fastcrc.crc16 import mcrf4xx
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavcodec import plain

V1 = 0xFE
V2 = 0xFD
SIGNED = 0x01
V1_HEADER = 6
V2_HEADER = 10
V1_OVERHEAD = 8
V2_OVERHEAD = 12
SIGNATURE_LEN = 13
SCAN_MIN_BYTES = 512
"""Buffers this long or longer are scanned compiled (``mavcodec.scan``). A compiled
call costs about what checking two frames in Python does in a loop that keeps both
warm, but more in a lockstep station, which reads one datagram a frame between its
other work: there a Case 1 frame's datagram (about 400 bytes, ten frames) was read
16 us faster in Python (113 us to 97 us, the whole read)."""

_LAYOUT: dict[int, tuple[bytes, int]] = {
    msg_id: (bytes([cls.crc_extra]), int(cls.unpacker.size))
    for msg_id, cls in mavlink.mavlink_map.items()
}
"""Message id -> (CRC_EXTRA byte, full payload length) for the dialect's messages."""


@dataclass(slots=True)
class Frame:
    """One checked frame: its header fields, its payload at full length and its bytes.

    A value, never changed once made; not a frozen dataclass because one is made for
    every frame read (hundreds a guidance frame), and a frozen one costs five times as
    much to build."""

    msg_id: int
    sysid: int
    compid: int
    seq: int
    payload: bytes
    raw: bytes
    signed: bool


@dataclass(slots=True)
class Rows:
    """A run of checked frames of one message, in the order they came, kept as rows
    rather than ``Frame`` values: their senders' system ids and their payloads at full
    length one after another (a fleet's datagram of position fixes, or of commands,
    read without a ``Frame`` made for each: ``FrameReader.items``), and their senders'
    component ids and their sequence numbers."""

    msg_id: int
    sysids: list[int]
    payloads: bytes
    compids: list[int]
    seqs: list[int]


_ROW_KINDS: dict[tuple[int, ...], tuple[np.ndarray, int]] = {}


def _row_kinds(kinds: tuple[int, ...]) -> tuple[np.ndarray, int]:
    """The message ids a reader gathers as rows, as an array, and the widest of their
    full payloads (made once for each set of ids)."""
    got = _ROW_KINDS.get(kinds)
    if got is None:
        got = _ROW_KINDS[kinds] = (
            np.array(kinds, dtype=np.int64),
            max(_LAYOUT[k][1] for k in kinds),
        )
    return got


ROWS_MIN = 4
"""Frames of the rows' message in a datagram from which ``FrameReader.items`` keeps them
as ``Rows``; fewer come as ``Frame`` values."""


class FrameReader:
    """Frames of MAVLink 1 and 2; one reader per peer link. Bad frames (short, wrong
    CRC, unknown message) are counted, never raised."""

    def __init__(self) -> None:
        self._codec = mavlink.MAVLink(None)
        self._codec.robust_parsing = True
        self._streams: dict[int, bytearray] = {}
        self.bad_frames = 0
        self.frames_read = 0

    def frames(self, data: bytes, stream: int = 0) -> list[Frame]:
        """Checked frames in ``data`` (stream 0: a whole datagram, parsed alone)."""
        if stream == 0:
            out, _ = self._split(bytes(data), whole=True)
            return out
        buf = self._streams.setdefault(stream, bytearray())
        buf += data
        out, used = self._split(bytes(buf), whole=False)
        del buf[:used]
        if len(buf) > 1 << 20:  # a stream that never frames: drop what cannot be a frame
            buf.clear()
        return out

    def items(self, data: bytes, stream: int, rows_of: int | tuple[int, ...]) -> list[Frame | Rows]:
        """``frames``, but for a datagram long enough to be scanned compiled with
        ``ROWS_MIN`` or more frames of message ``rows_of``: each run of those one
        ``Rows`` value, the other frames ``Frame`` values, all in the order they came.
        Several messages in ``rows_of``: each of them the datagram has that many of (a
        station's datagram of a frame's ACKs and fixes). The same frames pass and the
        same are counted bad."""
        if stream != 0 or len(data) < SCAN_MIN_BYTES:
            return list(self.frames(data, stream))
        out, _ = self._split_compiled(bytes(data), True, rows_of)
        return out

    def decode(self, frame: Frame) -> Any | None:
        """The pymavlink message for a frame (None if pymavlink refuses it); a plain
        message (``mavcodec.plain``) is unpacked without pymavlink's second parse."""
        msg = plain.decode(frame)
        if msg is not None:
            return msg
        try:
            return self._codec.decode(bytearray(frame.raw))
        except Exception:
            self.bad_frames += 1
            return None

    def datagram(self, data: bytes, stream: int = 0) -> list[Any]:
        """Decoded pymavlink messages in ``data`` (see ``frames``)."""
        out = []
        for frame in self.frames(data, stream):
            msg = self.decode(frame)
            if msg is not None:
                out.append(msg)
        return out

    def _split(self, buf: bytes, whole: bool) -> tuple[list[Frame], int]:
        """(frames, bytes consumed). In a stream a partial frame at the end is left for
        the next bytes; in a whole datagram it is skipped byte by byte (a corrupt length
        must not hide the frames after it). A frame that fails its check is skipped by
        one byte, so a frame start inside it is still found. A long buffer is scanned
        compiled (``mavcodec.scan``: the same rules), a short one here."""
        if len(buf) >= SCAN_MIN_BYTES:
            return self._split_compiled(buf, whole)
        out: list[Frame] = []
        i, n = 0, len(buf)
        while i < n:
            magic = buf[i]
            if magic not in (V1, V2):
                j = min(
                    (k for k in (buf.find(b"\xfd", i), buf.find(b"\xfe", i)) if k >= 0), default=n
                )
                self.bad_frames += 1
                i = j
                continue
            if n - i < 3:
                if whole:
                    self.bad_frames += 1
                    break
                break
            signed = False
            if magic == V2:
                signed = bool(buf[i + 2] & SIGNED)
                size = buf[i + 1] + V2_OVERHEAD + (SIGNATURE_LEN if signed else 0)
            else:
                size = buf[i + 1] + V1_OVERHEAD
            if n - i < size:
                if not whole:
                    break
                self.bad_frames += 1
                i += 1
                continue
            frame = self._check(buf, i, size, magic, signed)
            if frame is None:
                self.bad_frames += 1
                i += 1
                continue
            i += size
            self.frames_read += 1
            out.append(frame)
        return out, i

    @overload
    def _split_compiled(
        self, buf: bytes, whole: bool, rows_of: None = None
    ) -> tuple[list[Frame], int]: ...

    @overload
    def _split_compiled(
        self, buf: bytes, whole: bool, rows_of: int | tuple[int, ...]
    ) -> tuple[list[Frame | Rows], int]: ...

    def _split_compiled(
        self, buf: bytes, whole: bool, rows_of: int | tuple[int, ...] | None = None
    ) -> tuple[list[Frame], int] | tuple[list[Frame | Rows], int]:
        from mavcodec import scan as compiled

        cap = len(buf) // 8 + 1
        starts = np.empty(cap, dtype=np.int64)
        sizes = np.empty(cap, dtype=np.int64)
        ids = np.empty(cap, dtype=np.int64)
        extra, full = compiled.TABLES
        data = np.frombuffer(buf, dtype=np.uint8)
        if rows_of is None:
            count, bad, used = compiled.scan(data, whole, extra, full, starts, sizes, ids)
            rows = 0
        else:
            kinds = (rows_of,) if isinstance(rows_of, int) else rows_of
            wanted, width = _row_kinds(kinds)
            payloads = np.empty((cap, width), dtype=np.uint8)
            heads = np.empty((cap, 3), dtype=np.int64)
            count, bad, used, rows = compiled.scan_rows(
                data, whole, extra, full, starts, sizes, ids, wanted, payloads, heads
            )
        self.bad_frames += bad
        self.frames_read += count
        msg_ids = ids[:count].tolist()
        if rows >= ROWS_MIN:
            as_rows = {k for k in kinds if msg_ids.count(k) >= ROWS_MIN}
            if as_rows:
                items = self._rows(
                    buf, starts, sizes, msg_ids, set(kinds), as_rows, payloads, heads, rows
                )
                return items, used
        cut = self._cut
        out = [
            cut(buf, i, size, msg_id, _LAYOUT[msg_id][1])
            for i, size, msg_id in zip(
                starts[:count].tolist(), sizes[:count].tolist(), msg_ids, strict=True
            )
        ]
        return out, used

    def _rows(
        self,
        buf: bytes,
        starts: np.ndarray,
        sizes: np.ndarray,
        msg_ids: list[int],
        gathered: set[int],
        as_rows: set[int],
        payloads: np.ndarray,
        heads: np.ndarray,
        rows: int,
    ) -> list[Frame | Rows]:
        """The scanned frames, each run of a message in ``as_rows`` as one ``Rows``
        (``payloads`` and ``heads``: the rows ``scan_rows`` gathered, one for each frame
        of a message in ``gathered``, in order), the others as ``Frame`` values."""
        count = len(msg_ids)
        sids = heads[:rows, 0].tolist()
        cids = heads[:rows, 1].tolist()
        seqs = heads[:rows, 2].tolist()
        msg_id = msg_ids[0]
        if rows == count and as_rows == {msg_id} and msg_ids.count(msg_id) == count:
            # A datagram of nothing else (a fleet's tick of fixes).
            raw = payloads[:rows, : _LAYOUT[msg_id][1]].tobytes()
            return [Rows(msg_id, sids, raw, cids, seqs)]
        out: list[Frame | Rows] = []
        cut = self._cut
        r = 0  # the next gathered row
        run = 0  # its run's first row
        nexts = [*msg_ids[1:], -1]
        for i, size, msg_id, after in zip(
            starts[:count].tolist(), sizes[:count].tolist(), msg_ids, nexts, strict=True
        ):
            if msg_id in as_rows:
                r += 1
                if after != msg_id:  # the run ends here
                    raw = payloads[run:r, : _LAYOUT[msg_id][1]].tobytes()
                    out.append(Rows(msg_id, sids[run:r], raw, cids[run:r], seqs[run:r]))
                    run = r
                continue
            if msg_id in gathered:  # gathered, but too few of it for rows
                r += 1
                run = r
            out.append(cut(buf, i, size, msg_id, _LAYOUT[msg_id][1]))
        return out

    @staticmethod
    def _check(buf: bytes, i: int, size: int, magic: int, signed: bool) -> Frame | None:
        length = buf[i + 1]
        if magic == V2:
            msg_id = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
            start = i + V2_HEADER
        else:
            msg_id = buf[i + 5]
            start = i + V1_HEADER
        layout = _LAYOUT.get(msg_id)
        if layout is None:
            return None
        crc_extra, full = layout
        if length > full:
            return None
        end = start + length
        crc = buf[end] | (buf[end + 1] << 8)
        if mcrf4xx(buf[i + 1 : end] + crc_extra, 0xFFFF) != crc:
            return None
        return FrameReader._cut(buf, i, size, msg_id, full)

    @staticmethod
    def _cut(buf: bytes, i: int, size: int, msg_id: int, full: int) -> Frame:
        """The checked frame of ``size`` bytes at ``i``: its header fields, its payload
        zero-extended to the message's ``full`` length, its bytes."""
        length = buf[i + 1]
        if buf[i] == V2:
            start, signed = i + V2_HEADER, bool(buf[i + 2] & SIGNED)
            seq, sysid, compid = buf[i + 4], buf[i + 5], buf[i + 6]
        else:
            start, signed = i + V1_HEADER, False
            seq, sysid, compid = buf[i + 2], buf[i + 3], buf[i + 4]
        payload = buf[start : start + length]
        if length < full:
            payload += bytes(full - length)
        return Frame(msg_id, sysid, compid, seq, payload, buf[i : i + size], signed)
