"""``FrameReader._split``'s scan of a buffer, compiled: where each checked frame is.

A fleet on one link sends datagrams of 30-odd frames; finding and checking them one by
one in Python costs a few microseconds each (the station reads some 300 a frame at 251
vehicles). ``scan`` walks the buffer with the same rules as the Python loop (the same
resynchronisation after a bad byte, the same length and CRC checks with each
message's CRC_EXTRA, the same partial-frame rule for streams) and records the start,
size and message id of every frame that passes; the reader then cuts the frames out.
``tests/test_mavcodec.py`` checks it against the Python loop on valid, corrupt and
random input. Imported by the reader only for buffers long enough to gain by it
(numba is loaded then, not with ``mavcodec``).
"""

from __future__ import annotations

import numpy as np

from mavcodec.reader import (
    _LAYOUT,
    SIGNATURE_LEN,
    SIGNED,
    V1,
    V1_HEADER,
    V1_OVERHEAD,
    V2,
    V2_HEADER,
    V2_OVERHEAD,
)
from units.compiled import jit

MAX_MSG_ID = 1 << 16
"""Message ids at or over this are unknown to the tables (the dialect's run to 52001)."""


def tables() -> tuple[np.ndarray, np.ndarray]:
    """The reader's layouts (``_LAYOUT``) as arrays by message id: (CRC_EXTRA, full
    payload length); length -1: unknown message."""
    extra = np.zeros(MAX_MSG_ID, dtype=np.uint8)
    full = np.full(MAX_MSG_ID, -1, dtype=np.int64)
    for msg_id, (crc_extra, size) in _LAYOUT.items():
        if msg_id < MAX_MSG_ID:
            extra[msg_id] = crc_extra[0]
            full[msg_id] = size
    return extra, full


TABLES = tables()
"""``tables()``, made once."""


@jit
def x25(buf: np.ndarray, a: int, end: int, extra: int) -> int:
    """MAVLink's X.25 CRC (CRC-16/MCRF4XX) of ``buf[a:end]`` and then ``extra`` (the
    message's CRC_EXTRA): what ``scan`` checks and ``mavcodec.batch`` writes."""
    crc = 0xFFFF
    for k in range(a, end + 1):
        b = buf[k] if k < end else extra
        tmp = (b ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@jit
def _crc_ok(buf: np.ndarray, a: int, end: int, extra: int) -> bool:
    """``x25`` of ``buf[a:end]`` and ``extra`` against the two bytes at ``end``."""
    return bool(x25(buf, a, end, extra) == (buf[end] | (buf[end + 1] << 8)))


@jit
def scan(
    buf: np.ndarray,
    whole: bool,
    extra: np.ndarray,
    full: np.ndarray,
    starts: np.ndarray,
    sizes: np.ndarray,
    msg_ids: np.ndarray,
) -> tuple[int, int, int]:
    """Checked frames of ``buf`` (uint8) into ``starts``, ``sizes`` and ``msg_ids``
    (each at least ``buf.size // 8 + 1`` long). Returns (frames, bad frames, bytes
    consumed), as ``FrameReader._split`` counts them."""
    n = buf.size
    i = 0
    count = 0
    bad = 0
    while i < n:
        magic = buf[i]
        if magic != V1 and magic != V2:
            j = i + 1
            while j < n and buf[j] != V1 and buf[j] != V2:
                j += 1
            bad += 1
            i = j
            continue
        if n - i < 3:
            if whole:
                bad += 1
            break
        length = int(buf[i + 1])
        if magic == V2:
            signed = (buf[i + 2] & SIGNED) != 0
            size = length + V2_OVERHEAD + (SIGNATURE_LEN if signed else 0)
        else:
            size = length + V1_OVERHEAD
        if n - i < size:
            if not whole:
                break
            bad += 1
            i += 1
            continue
        if magic == V2:
            msg_id = int(buf[i + 7]) | (int(buf[i + 8]) << 8) | (int(buf[i + 9]) << 16)
            start = i + V2_HEADER
        else:
            msg_id = int(buf[i + 5])
            start = i + V1_HEADER
        ok = msg_id < MAX_MSG_ID and full[msg_id] >= 0 and length <= full[msg_id]
        if ok:
            ok = _crc_ok(buf, i + 1, start + length, int(extra[msg_id]))
        if not ok:
            bad += 1
            i += 1
            continue
        starts[count] = i
        sizes[count] = size
        msg_ids[count] = msg_id
        count += 1
        i += size
    return count, bad, i


@jit
def scan_rows(
    buf: np.ndarray,
    whole: bool,
    extra: np.ndarray,
    full: np.ndarray,
    starts: np.ndarray,
    sizes: np.ndarray,
    msg_ids: np.ndarray,
    rows_ids: np.ndarray,
    payloads: np.ndarray,
    heads: np.ndarray,
) -> tuple[int, int, int, int]:
    """``scan``, and in the same call a gather of every checked frame of a message in
    ``rows_ids``: row ``r`` of ``payloads`` (as wide as the widest of them) the payload
    of the ``r``-th such frame in the buffer's order, zero-extended to its message's
    full length, ``heads[r]`` its sender's system and component ids and its sequence
    number (a run of them is then one ``Rows``, cut from these rows without a ``Frame``
    made for each). One compiled call for a datagram: scanning and gathering apart
    cost two, and the arrays between them. Returns (frames, bad frames, bytes consumed,
    rows)."""
    count, bad, used = scan(buf, whole, extra, full, starts, sizes, msg_ids)
    r = 0
    for k in range(count):
        msg_id = msg_ids[k]
        wanted = False
        for want in rows_ids:
            if msg_id == want:
                wanted = True
        if not wanted:
            continue
        i = starts[k]
        length = int(buf[i + 1])
        if buf[i] == V2:
            start = i + V2_HEADER
            heads[r, 0], heads[r, 1], heads[r, 2] = buf[i + 5], buf[i + 6], buf[i + 4]
        else:
            start = i + V1_HEADER
            heads[r, 0], heads[r, 1], heads[r, 2] = buf[i + 3], buf[i + 4], buf[i + 2]
        for j in range(length):
            payloads[r, j] = buf[start + j]
        for j in range(length, full[msg_id]):
            payloads[r, j] = 0
        r += 1
    return count, bad, used, r


def load_kernels() -> None:
    """Load (or, the first time, compile) ``scan`` and ``scan_rows`` before a run's first
    long datagram."""
    n = 64
    out = np.empty(n // 8 + 1, dtype=np.int64)
    for buf in (np.zeros(n, dtype=np.uint8), np.frombuffer(bytes(n), dtype=np.uint8)):
        scan(buf, True, *TABLES, out, out.copy(), out.copy())
        scan_rows(
            buf, True, *TABLES, out, out.copy(), out.copy(), np.zeros(2, np.int64),
            np.empty((n // 8 + 1, 4), dtype=np.uint8), np.empty((n // 8 + 1, 3), np.int64),
        )  # fmt: skip
