"""Simulator scale: real-time factor and CPU use for 10, 100 and 1,000 vehicles.

Each size runs ``python -m sim`` (one UDP port per vehicle, 10 Hz telemetry) with a
ground-station sink on 127.0.0.1 that receives everything (``--out``), twice:
- free-running (speedup 1000): the achieved real-time factor, i.e. how much faster
  than real time the simulator can go;
- real time: the simulator's CPU use as a share of one core.
Prints medians of ``--repeat`` runs. No assertion: these machines are shared.

    python benchmarks/sim_scale.py [--repeat 3] [--sizes 10,100,1000]
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import threading
import time


class Sink:
    """Receives and counts every packet sent to it."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 24)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.packets = 0
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop:
            try:
                self.sock.recv(65536)
                self.packets += 1
            except TimeoutError:
                continue

    def close(self) -> None:
        self._stop = True
        self._thread.join()
        self.sock.close()


def run_once(count: int, duration_s: float, speedup: float) -> tuple[float, float, int]:
    """(real-time factor, simulator CPU seconds per simulated second, datagrams received;
    a datagram holds every packet a vehicle sends at one tick)."""
    sink = Sink()
    args = [
        sys.executable,
        "-m",
        "sim",
        "--count",
        str(count),
        "--spacing",
        "60",
        "--base-port",
        "0",
        "--telemetry-hz",
        "10",
        "--out",
        f"127.0.0.1:{sink.port}",
        "--duration",
        str(duration_s),
        "--speedup",
        str(speedup),
        "--param",
        "SIM_SP_TIMEOUT=0",
    ]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    # Start the clock when the simulator has printed its vehicles (sockets are open).
    for line in proc.stdout:
        if line.startswith("clock:"):
            break
    t0 = time.perf_counter()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.read() if proc.stderr else "simulator failed")
    time.sleep(0.3)
    sink.close()
    cpu = usage.ru_utime + usage.ru_stime
    return duration_s / wall, cpu / duration_s, sink.packets


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--sizes", default="10,100,1000")
    ns = ap.parse_args()
    print(
        f"{'vehicles':>8} {'max RT factor':>14} {'CPU at 1x (core %)':>19} "
        f"{'datagrams/s at 1x':>18}"
    )
    for count in (int(s) for s in ns.sizes.split(",")):
        fast = [run_once(count, 20.0, 1000.0)[0] for _ in range(ns.repeat)]
        real = [run_once(count, 10.0, 1.0) for _ in range(ns.repeat)]
        cpu = statistics.median(r[1] for r in real) * 100
        pps = statistics.median(r[2] for r in real) / 10.0
        print(f"{count:>8} {statistics.median(fast):>14.1f} {cpu:>19.1f} {pps:>18.0f}")


if __name__ == "__main__":
    sys.exit(main())
