"""Hostile input: the simulator survives malformed and absurd datagrams and keeps
serving; a simulator that dies is never reported ok."""

from __future__ import annotations

import io
import math
import random
import threading
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.runner import RunOptions, run_scenario
from bridge.scenario import load_scenario
from mavcodec import FrameReader
from sim.autopilot import VehicleInit
from sim.clock import ClockMode
from sim.geo import Origin
from sim.network import Port
from sim.server import SimConfig, Simulator
from transport import SteppedClock, loopback_pair

ROOT = Path(__file__).resolve().parent.parent
NAN, INF = math.nan, math.inf


def _pack(msg: object, sysid: int = 255) -> bytes:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=190)
    out: bytes = msg.pack(mav)  # type: ignore[attr-defined]
    return out


def _absurd() -> list[bytes]:
    """One datagram each: the cases a hostile tester sends."""
    cmds = [
        (M.MAV_CMD_GUIDED_CHANGE_SPEED, (0, NAN, 0)),
        (M.MAV_CMD_GUIDED_CHANGE_SPEED, (NAN, 25, 0)),
        (M.MAV_CMD_GUIDED_CHANGE_SPEED, (0, INF, 0)),
        (M.MAV_CMD_GUIDED_CHANGE_SPEED, (0, 1e30, 1e30)),
        (M.MAV_CMD_GUIDED_CHANGE_HEADING, (NAN, 90, 5)),
        (M.MAV_CMD_GUIDED_CHANGE_HEADING, (0, NAN, 5)),
        (M.MAV_CMD_GUIDED_CHANGE_HEADING, (0, 90, -INF)),
        (M.MAV_CMD_DO_CHANGE_SPEED, (NAN, 20, 0)),
        (M.MAV_CMD_DO_SET_MODE, (NAN, 15, 0)),
        (M.MAV_CMD_DO_SET_MODE, (1, 1e30, 0)),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (NAN, 1e6, 0)),
        (M.MAV_CMD_SET_MESSAGE_INTERVAL, (33, 1e30, 0)),
        (M.MAV_CMD_REQUEST_MESSAGE, (1e30, 0, 0)),
        (M.MAV_CMD_COMPONENT_ARM_DISARM, (NAN, NAN, 0)),
    ]
    out = [_pack(M.MAVLink_command_long_message(1, 1, c, 0, *p, 0, 0, 0, 0)) for c, p in cmds]
    out += [
        _pack(
            M.MAVLink_command_int_message(
                1, 1, 0, M.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, NAN, x, y, z
            )
        )
        for x, y, z in [
            (900000000, 0, 100),
            (0, 1800000000, 100),
            (2147483647, -2147483648, 1e30),
            (212500000, 816300000, NAN),
            (0, 0, 100),
        ]
    ]
    out += [
        _pack(
            M.MAVLink_set_position_target_local_ned_message(
                0, 1, 1, 1, 0, 0, 0, 0, NAN, 1.0, 0, 0, 0, 0, 0, 0
            )
        ),
        _pack(M.MAVLink_param_set_message(1, 1, b"AIRSPEED_MIN", NAN, 9)),
        _pack(M.MAVLink_param_set_message(1, 1, b"WP_LOITER_RAD", 1e30, 9)),
        _pack(M.MAVLink_set_mode_message(1, 1, 99999)),
        _pack(M.MAVLink_request_data_stream_message(1, 1, 0, 65535, 1)),
        _pack(M.MAVLink_timesync_message(0, 2**62)),
        _pack(M.MAVLink_file_transfer_protocol_message(0, 1, 1, [0] * 251)),
    ]
    return out


def test_the_simulator_survives_garbage_and_absurd_commands_and_keeps_serving() -> None:
    cfg = SimConfig(
        vehicles=[VehicleInit(1, 0.0, 0.0, 100.0, 25.0, 90.0)],
        origin=Origin(21.25, 81.63, 100.0),
        mode=ClockMode.LOCKSTEP,
    )
    gcs, vehicle_end = loopback_pair("loopback:1")
    log = io.StringIO()
    sim = Simulator(cfg, [Port(vehicle_end, [0])], log=log, wall=SteppedClock())
    rng = random.Random(11)
    good = _pack(
        M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 22.0, 0, 0, 0, 0, 0
        )
    )
    with sim:
        sim.begin()
        datagrams = _absurd()
        for _ in range(3000):
            kind = rng.random()
            if kind < 0.3:  # random bytes
                datagrams.append(bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 300))))
            elif kind < 0.6:  # a valid frame with bytes flipped
                raw = bytearray(rng.choice(datagrams[:20] or [good]))
                for _ in range(rng.randint(1, 4)):
                    raw[rng.randrange(len(raw))] = rng.getrandbits(8)
                datagrams.append(bytes(raw))
            else:  # a valid command with random parameters
                c = rng.choice([43000, 43002, 178, 176, 192, 511, 512, 400, 410, 520])
                p = [
                    rng.choice([NAN, INF, -INF, 1e30, -1e30, 0.0, rng.uniform(-1e4, 1e4)])
                    for _ in range(7)
                ]
                datagrams.append(_pack(M.MAVLink_command_long_message(1, 1, c, 0, *p)))
        for k, dg in enumerate(datagrams):
            gcs.send(dg)
            if k % 50 == 0:
                sim.advance_frame()
        sim.advance_frame()
        # Still alive and serving: a valid command is accepted and telemetry flows.
        reader = FrameReader()
        for _ in range(3):
            gcs.receive()
        gcs.send(good)
        sim.advance_frame()
        got = [m for dg in gcs.receive() for m in reader.datagram(dg.data)]
        acks = [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == 43000]
        assert acks and acks[-1].result == M.MAV_RESULT_ACCEPTED
        assert any(m.get_type() == "GLOBAL_POSITION_INT" for m in got)
        st = sim.fleet.state
        for a in (st.east_m, st.north_m, st.up_m, st.speed_m_s, st.course_rad):
            assert np.all(np.isfinite(a))
        assert 15.0 <= float(sim.fleet.target_speed[0]) <= 35.0


@pytest.mark.slow
def test_a_simulator_killed_mid_run_is_never_reported_ok() -> None:
    import psutil

    sc = load_scenario(ROOT / "scenarios" / "paper_case1.yaml")
    me = psutil.Process()

    def kill_the_simulator() -> None:
        # Mid-run: once the simulator has its UDP ports (it has started, and the station
        # is about to fly with it), and a second later; not while it is still starting
        # (a loaded machine can take over a second to import and load its kernels).
        for _ in range(400):
            kids = [p for p in me.children() if "sim" in " ".join(p.cmdline())]
            if kids and kids[0].net_connections(kind="udp"):
                threading.Event().wait(1.0)
                kids[0].kill()
                return
            threading.Event().wait(0.05)

    killer = threading.Thread(target=kill_the_simulator)
    killer.start()
    res = run_scenario(sc, RunOptions(lockstep=False, speedup=5.0, quiet=True))
    killer.join()
    assert not res.ok
    assert any("simulator" in p for p in res.results["problems"]), res.results["problems"]


def test_traffic_from_another_address_is_dropped_and_reported_once() -> None:
    """The station's link to a vehicle takes its vehicle's address only; the first
    datagram from elsewhere is an event."""
    import socket

    from bridge.station import MavlinkStation
    from transport import UdpClient, UdpServer
    from transport.connection import parse_connection

    sc = load_scenario(ROOT / "scenarios" / "paper_case1.yaml")
    vehicle = UdpServer(("127.0.0.1", 0))
    port = vehicle.sockets()[0].getsockname()[1]
    link = UdpClient(parse_connection(f"udpout:127.0.0.1:{port}"))
    gcs = MavlinkStation(
        sc, {v.id: link for v in sc.vehicles}, clock=SteppedClock(), log=io.StringIO()
    )
    try:
        link.send(b"hello")
        while not vehicle.receive():
            pass
        forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        hb = _pack(M.MAVLink_heartbeat_message(1, 3, 0, 15, 4, 3), sysid=1)
        for _ in range(3):
            forger.sendto(hb, link.sockets()[0].getsockname())
        for _ in range(200):
            gcs.poll(-1.0)
            if link.foreign_datagrams == 3:
                break
            threading.Event().wait(0.01)
        gcs.check_peers()
        gcs.check_peers()
        events = [e for e in gcs.station.report.events if e.event == "foreign_datagrams"]
        assert len(events) == 1 and not gcs.station.links[1].discovered
        forger.close()
    finally:
        gcs.close()
        vehicle.close()
