"""The simulator's commands read as rows (a station's datagram of COMMAND_LONGs to a
fleet on one port, ``Port.receive_items``, ``FleetMavlink.handle_command_row``, and a
long run of guided setpoints at once, ``FleetMavlink.setpoint_rows``) against the same
datagrams read frame by frame (as with a telemetry log): the same ACKs, byte for byte
and datagram for datagram, the same autopilot state, the same telemetry after; and its
COMMAND_ACKs, packed without pymavlink's message, the bytes pymavlink packs."""

from __future__ import annotations

import math
import random
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.links import Link
from mavcodec import FrameReader, Rows
from sim.autopilot import Failsafe, Mode, VehicleInit
from sim.clock import ClockMode
from sim.geo import Origin
from sim.mavlink_vehicle import FleetMavlink
from sim.network import Port, ReceivedRows
from sim.server import SimConfig, Simulator
from transport import LoopbackEnd, SteppedClock, loopback_pair

COUNT = 40
STATE = (
    "mode", "target_speed", "speed_accel", "speed_locked", "hold_active", "hold_course",
    "hold_lat_accel", "last_setpoint_s", "failsafe", "nav_east", "nav_north",
)  # fmt: skip


def _sim(tlog: Path | None) -> tuple[Simulator, LoopbackEnd]:
    cfg = SimConfig(
        vehicles=[
            VehicleInit(k + 1, 60.0 * k, 3.0 * k, 100.0, 25.0, 90.0 + k) for k in range(COUNT)
        ],
        origin=Origin(21.25, 81.63, 100.0),
        mode=ClockMode.LOCKSTEP,
        single_port=True,
        tlog_path=tlog,
    )
    station_end, vehicle_end = loopback_pair("loopback:fleet")
    sim = Simulator(cfg, [Port(vehicle_end, list(range(COUNT)))], wall=SteppedClock())
    return sim, station_end


def _command(rng: random.Random, setpoints: bool = False) -> Any:
    """A command as a guidance step sends them, or one of the odd ones around them;
    ``setpoints``: a guided speed or heading setpoint for a vehicle, its parameters
    still odd at times (a run of them is taken at once: ``setpoint_rows``)."""
    target = rng.choice([*range(1, COUNT + 1)] * 4 + ([] if setpoints else [0, 77, 255]))
    component = rng.choice([1] * 12 + [0] + ([] if setpoints else [2, 190]))
    u = rng.random() * (0.86 if setpoints else 1.0)
    if u < 0.4:
        cmd, params = M.MAV_CMD_GUIDED_CHANGE_SPEED, [0.0, rng.uniform(5.0, 45.0), 0.0]
        if rng.random() < 0.2:
            params = [
                rng.choice([0.0, 1.0, 2.0, -1.0, 0.9, -0.9]),
                rng.uniform(-5.0, 60.0),
                rng.uniform(-1, 4),
            ]
    elif u < 0.8:
        cmd = M.MAV_CMD_GUIDED_CHANGE_HEADING
        kind = rng.choice([0.0] * 6 + [1.0, 2.0, 3.0, -0.5, -1.0, 1.9, 2.5, 1e9])
        params = [kind, rng.uniform(-30, 400), rng.choice([3.5, 3.5, -0.0, -1.0])]
    elif u < 0.86:
        cmd, params = M.MAV_CMD_GUIDED_CHANGE_SPEED, [0.0, rng.choice([math.nan, math.inf]), 0]
    elif u < 0.92:
        cmd = M.MAV_CMD_SET_MESSAGE_INTERVAL
        params = [float(M.MAVLINK_MSG_ID_ATTITUDE), rng.choice([-1.0, 0.0, 2e5])]
    elif u < 0.96:
        cmd, params = M.MAV_CMD_DO_CHANGE_SPEED, [0.0, rng.uniform(10, 40), -1.0]
    else:
        cmd, params = rng.choice([M.MAV_CMD_NAV_LOITER_UNLIM, 31999]), [1.0, 2.0, 3.0]
    params = [float(np.float32(p)) for p in params] + [0.0] * (7 - len(params))
    return M.MAVLink_command_long_message(target, component, cmd, 0, *params)


def _other(rng: random.Random) -> Any:
    """Something else in the same datagram (it breaks a run of rows)."""
    return rng.choice(
        [
            M.MAVLink_command_int_message(
                rng.randint(1, COUNT), 1, 0, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0,
                0.0, 21.0, 0.0, 0.0, 0, 0, 0.0,
            ),
            M.MAVLink_set_mode_message(rng.randint(1, COUNT), 1, 15),
            M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
            M.MAVLink_param_request_read_message(rng.randint(1, COUNT), 1, b"SIM_ACCEL_MAX", -1),
        ]
    )  # fmt: skip


def _datagram(rng: random.Random, links: list[Link], setpoints: bool = False) -> list[bytes]:
    """One datagram for each simulator: the same frames, from one of two senders
    (``setpoints``: guided setpoints only, ``_command``)."""
    sender = rng.choice([0, 1])
    msgs = [
        _command(rng, setpoints) if setpoints or rng.random() < 0.9 else _other(rng)
        for _ in range(rng.randint(1, 40))
    ]
    out = []
    for link in links[2 * sender : 2 * sender + 2]:
        link.hold()
        for msg in msgs:
            link.send(msg)
        held = b"".join(link._held or [])
        link._held = None
        out.append(held)
    if rng.random() < 0.1:  # a corrupt byte: the frames around it still read
        k = rng.randrange(len(out[0]))
        out = [d[:k] + bytes([d[k] ^ 0x55]) + d[k + 1 :] for d in out]
    return out


@pytest.mark.parametrize("setpoints", [False, True], ids=["commands", "setpoints"])
@pytest.mark.parametrize("seed", range(3))
def test_commands_read_as_rows_do_what_commands_read_as_frames_do(
    seed: int, setpoints: bool, tmp_path: Path
) -> None:
    rng = random.Random(seed)
    rows_sim, rows_end = _sim(None)
    frames_sim, frames_end = _sim(tmp_path / "sim.tlog")  # a telemetry log: frames
    runs_at_once = 0
    real_runs = FleetMavlink.setpoint_rows

    def counting_runs(mav: FleetMavlink, rows: Rows, served: dict[int, list[int]]) -> bool:
        nonlocal runs_at_once
        taken = real_runs(mav, rows, served)
        runs_at_once += taken
        return taken

    # Two senders for each (the station, and a MAVProxy at 250/190): four links.
    links = [
        Link(rows_end), Link(frames_end),
        Link(rows_end, sysid=250, compid=190), Link(frames_end, sysid=250, compid=190),
    ]  # fmt: skip
    rows_seen = short_seen = 0
    real = Port.receive_items

    def counting(port: Port, rows_of: int) -> list[Any]:
        nonlocal rows_seen, short_seen
        got = real(port, rows_of)
        rows_seen += sum(type(rx) is ReceivedRows for rx in got)
        short_seen += sum(type(rx) is ReceivedRows and len(rx.rows.sysids) == 1 for rx in got)
        return got

    Port.receive_items = counting  # type: ignore[method-assign]
    FleetMavlink.setpoint_rows = counting_runs  # type: ignore[method-assign]
    try:
        with rows_sim, frames_sim:
            for sim, end in ((rows_sim, rows_end), (frames_sim, frames_end)):
                sim.begin()
                end.receive()
                sim.fleet.mode[3] = int(Mode.LOITER)  # setpoints fail outside GUIDED
            for frame in range(30):
                if frame % 10 == 5:  # one vehicle holding after a setpoint timeout
                    for sim in (rows_sim, frames_sim):
                        sim.fleet.failsafe[7] = int(Failsafe.HOLDING)
                for _ in range(rng.randint(1, 3)):
                    a, b = _datagram(rng, links, setpoints)
                    rows_end.send(a)
                    frames_end.send(b)
                for sim in (rows_sim, frames_sim):
                    sim.drain()
                got_rows = [d.data for d in rows_end.receive()]
                got_frames = [d.data for d in frames_end.receive()]
                assert got_rows == got_frames, frame  # the ACKs, datagram for datagram
                for name in STATE:
                    a, b = getattr(rows_sim.fleet, name), getattr(frames_sim.fleet, name)
                    assert a.tobytes() == b.tobytes(), name
                for sim in (rows_sim, frames_sim):
                    sim.advance_frame(drained=True)
                    sim.send_marker()
                assert [d.data for d in rows_end.receive()] == [
                    d.data for d in frames_end.receive()
                ]  # the telemetry after
            for attr in ("packets_in", "packets_out", "bad_messages"):
                assert getattr(rows_sim, attr) == getattr(frames_sim, attr), attr
    finally:
        Port.receive_items = real  # type: ignore[method-assign]
        FleetMavlink.setpoint_rows = real_runs  # type: ignore[method-assign]
    if setpoints:
        assert runs_at_once > 10  # long runs of setpoints were taken at once
    assert rows_seen > 20  # the rows path was taken
    if not setpoints:
        assert short_seen > 5  # for a command alone too (a short datagram, or a short run)
    assert rows_sim.fleet.target_speed.std() > 0.5  # and the commands changed the fleet


def test_a_command_ack_packed_here_is_what_pymavlink_packs() -> None:
    rng = random.Random(5)
    sim, end = _sim(None)
    reader = FrameReader()
    with sim:
        sim.begin()
        end.receive()
        for _ in range(300):
            i = rng.randrange(COUNT)
            command, result = rng.randrange(65536), rng.randrange(10)
            sysid, compid = rng.randrange(256), rng.randrange(256)
            v = sim.mav.vehicles[i]
            seq = int(v.seqs[v.index])
            codec = M.MAVLink(None, v.sysid, 1)
            codec.seq = seq
            want = bytes(
                M.MAVLink_command_ack_message(command, result, 0, 0, sysid, compid).pack(codec)
            )
            sim._hold()
            sim.mav.ack_to(i, command, result, sysid, compid)  # type: ignore[arg-type]
            sim._release()
            (got,) = end.receive()
            assert got.data == want
            (frame,) = reader.frames(got.data)
            assert (frame.sysid, frame.seq) == (v.sysid, seq)
            assert int(v.seqs[v.index]) == (seq + 1) % 256


def test_a_timesync_read_here_is_what_pymavlink_decodes() -> None:
    """The simulator reads a TIMESYNC (every lockstep frame's answer, a client's
    request) with one ``struct`` call (``sim.network.Timesync``): the fields and the
    sender pymavlink's decode gives, over the ends of both fields' range, MAVLink 1 and
    2 and any sender."""
    rng = random.Random(9)
    station_end, vehicle_end = loopback_pair("loopback:timesync")
    port = Port(vehicle_end, [0])
    ends = [0, 1, -1, 2**63 - 1, -(2**63), 100_000_000]
    for _ in range(300):
        tc1 = rng.choice([*ends, rng.randrange(-(2**63), 2**63)])
        ts1 = rng.choice([*ends, rng.randrange(-(2**63), 2**63)])
        codec = M.MAVLink(None, rng.randrange(256), rng.randrange(256))
        codec.seq = rng.randrange(256)
        if rng.random() < 0.2:
            codec.WIRE_PROTOCOL_VERSION = "1.0"
        data = bytes(M.MAVLink_timesync_message(tc1, ts1).pack(codec))
        station_end.send(data)
        (rx,) = port.receive_items(M.MAVLINK_MSG_ID_COMMAND_LONG)
        want = FrameReader().datagram(data)[0]
        got = rx.msg  # type: ignore[union-attr]
        assert got.get_type() == want.get_type() == "TIMESYNC"
        assert (got.tc1, got.ts1) == (want.tc1, want.ts1) == (tc1, ts1)
        assert got.get_srcSystem() == want.get_srcSystem()
        assert got.get_srcComponent() == want.get_srcComponent()


def test_a_timesync_packed_here_is_what_pymavlink_packs() -> None:
    """The lockstep marker and the answer to a TIMESYNC request are framed here
    (``FleetMavlink.timesync``): pymavlink's bytes, at the vehicle's next sequence
    number, over the whole range of both fields (negative, zero, trailing zero bytes
    that MAVLink 2 cuts)."""
    rng = random.Random(9)
    sim, end = _sim(None)
    with sim:
        sim.begin()
        end.receive()
        for n in range(300):
            i = rng.randrange(COUNT)
            tc1 = 0 if n % 3 == 0 else rng.randrange(-(2**63), 2**63)
            ts1 = rng.choice([0, 1 << 56, rng.randrange(-(2**63), 2**63)])
            v = sim.mav.vehicles[i]
            seq = int(v.seqs[v.index])
            codec = M.MAVLink(None, v.sysid, 1)
            codec.seq = seq
            want = bytes(M.MAVLink_timesync_message(tc1, ts1).pack(codec))
            sim.mav.timesync(i, tc1, ts1)
            (got,) = end.receive()
            assert got.data == want
            assert int(v.seqs[v.index]) == (seq + 1) % 256


def test_heartbeats_packed_here_are_what_pymavlink_packs() -> None:
    """A tick's HEARTBEATs are framed from a payload kept for each vehicle state
    (``FleetMavlink._heartbeat_packets``): pymavlink's bytes for the message
    ``heartbeat`` makes, at each vehicle's next sequence numbers, through every mode,
    armed, failsafe and landed state."""
    rng = random.Random(3)
    sim, end = _sim(None)
    f = sim.fleet
    with sim:
        sim.begin()
        end.receive()
        for _ in range(200):
            idx = np.array(sorted(rng.sample(range(COUNT), rng.randint(1, COUNT))))
            for i in idx.tolist():
                f.mode[i] = rng.choice(list(Mode))
                f.armed[i] = rng.random() < 0.7
                f.failsafe[i] = rng.randrange(3)
                f.landed[i] = rng.random() < 0.3
            want = []
            for i in idx.tolist():
                v = sim.mav.vehicles[i]
                codec = M.MAVLink(None, v.sysid, 1)
                codec.seq = int(v.seqs[v.index])
                want.append(bytes(sim.mav.heartbeat(i).pack(codec)))
            assert sim.mav.packets(M.MAVLINK_MSG_ID_HEARTBEAT, idx) == want
    assert len(sim.mav._heartbeat_bodies) > 20


def test_rows_carry_each_senders_component_and_sequence() -> None:
    """What the ACK is addressed to (the sender's component) and a row's sequence come
    from its own frame."""
    links = [Link(loopback_pair("loopback:x")[0], sysid=s, compid=c) for s, c in ((255, 190),)]
    link = links[0]
    link.codec.seq = 250
    link.hold()
    for k in range(8):
        link.send(
            M.MAVLink_command_long_message(
                k + 1, 1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 20, 0, 0, 0, 0, 0
            )
        )
    data = b"".join(link._held or [])
    link._held = None
    data += bytes(256)  # long enough to be scanned compiled
    (rows,) = [i for i in FrameReader().items(data, 0, M.MAVLINK_MSG_ID_COMMAND_LONG)]
    assert isinstance(rows, Rows)
    assert rows.sysids == [255] * 8 and rows.compids == [190] * 8
    assert rows.seqs == [(250 + k) % 256 for k in range(8)]


def test_a_stop_while_acks_go_out_leaves_nothing_held() -> None:
    """A stop (Ctrl-C, or the runner's SIGINT at the end of a run) that lands while the
    ACKs of one datagram of a read are being sent comes out as the stop, with nothing
    left held; it once released that datagram's hold a second time on the way out and
    died of "not holding" instead (exit code 1, not a clean stop)."""
    sim, end = _sim(None)
    link = Link(end)
    with sim:
        sim.begin()
        end.receive()
        port = sim.ports[0]
        real = port.transport.send
        calls = 0

        def stopped(data: bytes) -> None:
            nonlocal calls
            calls += 1
            if calls == 1:
                raise KeyboardInterrupt
            real(data)

        port.transport.send = stopped  # type: ignore[method-assign]
        for speed in (20.0, 22.0):  # two datagrams in one read: two holds
            link.send(
                M.MAVLink_command_long_message(
                    1, 1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, speed, 0, 0, 0, 0, 0
                )
            )
        with pytest.raises(KeyboardInterrupt):
            sim.drain()
        assert sim._hold_depth == 0 and sim._held is None
        port.transport.send = real  # type: ignore[method-assign]
        link.send(
            M.MAVLink_command_long_message(
                1, 1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 24.0, 0, 0, 0, 0, 0
            )
        )
        sim.drain()  # a command after the stop is taken and acknowledged as ever
        (got,) = end.receive()
        (frame,) = FrameReader().frames(got.data)
        assert frame.msg_id == M.MAVLINK_MSG_ID_COMMAND_ACK
