"""Fuzz the simulator and the ground station with hostile MAVLink frames
(``tests/fuzzframes.py``: valid frames with absurd fields, corrupted, truncated and glued
frames, MAVLink 1, random bytes) and print crashes, hangs and frames per second.

- ``sim``: into a simulator process over real UDP (``python -m sim``), 1000-frame
  batches; then a valid GUIDED + 43000 must be acknowledged within 1 s.
- ``sim-loopback``: into a simulator in this process over a loopback transport (the
  same parser and handlers, no sockets), a frame of simulated time per batch.
- ``station``: into the ground station (Case 1's scenario) over loopback: decoded,
  delivered and stepped a frame per batch; then a valid fix must be taken and its
  vehicle commanded.

A crash is an exception out of the loop (or a simulator process that exits), a hang a
batch that takes more than 1 s.

    python benchmarks/fuzz.py [--frames 1000000] [--target sim|sim-loopback|station|all]
"""

from __future__ import annotations

import argparse
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as M

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mavcodec import FrameReader  # noqa: E402
from tests.fuzzframes import (  # noqa: E402
    FROM_VEHICLE,
    TO_VEHICLE,
    RandomChooser,
    frame,
    fuzz_simulator,
    pack,
)
from tests.fuzzframes import fuzz_station as station_under_fuzz  # noqa: E402

BATCH = 1000
HANG_S = 1.0
GUIDED = pack(M.MAVLink_set_mode_message(1, 1, 15), 255)
SPEED = pack(
    M.MAVLink_command_long_message(1, 1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 22.0, 0, 0, 0, 0, 0),
    255,
)


def _report(name: str, frames: int, seconds: float, crashes: int, hangs: int, ok: str) -> None:
    print(
        f"{name:13s} {frames:>9,d} frames  {frames / seconds:>9,.0f} frames/s  "
        f"crashes {crashes}  hangs {hangs}  afterwards: {ok}",
        flush=True,
    )


def fuzz_sim_udp(frames: int, seed: int) -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim", "--base-port", "0", "--count", "2", "--speedup", "4"],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        cwd=ROOT,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()  # "vehicle 1: udp:127.0.0.1:PORT"
    port = int(line.rsplit(":", 1)[1])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    addr = ("127.0.0.1", port)
    c = RandomChooser(random.Random(seed))
    crashes = hangs = sent = 0
    t0 = time.perf_counter()
    while sent < frames:
        b0 = time.perf_counter()
        for _ in range(BATCH):
            try:
                sock.sendto(frame(c, TO_VEHICLE, [255, 1, 2, 0, 77]), addr)
            except (BlockingIOError, OSError):
                time.sleep(0.001)
        sent += BATCH
        while True:  # keep the socket's inbox drained
            try:
                sock.recv(65536)
            except (BlockingIOError, OSError):
                break
        if time.perf_counter() - b0 > HANG_S:
            hangs += 1
        if proc.poll() is not None:
            crashes += 1
            break
    seconds = time.perf_counter() - t0
    ok = _answers_udp(sock, addr) if proc.poll() is None else "the simulator exited"
    proc.terminate()
    proc.wait(timeout=10)
    _report("sim (UDP)", sent, seconds, crashes, hangs, ok)


def _answers_udp(sock: socket.socket, addr: tuple[str, int]) -> str:
    time.sleep(0.2)
    while True:
        try:
            sock.recv(65536)
        except (BlockingIOError, OSError):
            break
    t0 = time.perf_counter()
    sock.sendto(GUIDED, addr)
    sock.sendto(SPEED, addr)
    reader = FrameReader()
    while time.perf_counter() - t0 < 1.0:
        try:
            data = sock.recv(65536)
        except (BlockingIOError, OSError):
            time.sleep(0.001)
            continue
        for m in reader.datagram(data):
            if m.get_type() == "COMMAND_ACK" and m.command == 43000:
                took = time.perf_counter() - t0
                return f"43000 result {m.result} in {took * 1000:.0f} ms"
    return "NO ANSWER within 1 s"


def fuzz_sim_loopback(frames: int, seed: int) -> None:
    gcs, sim, _ = fuzz_simulator()
    c = RandomChooser(random.Random(seed))
    crashes = hangs = sent = 0
    t0 = time.perf_counter()
    with sim:
        sim.begin()
        while sent < frames:
            b0 = time.perf_counter()
            for _ in range(BATCH):
                gcs.send(frame(c, TO_VEHICLE, [255, 1, 2, 0, 77]))
            sent += BATCH
            try:
                sim.advance_frame()
            except Exception as exc:
                crashes += 1
                print(f"  crash: {type(exc).__name__}: {exc}")
            gcs.receive()
            if time.perf_counter() - b0 > HANG_S:
                hangs += 1
        seconds = time.perf_counter() - t0
        gcs.send(GUIDED)
        gcs.send(SPEED)
        sim.advance_frame()
        reader = FrameReader()
        acks = [
            m
            for dg in gcs.receive()
            for m in reader.datagram(dg.data)
            if m.get_type() == "COMMAND_ACK" and m.command == 43000
        ]
        ok = f"43000 result {acks[-1].result} next frame" if acks else "NO ANSWER"
    _report("sim (loopback)", sent, seconds, crashes, hangs, ok)


def fuzz_station(frames: int, seed: int) -> None:
    vehicle, gcs, ids = station_under_fuzz()
    st = gcs.station
    c = RandomChooser(random.Random(seed))
    crashes = hangs = sent = 0
    t = 0.0
    t0 = time.perf_counter()
    while sent < frames:
        b0 = time.perf_counter()
        for _ in range(BATCH):
            vehicle.send(frame(c, FROM_VEHICLE, [*ids, 0, 255, 200]))
        sent += BATCH
        try:
            gcs.drain()
            st.step(t)
        except Exception as exc:
            crashes += 1
            print(f"  crash: {type(exc).__name__}: {exc}")
        t = round(t + 0.1, 9)
        vehicle.receive()
        if time.perf_counter() - b0 > HANG_S:
            hangs += 1
    seconds = time.perf_counter() - t0
    # Afterwards: a valid GUIDED heartbeat and fix from vehicle 1 are taken and it is
    # commanded in the next frame.
    fix_t = round(t + 0.5, 1)
    st.step(fix_t - 0.5)
    hb = M.MAVLink_heartbeat_message(
        M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 15, 4, 3
    )
    gpi = M.MAVLink_global_position_int_message(
        int(fix_t * 1000), 212_600_000, 816_300_000, 100_000, 0, 0, 2500, 0, 9000
    )
    vehicle.receive()
    vehicle.send(pack(hb, 1))
    vehicle.send(pack(gpi, 1))
    gcs.drain()
    taken = st.links[1].fix is not None and st.links[1].fix.t_s == fix_t
    st.step(fix_t)
    reader = FrameReader()
    cmds = [
        m
        for dg in vehicle.receive()
        for m in reader.datagram(dg.data)
        if m.get_type() == "COMMAND_LONG" and m.target_system == 1
    ]
    ok = f"fix taken {taken}, vehicle 1 commanded {bool(cmds)}"
    refused = st.report.markers_refused
    _report("station", sent, seconds, crashes, hangs, ok + f" (markers refused {refused})")
    gcs.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--target", choices=("sim", "sim-loopback", "station", "all"), default="all")
    ns = ap.parse_args()
    if ns.target in ("sim", "all"):
        fuzz_sim_udp(ns.frames, ns.seed)
    if ns.target in ("sim-loopback", "all"):
        fuzz_sim_loopback(ns.frames, ns.seed)
    if ns.target in ("station", "all"):
        fuzz_station(ns.frames, ns.seed)


if __name__ == "__main__":
    main()
