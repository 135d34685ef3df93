"""Truth log and tlog writers (and the truth-log reader).

Truth log: the magic ``LSTRUTH1``, a little-endian uint32 header length, a JSON header
(tick, origin, system ids, record layout), then one fixed-size record per vehicle per
step (``TRUTH_DTYPE``). It holds no wall-clock time, so lockstep runs give identical
files. tlog: per packet an 8-byte big-endian uint64 of microseconds since the Unix
epoch, then the raw packet, as ``mavlogdump.py`` reads it.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

TRUTH_MAGIC = b"LSTRUTH1"
TRUTH_DTYPE = np.dtype(
    [
        ("t_s", "<f8"),
        ("sysid", "<u2"),
        ("east_m", "<f8"),
        ("north_m", "<f8"),
        ("up_m", "<f4"),
        ("speed_m_s", "<f4"),
        ("course_rad", "<f4"),
        ("lat_accel_m_s2", "<f4"),
        ("mode", "<u1"),
        ("failsafe", "<u1"),
    ]
)


class TruthLog:
    def __init__(self, path: Path, header: dict[str, Any]) -> None:
        self.path = path
        self._file: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed in close()
        meta = dict(header, fields=[list(f) for f in TRUTH_DTYPE.descr])
        blob = json.dumps(meta, sort_keys=True).encode()
        self._file.write(TRUTH_MAGIC + struct.pack("<I", len(blob)) + blob)

    def write(self, records: NDArray[np.void]) -> None:
        self._file.write(records.tobytes())

    def flush(self) -> None:
        if not self._file.closed:
            self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()


def read_truth(path: str | Path) -> tuple[dict[str, Any], NDArray[np.void]]:
    """Header and all records of a truth log (a truncated last record is dropped)."""
    data = Path(path).read_bytes()
    if not data.startswith(TRUTH_MAGIC):
        raise ValueError(f"{path}: not a truth log (no {TRUTH_MAGIC!r} magic)")
    (n,) = struct.unpack_from("<I", data, len(TRUTH_MAGIC))
    start = len(TRUTH_MAGIC) + 4
    header = json.loads(data[start : start + n])
    body = data[start + n :]
    usable = len(body) - len(body) % TRUTH_DTYPE.itemsize
    return header, np.frombuffer(body[:usable], dtype=TRUTH_DTYPE)


class TLog:
    def __init__(self, path: Path) -> None:
        self.path = path
        self._file: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed in close()

    def write(self, unix_time_us: int, packet: bytes) -> None:
        self._file.write(struct.pack(">Q", unix_time_us) + packet)

    def flush(self) -> None:
        if not self._file.closed:
            self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()
