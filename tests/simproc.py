"""Start the simulator as a real process for integration tests, and stop it."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass


@dataclass
class SimProcess:
    proc: subprocess.Popen[str]
    connections: dict[int, str]

    def port(self, sysid: int) -> int:
        return int(self.connections[sysid].rsplit(":", 1)[1])


@contextmanager
def running_sim(args: Sequence[str], count: int, timeout_s: float = 20.0) -> Iterator[SimProcess]:
    """``python -m sim ARGS`` until it has printed ``count`` connection strings."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    conns: dict[int, str] = {}
    deadline = time.monotonic() + timeout_s
    try:
        assert proc.stdout is not None
        while len(conns) < count:
            if time.monotonic() > deadline or proc.poll() is not None:
                err = proc.stderr.read() if proc.stderr and proc.poll() is not None else ""
                raise RuntimeError(f"simulator did not start: {err}")
            line = proc.stdout.readline()
            m = re.match(r"vehicle (\d+): (\S+)", line)
            if m:
                conns[int(m.group(1))] = m.group(2)
        yield SimProcess(proc, conns)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()
