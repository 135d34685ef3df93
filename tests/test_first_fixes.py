"""At t = 0 the station has heard every simulated vehicle: the simulator sends every
vehicle's position as it starts, not only the fifth whose 10 Hz fix falls on the first
50 Hz tick (``Simulator.begin``), as a fleet already streaming would have. Without it
the station commanded four in five vehicles a frame late, and a pair that a campaign
draw started closing at the limit it allows lost that frame's closing too."""

from __future__ import annotations

import io
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.in_process import fly_in_process
from bridge.scenario import load_scenario
from bridge.station import Station
from sim.autopilot import VehicleInit
from sim.clock import ClockMode
from sim.geo import Origin
from sim.network import Port
from sim.server import SimConfig, Simulator
from tests.test_sim_batched_ticks import Recorder
from transport import SteppedClock
from transport.loopback import loopback_pair

POSITION = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT


def _config(n: int) -> SimConfig:
    vehicles = [VehicleInit(i + 1, 60.0 * i, -40.0 * i, 0.0, 20.0 + i, 90.0) for i in range(n)]
    return SimConfig(
        vehicles=vehicles,
        origin=Origin(47.4, 8.5, 400.0),
        mode=ClockMode.LOCKSTEP,
        frame_s=0.1,
    )


def _fixes(sim: Simulator, log: list[tuple[Any, ...]]) -> list[tuple[int, int]]:
    """(vehicle, time_boot_ms) of the position rows a ``Recorder`` kept."""
    dtype = sim.mav.position_rows(0).dtype
    rows = [e for e in log if e[0] == "fast" and e[1] == POSITION]
    return [(e[2], int(np.frombuffer(e[3], dtype)["time_boot_ms"][0])) for e in rows]


def test_every_vehicle_sends_its_first_fix_at_t0_and_then_keeps_its_phase() -> None:
    n = 12
    sink = Recorder()
    sim = Simulator(_config(n), [], wall=SteppedClock(), direct=sink)
    with sim:
        sim.begin()
        at_start = _fixes(sim, sink.log)
        assert sorted(i for i, _ in at_start) == list(range(n))  # each once
        assert {ms for _, ms in at_start} == {0}
        sink.log.clear()
        sim.advance_frame()  # ticks 1-5: each vehicle's next fix, on its own phase
        first_frame = _fixes(sim, sink.log)
    assert sorted(i for i, _ in first_frame) == list(range(n))
    for i, ms in first_frame:
        assert ms == 20 * (i % 5 or 5)  # vehicle i's phase: tick i mod 5 (the 5th: tick 5)


def test_behind_ports_every_vehicle_port_carries_a_fix_at_t0() -> None:
    n = 6
    ends, ports = [], []
    for i in range(n):
        station_end, sim_end = loopback_pair(f"loopback:{i}")
        ends.append(station_end)
        ports.append(Port(sim_end, [i]))
    sim = Simulator(_config(n), ports, wall=SteppedClock())
    mav = M.MAVLink(None)
    with sim:
        sim.begin()
        for i, end in enumerate(ends):
            msgs = [m for dg in end.receive() for m in mav.parse_buffer(dg.data) or []]
            fixes = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
            assert len(fixes) == 1, i
            assert fixes[0].time_boot_ms == 0 and fixes[0].get_srcSystem() == i + 1


def test_the_first_guidance_step_commands_every_simulated_vehicle() -> None:
    sc = load_scenario("scenarios/paper_case1.yaml")
    first: list[set[int]] = []

    def on_step(station: Station) -> None:
        if not first:
            first.append(set(station.fleet))

    run = fly_in_process(sc, log=io.StringIO(), on_step=on_step)
    assert first == [{v.id for v in sc.vehicles}]
    for sid, commander in run.station.commanders.items():
        assert commander.sent > 0, sid
