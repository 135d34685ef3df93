"""The simulator runs each run of plain ticks (nothing due but the dynamics and position
fixes) in one compiled call (``Simulator._ticks_batched``). It must give what ticking
one by one gives, to the bit: the fixes and their stamps, the other messages in their
order, the closest approach and the final state, through setpoints, the setpoint
failsafe's hold and circling, and mode changes; in process (the messages handed over
unpacked) and behind ports (every datagram, its bytes and its order, signed or not, the
truth log and the telemetry log)."""

from __future__ import annotations

import math
import random
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.edge import UNREAD_STREAMS
from mavcodec.signing import SigningKey
from sim.autopilot import VehicleInit
from sim.clock import ClockMode
from sim.geo import Origin
from sim.mavlink_vehicle import FleetMavlink
from sim.network import Port
from sim.server import SimConfig, Simulator
from transport import SteppedClock
from transport.loopback import LoopbackEnd, loopback_pair


class Recorder:
    """A ``DirectSink`` that keeps everything, one entry per fix row."""

    def __init__(self) -> None:
        self.log: list[tuple[Any, ...]] = []
        self.fast_calls = 0

    def fast(self, msg_id: int, idx: np.ndarray, payload: np.ndarray) -> None:
        self.fast_calls += 1
        for i, row in zip(idx.tolist(), payload, strict=True):
            self.log.append(("fast", msg_id, i, row.tobytes()))

    def message(self, i: int, msg: Any) -> None:
        self.log.append(("message", i, msg.get_type(), repr(sorted(msg.to_dict().items()))))

    def ack(self, i: int, command: int, result: int) -> None:
        self.log.append(("ack", i, command, result))


def _fly(
    seed: int,
    batched: bool,
    monkeypatch: pytest.MonkeyPatch,
    ports_dir: Path | None = None,
    tlog: bool = True,
) -> dict[str, Any]:
    """One seeded fleet's flight, in process or (``ports_dir``: its logs' folder)
    behind loopback ports: one for the fleet or one a vehicle, signed or not, by seed;
    ``tlog`` False: without a telemetry log."""
    rng = random.Random(seed)
    n = rng.randint(2, 9)
    if ports_dir is not None and seed % 2:
        n += 10  # a fleet on one port: several fixes a tick share its datagrams
    vehicles = [
        VehicleInit(
            i + 1,
            rng.uniform(-800.0, 800.0),
            rng.uniform(-800.0, 800.0),
            0.0,
            rng.uniform(16.0, 30.0),
            rng.uniform(0.0, 360.0),
        )
        for i in range(n)
    ]
    cfg = SimConfig(
        vehicles=vehicles,
        origin=Origin(rng.uniform(-60, 60), rng.uniform(-170, 170), 100.0),
        mode=ClockMode.LOCKSTEP,
        frame_s=0.1,
        closest_until_s=rng.uniform(5.0, 40.0),
        params={"SIM_SP_TIMEOUT": 2.0, "SIM_SP_HOLD": 3.0},
    )
    ends: list[LoopbackEnd] = []
    ports: list[Port] = []
    if ports_dir is not None:
        name = "batched" if batched else "one_by_one"
        cfg.truth_path = ports_dir / f"{name}.truth"
        cfg.tlog_path = ports_dir / f"{name}.tlog" if tlog else None
        if seed % 3 == 0:
            cfg.signing_key = SigningKey.from_passphrase(f"seed {seed}")
        groups = [list(range(n))] if seed % 2 else [[i] for i in range(n)]
        for k, group in enumerate(groups):
            station_end, sim_end = loopback_pair(f"loopback:{k}")
            ends.append(station_end)
            ports.append(Port(sim_end, group))
    datagrams: list[tuple[int, bytes]] = []
    with monkeypatch.context() as m:
        if not batched:
            m.setattr(Simulator, "_plain_ticks", lambda self, most: 0)
        sink = Recorder()
        sim = Simulator(cfg, ports, wall=SteppedClock(), direct=None if ports else sink)
        commanded = set(rng.sample(range(n), rng.randint(1, n)))
        quiet_from = rng.uniform(5.0, 20.0)  # then no setpoints: hold, then circling
        with sim:
            sim.begin()
            for frame in range(400):
                t = frame * 0.1
                if frame in (0, 150):  # as the station does: the streams it does not read off
                    for i in range(n):  # (some slow ones left on, some back on later)
                        for msg_id in UNREAD_STREAMS:
                            if frame == 0 or rng.random() < 0.1:
                                off = -1.0 if frame == 0 and rng.random() < 0.95 else 0.0
                                msg = M.MAVLink_command_long_message(
                                    i + 1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                    msg_id, off, 0, 0, 0, 0, 0,
                                )  # fmt: skip
                                sim.mav.handle(msg, {i + 1: [i]})
                for i in sorted(commanded):
                    if t > quiet_from and i % 2 == 0:
                        continue
                    sid = i + 1
                    heading = (rng.uniform(0.0, 360.0) if frame % 37 == 0 else 90.0 + i) % 360
                    for cmd, p2, p3 in (
                        (M.MAV_CMD_GUIDED_CHANGE_HEADING, heading, rng.uniform(0.0, 6.0)),
                        (M.MAV_CMD_GUIDED_CHANGE_SPEED, rng.uniform(16.0, 30.0), 0.0),
                    ):
                        msg = M.MAVLink_command_long_message(sid, 1, cmd, 0, 0, p2, p3, 0, 0, 0, 0)
                        sim.mav.handle(msg, {sid: [i]})
                sim.advance_frame()
                for k, end in enumerate(ends):
                    datagrams.extend((k, dg.data) for dg in end.receive())
        st = sim.fleet.state
        logs = {}
        if ports_dir is not None:
            assert cfg.truth_path is not None
            logs = {"truth": cfg.truth_path.read_bytes()}
            if cfg.tlog_path is not None:
                logs["tlog"] = cfg.tlog_path.read_bytes()
        return {
            **logs,
            "datagrams": datagrams,
            "packets_out": sim.packets_out,
            "log": sink.log,
            "fast_calls": sink.fast_calls,
            "closest": sim.closest,
            "state": [a.tobytes() for a in (st.east_m, st.north_m, st.speed_m_s, st.course_rad)],
            "lat_accel": st.lat_accel_m_s2.tobytes(),
            "mode": sim.fleet.mode.tolist(),
            "failsafe": sim.fleet.failsafe.tolist(),
            "events": list(sim.events),
            "ticks": sim.clock.ticks,
        }


@pytest.mark.parametrize("seed", range(6))
def test_batched_ticks_give_the_tick_by_tick_bits(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    one_by_one = _fly(seed, batched=False, monkeypatch=monkeypatch)
    batched = _fly(seed, batched=True, monkeypatch=monkeypatch)
    assert batched["fast_calls"] < one_by_one["fast_calls"]  # the batch path was taken
    assert any(f != 0 for f in one_by_one["failsafe"])  # the failsafe path was too
    assert one_by_one["closest"] is not None and math.isfinite(one_by_one["closest"][0])
    for key in one_by_one:
        if key != "fast_calls":
            assert batched[key] == one_by_one[key], key


@pytest.mark.parametrize("seed", range(6))
def test_batched_ticks_behind_ports_send_the_same_datagrams(
    seed: int, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    one_by_one = _fly(seed, batched=False, monkeypatch=monkeypatch, ports_dir=tmp_path)
    calls: list[int] = []
    batch = Simulator._ticks_batched

    def counted(self: Simulator, k: int) -> None:
        calls.append(k)
        batch(self, k)

    monkeypatch.setattr(Simulator, "_ticks_batched", counted)
    batched = _fly(seed, batched=True, monkeypatch=monkeypatch, ports_dir=tmp_path)
    assert sum(calls) > one_by_one["ticks"] // 10  # the batch path was taken
    assert any(f != 0 for f in one_by_one["failsafe"])
    assert len(one_by_one["datagrams"]) > 1000 and one_by_one["truth"] and one_by_one["tlog"]
    for key in one_by_one:
        assert batched[key] == one_by_one[key], key


@pytest.mark.parametrize("seed", [1, 5, 9])
def test_a_fleet_on_one_port_sends_the_same_datagrams_from_one_list(
    seed: int, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """Without a telemetry log, a batched tick's packets for a fleet on one port are
    made as one list (``FleetMavlink.batch_packets``): the same datagrams, byte for
    byte, as the tick-by-tick run's, with the same sequence numbers and signatures."""
    one_by_one = _fly(seed, batched=False, monkeypatch=monkeypatch, ports_dir=tmp_path, tlog=False)
    runs: list[tuple[int, int]] = []
    packets = FleetMavlink.batch_packets

    def counted(self: FleetMavlink, beats: np.ndarray, fixes: np.ndarray, rows: np.ndarray) -> Any:
        runs.append((beats.size, fixes.size))
        return packets(self, beats, fixes, rows)

    monkeypatch.setattr(FleetMavlink, "batch_packets", counted)
    batched = _fly(seed, batched=True, monkeypatch=monkeypatch, ports_dir=tmp_path, tlog=False)
    # Ticks with HEARTBEATs and fixes, both of some vehicles and of others, were sent so.
    assert any(b and f for b, f in runs) and len(runs) > 100
    assert len(one_by_one["datagrams"]) > 1000 and "tlog" not in one_by_one
    for key in one_by_one:
        assert batched[key] == one_by_one[key], key


@pytest.mark.parametrize("loop", ["in-process", "loopback"])
def test_ticks_with_heartbeats_due_run_batched(loop: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A tick whose only other message is a HEARTBEAT (the station turns the rest off)
    runs in the batch: in process its heartbeats are handed over before its fixes;
    behind ports its packets (each vehicle's HEARTBEAT, then its fix) leave in that
    tick's datagrams. Case 1 ticks one by one only where a command or the failsafe
    check needs it. (That the batch gives the tick-by-tick bits and datagrams: the
    tests above, whose fleets have heartbeats.)"""
    from bridge.runner import Loop, RunOptions, run_scenario
    from bridge.scenario import load_scenario

    beats: list[int] = []
    single: list[int] = []
    deliver, outbox, tick = (
        FleetMavlink.deliver_heartbeats,
        FleetMavlink.batch_outbox,
        Simulator._tick,
    )

    def counted_beats(self: FleetMavlink, idx: np.ndarray) -> None:
        beats.append(idx.size)
        deliver(self, idx)

    def counted_outbox(
        self: FleetMavlink, heartbeats: np.ndarray, positions: np.ndarray, rows: np.ndarray
    ) -> dict[int, list[bytes]]:
        beats.append(heartbeats.size)
        return outbox(self, heartbeats, positions, rows)

    def counted_tick(self: Simulator) -> None:
        single.append(1)
        tick(self)

    monkeypatch.setattr(FleetMavlink, "deliver_heartbeats", counted_beats)
    monkeypatch.setattr(FleetMavlink, "batch_outbox", counted_outbox)
    monkeypatch.setattr(Simulator, "_tick", counted_tick)
    root = Path(__file__).resolve().parent.parent
    sc = load_scenario(root / "scenarios" / "paper_case1.yaml")
    assert run_scenario(sc, RunOptions(loop=Loop(loop), quiet=True)).ok
    assert sum(beats) >= 7 * 50  # each vehicle's 1 Hz heartbeat, nearly all batched
    assert len(single) < 60  # of 3,000 ticks


@pytest.mark.parametrize("tick_s", [0.02, 0.01, 1 / 60, 0.0123, 0.1])
def test_the_clock_gives_a_runs_times_and_stamps_as_tick_by_tick(tick_s: float) -> None:
    """A batched run takes its ticks' times and ``time_boot_ms`` stamps from the clock
    as arrays (``SimClock.t_at_ticks``, ``boot_ms_at_ticks``); they are the floats and
    integers the tick-by-tick methods give, halves rounded to even as ``round`` does and
    the stamps wrapped to 32 bits as MAVLink carries them (49.7 days at 50 Hz)."""
    from sim.clock import SimClock

    clock = SimClock(tick_s, ClockMode.LOCKSTEP)
    wrap = round(2**32 / 1000.0 / tick_s)
    for first in (0, 1, 98_765, 3_000_001, wrap - 20_000):
        count = 40_000
        ticks = range(first, first + count)
        stamps = clock.boot_ms_at_ticks(first, count)
        assert stamps.tolist() == [clock.boot_ms_at(t) & 0xFFFFFFFF for t in ticks]
        assert clock.t_at_ticks(first, count).tolist() == [clock.t_at(t) for t in ticks]
    assert stamps.min() < 1_000 and stamps.max() > 2**32 - 1_000  # across the wrap
