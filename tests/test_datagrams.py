"""What goes in one datagram: packets coalesced in order and never split, a tick of a
fleet's telemetry as few datagrams per port with the lockstep marker after them (or a
whole frame's with its marker, ``frame_datagrams``), and an ACK at once."""

from __future__ import annotations

import io
import random
from collections.abc import Callable
from pathlib import Path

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


def _sim(count: int, frame_datagrams: bool = False) -> tuple[Simulator, LoopbackEnd]:
    cfg = SimConfig(
        vehicles=[VehicleInit(k + 1, 60.0 * k, 0.0, 100.0, 25.0, 90.0) for k in range(count)],
        origin=Origin(21.25, 81.63, 100.0),
        mode=ClockMode.LOCKSTEP,
        single_port=True,
        frame_datagrams=frame_datagrams,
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


@pytest.mark.parametrize("count", [3, 120])
def test_a_held_frame_leaves_as_it_fills_the_rest_with_its_marker(count: int) -> None:
    """``frame_datagrams``: what a frame sends is held, the ACK of a command and every
    tick's telemetry, but for each full datagram, which leaves at once (120 vehicles'
    streams: several kB a frame); the rest, the marker last, leaves with the marker. A
    small fleet's frame is one datagram (three vehicles with every stream on; Case 1's
    seven with the streams the station reads). Nothing is lost, nothing reordered."""
    sim, station_end = _sim(count, frame_datagrams=True)
    link = Link(station_end)
    reader = FrameReader()
    with sim:
        sim.begin()
        sim.send_marker()  # the first frame's: with the telemetry at t = 0
        station_end.receive()
        link.send(command_long(2, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 22.0, 0))
        sim.drain()
        early = station_end.receive()
        sim.advance_frame()
        early += station_end.receive()
        sim.send_marker()
        last = station_end.receive()
    assert len(last) == 1
    # What left early were full datagrams: the next packet did not fit.
    assert all(DATAGRAM_BYTES - 80 < len(d.data) <= DATAGRAM_BYTES for d in early)
    if count == 3:
        assert early == []
    else:
        assert len(early) >= 3
    frames = [f for d in [*early, *last] for f in reader.frames(d.data)]
    assert reader.bad_frames == 0
    kinds = [f.msg_id for f in frames]
    assert kinds[0] == M.MAVLINK_MSG_ID_COMMAND_ACK and frames[0].sysid == 2
    assert kinds[-1] == M.MAVLINK_MSG_ID_TIMESYNC and kinds.count(M.MAVLINK_MSG_ID_TIMESYNC) == 1
    fixes = [f.sysid for f in frames if f.msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT]
    assert sorted(fixes) == list(range(1, count + 1))  # the frame's five ticks of them


def test_a_held_frame_on_many_ports_sends_the_markers_port_last() -> None:
    """A port per vehicle: each port's frame in one datagram, the marker's port (the
    first vehicle's) after every other, so a station woken by the marker finds the
    whole frame there."""
    count = 6
    cfg = SimConfig(
        vehicles=[VehicleInit(k + 1, 60.0 * k, 0.0, 100.0, 25.0, 90.0) for k in range(count)],
        origin=Origin(21.25, 81.63, 100.0),
        mode=ClockMode.LOCKSTEP,
        frame_datagrams=True,
    )
    sent: list[int] = []  # the vehicle of each datagram, in the order they left
    ports, ends = [], []
    for k in range(count):
        station_end, vehicle_end = loopback_pair(f"loopback:{k + 1}")
        original = vehicle_end.send

        def logged(data: bytes, k: int = k, original: Callable[[bytes], None] = original) -> None:
            sent.append(k)
            original(data)

        vehicle_end.send = logged  # type: ignore[method-assign]
        ports.append(Port(vehicle_end, [k]))
        ends.append(station_end)
    sim = Simulator(cfg, ports, wall=SteppedClock())
    with sim:
        sim.begin()
        sim.send_marker()
        sent.clear()
        # The first vehicle's ACK is the frame's first packet held.
        Link(ends[0]).send(command_long(1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 22.0, 0))
        sim.drain()
        sim.advance_frame()
        assert sent == []
        sim.send_marker()
    assert sorted(sent) == list(range(count)) and sent[-1] == 0


def test_a_command_is_answered_at_once_in_a_datagram_of_its_own() -> None:
    """An ACK leaves when the read that brought its command is handled, not with the
    next tick's telemetry."""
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


def test_a_datagram_of_commands_is_answered_in_as_few_datagrams_in_order() -> None:
    """A fleet on one port: the ACKs to a datagram of 30 commands leave together when it
    is handled, coalesced, in the commands' order (not 30 datagrams); the ACKs to two
    datagrams read at once leave apart (a copy's ACK never rides with its twin's)."""
    sim, station_end = _sim(30)
    link = Link(station_end)
    reader = FrameReader()
    with sim:
        sim.begin()
        station_end.receive()
        link.hold()
        for sid in range(30, 0, -1):
            link.send(command_long(sid, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 22.0, 0))
        link.release()
        sim.drain()
        got = station_end.receive()
        for sid in (4, 5):
            link.send(command_long(sid, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 23.0, 0))
        sim.drain()
        apart = station_end.receive()
    acks = [f for d in got for f in reader.frames(d.data)]
    assert [f.msg_id for f in acks] == [M.MAVLINK_MSG_ID_COMMAND_ACK] * 30
    assert [f.sysid for f in acks] == list(range(30, 0, -1))
    assert len(got) == 1  # 30 ACKs of 13-20 bytes: one datagram
    assert [[f.sysid for f in reader.frames(d.data)] for d in apart] == [[4], [5]]


def test_a_held_link_sends_a_steps_commands_in_full_datagrams_then_the_rest() -> None:
    """``Link.hold``: what is sent is kept, but each full datagram leaves as it fills
    (the vehicles start on it while the station works on), and ``release`` sends the
    rest in one; the bytes and their order are those of sending one at a time."""
    commands = [
        command_long(k % 250 + 1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 20.0 + k / 100, 0)
        for k in range(100)
    ]
    singles_end, singles_peer = loopback_pair("loopback:singles")
    singles_link = Link(singles_end)
    for msg in commands:
        singles_link.send(msg)
    singles = [d.data for d in singles_peer.receive()]
    assert len(singles) == len(commands)

    held_end, held_peer = loopback_pair("loopback:held")
    link = Link(held_end)
    link.hold()
    datagrams: list[bytes] = []
    early: list[int] = []  # commands sent when each early datagram left
    for k, msg in enumerate(commands):
        link.send(msg)
        got = [d.data for d in held_peer.receive()]
        datagrams += got
        early += [k] * len(got)
    assert len(early) == 3 and early[0] < 40  # 100 commands of 44 bytes: 3 full ones
    link.release()
    datagrams += [d.data for d in held_peer.receive()]
    assert b"".join(datagrams) == b"".join(singles)
    assert len(datagrams) == -(-sum(map(len, singles)) // DATAGRAM_BYTES)
    assert all(len(d) <= DATAGRAM_BYTES for d in datagrams)
    # Released, the link sends each packet at once again.
    link.send(commands[0])
    assert len(held_peer.receive()) == 1


def test_copies_of_a_command_never_share_a_datagram() -> None:
    """On a lossy link the Commander sends each command two or three times (the same
    message again): held, every copy goes in another datagram than its twin, or one
    lost datagram would take all copies; different commands still share one."""
    end, peer = loopback_pair("loopback:copies")
    link = Link(end)
    reader = FrameReader()
    link.hold()
    for sid in (1, 2, 3):
        msg = command_long(sid, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 22.0, 0)
        for _ in range(3):
            link.send(msg)
    link.release()
    datagrams = [
        [reader.decode(f).target_system for f in reader.frames(d.data)] for d in peer.receive()
    ]
    # Each copy in the next datagram; a vehicle's first copy rides with the last's last.
    assert datagrams == [[1], [1], [1, 2], [2], [2, 3], [3], [3]]


def test_a_lockstep_frames_commands_are_out_before_its_answer() -> None:
    """The station holds a step's commands and releases the marker's link last: the
    simulator, woken by the answer, finds every command of the frame on every port."""
    from bridge.scenario import load_scenario
    from bridge.station import MavlinkStation

    sc = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "paper_case1.yaml")
    ends = {v.id: loopback_pair(f"loopback:{v.id}") for v in sc.vehicles}
    gcs = MavlinkStation(
        sc, {sid: pair[0] for sid, pair in ends.items()}, clock=SteppedClock(), log=io.StringIO()
    )
    sent: list[tuple[int, bytes]] = []  # (vehicle, datagram), in the order they left
    for sid in ends:
        transport = gcs.net.by_vehicle[sid].transport
        original = transport.send

        def logged(
            data: bytes, sid: int = sid, original: Callable[[bytes], None] = original
        ) -> None:
            sent.append((sid, data))
            original(data)

        transport.send = logged  # type: ignore[method-assign]
    marker = gcs.net.by_vehicle[1]
    with gcs.net.held(last=marker):
        gcs.net.send(1, command_long(1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 22.0, 0))
        marker.send(M.MAVLink_timesync_message(1, 5))  # the answer, before the others
        for sid in ends:
            if sid != 1:
                gcs.net.send(sid, command_long(sid, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 22.0, 0))
        assert not sent  # nothing out yet
    reader = FrameReader()
    order = [(sid, f.msg_id) for sid, d in sent for f in reader.frames(d)]
    assert len(sent) == len(ends)  # one datagram a link
    assert order[-2:] == [(1, M.MAVLINK_MSG_ID_COMMAND_LONG), (1, M.MAVLINK_MSG_ID_TIMESYNC)]
    assert sorted(s for s, m in order if m == M.MAVLINK_MSG_ID_COMMAND_LONG) == sorted(ends)
    gcs.close()


def test_the_station_loads_its_per_frame_kernels_before_the_flight() -> None:
    """A new process: building the station loads the compiled fix conversion, the
    closest-pair scan and the spacing guard's pass for the very argument types the
    flight calls them with, so no frame compiles or loads anything (numba's first call
    costs about 0.3 s, a compile seconds)."""
    import subprocess
    import sys

    code = """
import io
import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as M
from bridge.scenario import load_scenario
from bridge.station import Station
from mavcodec import FrameReader
from transport import SteppedClock
from units import compiled
class Sink:
    def send(self, sysid, msg): pass
sc = load_scenario("scenarios/paper_case1.yaml")
st = Station(sc, Sink(), clock=SteppedClock(), log=io.StringIO())
from bridge.guidance import spacing
kernels = (compiled.fixes_to_corridor, compiled.closest_pair, spacing.guard_pass)
loaded = [len(k.signatures) for k in kernels]
msg = M.MAVLink_global_position_int_message(100, 212500000, 816300000, 100000, 0, 0, 2500, 0, 0)
frames = FrameReader().frames(msg.pack(M.MAVLink(None, 1, 1)) * 5)
fixes = st.decoder.fix_frames([f.payload for f in frames])
assert all(f is not None for f in fixes)
st.report.separation_estimate.update(0.0, [1, 2, 3], np.zeros(3), np.arange(3.0))
from bridge.guidance.fleet import GUARD_COMPILED_MIN, Estimate
lane = {k: Estimate(0.0, -60.0 * k, 0.0, 25.0, 0.0) for k in range(1, GUARD_COMPILED_MIN + 2)}
st.guidance._spacing_guard(0.0, lane, list(lane), {k: 25.0 for k in lane})
print(loaded, [len(k.signatures) for k in kernels])
"""
    root = Path(__file__).resolve().parent.parent
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True
    ).stdout.split("\n")[0]
    assert out == "[3, 1, 1] [3, 1, 1]", out  # fixes: read-only rows, writable, one row


def _fleet_on_two_links(
    forward: bool, heartbeat_after: int = 0
) -> dict[int, tuple[float, float] | None]:
    """Vehicles 1-8 on one loopback link, 9 on another; a datagram of all nine's
    position fixes arrives on the first (9's a spoof there), with vehicle 1's HEARTBEAT
    after the first ``heartbeat_after`` fixes (0: none). What the station takes: each
    vehicle's fix position, None for none."""
    from bridge.scenario import parse_scenario
    from bridge.station import MavlinkStation

    lines = [
        "name: two-links",
        "duration_s: 10",
        "corridor:",
        "  origin: {lat_deg: 21.25, lon_deg: 81.63, alt_m: 100}",
        "  main_lane_bearing_deg: 90",
        "  slots: 6",
        "vehicles:",
    ]
    lines += [f"  - {{id: {k}, lane: main, x_m: {400.0 - 55.0 * k:.1f}}}" for k in range(1, 10)]
    sc = parse_scenario("\n".join(lines) + "\n", "two-links")
    fleet_end, fleet_peer = loopback_pair("loopback:fleet")
    lone_end, _lone_peer = loopback_pair("loopback:lone")
    transports = {k: fleet_end for k in range(1, 9)} | {9: lone_end}
    gcs = MavlinkStation(sc, transports, clock=SteppedClock(), log=io.StringIO())
    if forward:  # frames forwarded elsewhere: read one frame at a time, not as rows
        sink_end, _sink_peer = loopback_pair("loopback:sink")
        gcs.forward = (sink_end,)
    packets = []
    for sid in range(1, 10):
        mav = M.MAVLink(None, srcSystem=sid, srcComponent=1)
        msg = M.MAVLink_global_position_int_message(
            0, 212_500_000 + 100 * sid, 816_300_000 + 37 * sid, 100_000, 0, 0, 2500, 0, 9000
        )
        packets.append(bytes(msg.pack(mav)))
    if heartbeat_after:
        beat = M.MAVLink_heartbeat_message(1, 3, 0, 15, 4, 3).pack(M.MAVLink(None, 1, 1))
        packets.insert(heartbeat_after, bytes(beat))
    fleet_peer.send(b"".join(packets))
    gcs.poll(-1.0)
    links = gcs.station.links
    out = {sid: None if ls.fix is None else (ls.fix.x_m, ls.fix.y_m) for sid, ls in links.items()}
    gcs.close()
    return out


def test_a_datagram_of_fixes_is_taken_as_rows_and_a_spoofed_sender_dropped() -> None:
    """A fleet's datagram of fixes (read as ``Rows``, the frames never made one by one)
    gives each vehicle on the link its fix, the same values as read frame by frame; a
    fix naming a vehicle of another link is dropped either way."""
    rows = _fleet_on_two_links(forward=False)
    frames = _fleet_on_two_links(forward=True)
    assert rows == frames
    assert all(rows[sid] is not None for sid in range(1, 9))
    assert rows[9] is None
    # Vehicle 1's HEARTBEAT after its fix and 2's: those two fixes are delivered
    # before it, a run of rows cut short to two (taken one at a time), then the rest.
    cut = _fleet_on_two_links(forward=False, heartbeat_after=2)
    assert cut == _fleet_on_two_links(forward=True, heartbeat_after=2) == rows


def test_the_framing_and_row_kernels_are_loaded_before_the_flight() -> None:
    """A new process: the simulator's warm-up loads the compiled framer
    (``mavcodec.batch``) and building a MAVLink station the compiled scan and the scan
    that gathers rows, for the argument types a fleet's datagrams bring, so neither side compiles
    or loads anything in a frame."""
    import subprocess
    import sys

    code = """
import io
from bridge.scenario import parse_scenario
from bridge.station import MavlinkStation
from mavcodec import batch, scan
from sim import kernels
from sim.autopilot import VehicleInit
from sim.clock import ClockMode
from sim.geo import Origin
from sim.network import Port
from sim.server import SimConfig, Simulator
from transport import SteppedClock, loopback_pair
kernels.warm_up()
lines = ["name: k", "duration_s: 10", "corridor:",
         "  origin: {lat_deg: 21.25, lon_deg: 81.63, alt_m: 100}",
         "  main_lane_bearing_deg: 90", "  slots: 6", "vehicles:"]
lines += [f"  - {{id: {k}, lane: main, x_m: {400.0 - 55.0 * k:.1f}}}" for k in range(1, 9)]
sc = parse_scenario("\\n".join(lines) + "\\n", "k")
end, peer = loopback_pair("loopback:fleet")
gcs = MavlinkStation(sc, {k: end for k in range(1, 9)}, clock=SteppedClock(), log=io.StringIO())
ks = (scan.scan, scan.scan_rows, batch.frame_rows)
before = [len(k.signatures) for k in ks]
vehicles = [VehicleInit(k + 1, 60.0 * k, 0.0, 100.0, 25.0, 90.0) for k in range(40)]
cfg = SimConfig(vehicles=vehicles, origin=Origin(21.25, 81.63, 100.0),
                mode=ClockMode.LOCKSTEP, single_port=True)
s_end, v_end = loopback_pair("loopback:sim")
with Simulator(cfg, [Port(v_end, list(range(40)))], wall=SteppedClock()) as sim:
    sim.begin()
    sim.advance_frame()
    data = [d.data for d in s_end.receive()]
for d in data:
    peer.send(d)
gcs.poll(-1.0)
assert sum(ls.fix is not None for ls in gcs.station.links.values()) == 8
print(before, [len(k.signatures) for k in ks])
"""
    root = Path(__file__).resolve().parent.parent
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True
    ).stdout.split("\n")[0]
    assert out == "[2, 2, 1] [2, 2, 1]", out  # scans: writable and read-only buffers
