"""What goes in one datagram: packets coalesced in order and never split, a tick of a
fleet's telemetry as few datagrams per port with the lockstep marker after them, and
an ACK at once."""

from __future__ import annotations

import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.edge import command_long
from bridge.links import Link
from mavcodec import FrameReader
from sim.autopilot import VehicleInit
from sim.clock import ClockMode
from sim.geo import Origin
from sim.network import Port
from sim.server import SimConfig, Simulator
from transport import DATAGRAM_BYTES, LoopbackEnd, SteppedClock, coalesce, loopback_pair


@pytest.mark.parametrize("seed", range(20))
def test_coalesce_keeps_order_never_splits_and_fills_each_datagram(seed: int) -> None:
    rng = random.Random(seed)
    limit = rng.choice([64, 300, DATAGRAM_BYTES])
    packets = [
        bytes([k % 256]) * rng.choice([1, 12, 40, 280, limit, limit + 7])
        for k in range(rng.randint(0, 60))
    ]
    out = coalesce(packets, limit)
    assert b"".join(out) == b"".join(packets)
    # Every datagram is whole packets, and over the limit only as one packet alone.
    rest = list(packets)
    for k, datagram in enumerate(out):
        taken: list[bytes] = []
        while rest and sum(map(len, taken)) < len(datagram):
            taken.append(rest.pop(0))
        assert b"".join(taken) == datagram
        assert len(datagram) <= limit or len(taken) == 1
        if k + 1 < len(out):  # greedy: the next packet did not fit
            assert len(datagram) + len(rest[0]) > limit
    assert not rest
    assert coalesce([]) == []


def _sim(count: int) -> tuple[Simulator, LoopbackEnd]:
    cfg = SimConfig(
        vehicles=[VehicleInit(k + 1, 60.0 * k, 0.0, 100.0, 25.0, 90.0) for k in range(count)],
        origin=Origin(21.25, 81.63, 100.0),
        mode=ClockMode.LOCKSTEP,
        single_port=True,
    )
    station_end, vehicle_end = loopback_pair("loopback:fleet")
    sim = Simulator(cfg, [Port(vehicle_end, list(range(count)))], wall=SteppedClock())
    return sim, station_end


def test_a_fleets_tick_of_telemetry_leaves_as_few_datagrams_as_fit_the_marker_after() -> None:
    count = 120
    sim, station_end = _sim(count)
    reader = FrameReader()
    with sim:
        sim.begin()
        station_end.receive()
        sim.advance_frame()
        sim.send_marker()
        got = station_end.receive()
    frames = [reader.frames(d.data) for d in got]
    fixes = [f for fs in frames for f in fs if f.msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT]
    # 10 Hz telemetry: one fix per vehicle per 0.1 s frame, all of them delivered ...
    assert sorted(f.sysid for f in fixes) == list(range(1, count + 1))
    assert reader.bad_frames == 0
    # ... in datagrams of whole frames under the limit, far fewer than one per vehicle:
    assert all(len(d.data) <= DATAGRAM_BYTES for d in got)
    assert len(got) - 1 < count // 4
    # The marker is a datagram of its own, after everything else.
    assert [f.msg_id for f in frames[-1]] == [M.MAVLINK_MSG_ID_TIMESYNC]
    assert all(f.msg_id != M.MAVLINK_MSG_ID_TIMESYNC for fs in frames[:-1] for f in fs)


def test_a_command_is_answered_at_once_in_a_datagram_of_its_own() -> None:
    """Only telemetry is coalesced: an ACK leaves when the command is handled."""
    sim, station_end = _sim(30)
    link = Link(station_end)
    reader = FrameReader()
    with sim:
        sim.begin()
        station_end.receive()
        link.send(command_long(7, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 22.0, 0))
        sim.drain()
        (ack,) = station_end.receive()
    (frame,) = reader.frames(ack.data)
    assert frame.msg_id == M.MAVLINK_MSG_ID_COMMAND_ACK and frame.sysid == 7
