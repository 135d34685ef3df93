"""The operator service's audit log: one JSON object per line, appended, flushed and
synced to disk as it is written, so that a crash loses nothing already answered."""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from typing import Any

from bridge.clock import wall_unix_s


class AuditLog:
    """Append-only JSON lines: every operator command with its answer, every decision,
    refusal and event. Each line carries ``wall_unix_s`` (when it was written) and
    ``record`` (what it is: command, decision, event, refusal, service_started, ...)
    beside the record's own fields (the service time ``t_s`` among them)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file = path.open("a", encoding="utf-8")
        self._lock = threading.Lock()
        self.lines = 0

    def write(self, record: str, fields: dict[str, Any] | None = None) -> None:
        line = json.dumps(
            {**(fields or {}), "wall_unix_s": round(wall_unix_s(), 3), "record": record}
        )
        with self._lock:
            if self._file.closed:
                return
            self._file.write(line + "\n")
            self._file.flush()
            os.fsync(self._file.fileno())
            self.lines += 1

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.close()


def read_audit(path: Path) -> list[dict[str, Any]]:
    """The audit log's records (for tests and tools)."""
    out: list[dict[str, Any]] = []
    with path.open(encoding="utf-8") as f:
        for line in f:
            if line.strip():
                out.append(json.loads(line))
    return out
