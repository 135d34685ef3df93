"""``Framer.frame`` compiled: many rows of one message framed into one buffer.

A fleet on one link frames some fifty GLOBAL_POSITION_INTs a tick at 251 vehicles;
``frame_v2`` in Python costs a few microseconds each (the trailing zeros cut, the
header packed, the CRC), about half of the simulator's share of a lockstep frame.
``frame_rows`` does the same for every row in one call: the same truncation (one
byte kept), the same header, the same X.25 CRC with the message's CRC_EXTRA (the
compiled reader's own, ``mavcodec.scan.x25``), so the same bytes
(``tests/test_mavcodec.py`` checks it against ``frame_v2``). Imported by the framer
only for batches long enough to gain by it (numba is loaded then, not with
``mavcodec``).
"""

from __future__ import annotations

import numpy as np

from mavcodec.scan import x25
from units.compiled import jit

V2_OVERHEAD = 12
"""Header (10) and CRC (2) bytes of an unsigned MAVLink 2 frame."""


@jit
def frame_rows(
    raw: np.ndarray,
    size: int,
    sysids: np.ndarray,
    seqs: np.ndarray,
    msg_id: int,
    crc_extra: int,
    compid: int,
    out: np.ndarray,
    ends: np.ndarray,
) -> None:
    """Row ``k`` of ``raw`` (uint8, rows of ``size`` bytes: full-length payloads)
    framed as one unsigned MAVLink 2 frame with ``seqs[k]`` and ``sysids[k]``, the
    frames one after another into ``out`` (at least ``rows * (size + 12)`` bytes);
    ``ends[k]``: where frame ``k`` ends in ``out``."""
    pos = 0
    for k in range(seqs.size):
        base = k * size
        n = size
        while n > 1 and raw[base + n - 1] == 0:
            n -= 1
        out[pos] = 0xFD
        out[pos + 1] = n
        out[pos + 2] = 0
        out[pos + 3] = 0
        out[pos + 4] = seqs[k] & 0xFF
        out[pos + 5] = sysids[k] & 0xFF
        out[pos + 6] = compid & 0xFF
        out[pos + 7] = msg_id & 0xFF
        out[pos + 8] = (msg_id >> 8) & 0xFF
        out[pos + 9] = (msg_id >> 16) & 0xFF
        for j in range(n):
            out[pos + 10 + j] = raw[base + j]
        end = pos + 10 + n
        crc = x25(out, pos + 1, end, crc_extra)
        out[end] = crc & 0xFF
        out[end + 1] = crc >> 8
        pos = end + 2
        ends[k] = pos


def frame_all(
    raw: bytes,
    size: int,
    sysids: np.ndarray,
    seqs: np.ndarray,
    msg_id: int,
    crc_extra: int,
    compid: int,
) -> list[bytes]:
    """``frame_rows`` on a payload buffer (``sysids`` and ``seqs`` int64): one packet
    (bytes) per row."""
    rows = seqs.size
    out = np.empty(rows * (size + V2_OVERHEAD), dtype=np.uint8)
    ends = np.empty(rows, dtype=np.int64)
    frame_rows(
        np.frombuffer(raw, dtype=np.uint8), size, sysids, seqs,
        msg_id, crc_extra, compid, out, ends,
    )  # fmt: skip
    stops = ends.tolist()
    buf = out[: stops[-1]].tobytes() if rows else b""
    return [buf[a:b] for a, b in zip([0, *stops[:-1]], stops, strict=True)]
