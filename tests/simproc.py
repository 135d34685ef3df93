"""Start the simulator as a real process for integration tests, and stop it."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import IO


@dataclass
class SimProcess:
    proc: subprocess.Popen[str]
    connections: dict[int, str]
    err_file: IO[str]
    """The simulator's stderr (a file: see ``running_sim``)."""

    def stderr(self) -> str:
        """What the simulator has written to stderr so far."""
        self.err_file.flush()
        self.err_file.seek(0)
        return self.err_file.read()

    def port(self, sysid: int) -> int:
        return int(self.connections[sysid].rsplit(":", 1)[1])


@contextmanager
def running_sim(args: Sequence[str], count: int, timeout_s: float = 20.0) -> Iterator[SimProcess]:
    """``python -m sim ARGS`` until it has printed ``count`` connection strings. Its
    diagnostics go to a file, as ``bridge.launch`` sends them: a pipe nobody reads
    during a test would fill and block the simulator (64 kB)."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    err_file = tempfile.TemporaryFile("w+")  # noqa: SIM115 (closed in the finally)
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim", *args],
        stdout=subprocess.PIPE,
        stderr=err_file,
        text=True,
        env=env,
    )
    conns: dict[int, str] = {}
    deadline = time.monotonic() + timeout_s
    try:
        assert proc.stdout is not None
        while len(conns) < count:
            if time.monotonic() > deadline or proc.poll() is not None:
                err_file.seek(0)
                err = err_file.read() if proc.poll() is not None else ""
                raise RuntimeError(f"simulator did not start: {err}")
            line = proc.stdout.readline()
            m = re.match(r"vehicle (\d+): (\S+)", line)
            if m:
                conns[int(m.group(1))] = m.group(2)
        yield SimProcess(proc, conns, err_file)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()
        err_file.close()
