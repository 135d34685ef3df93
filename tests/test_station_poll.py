"""How the station's MAVLink loop hands what it reads to the station: a read's position
fixes in one batch, in the order they came, whatever came between them (a fleet's
heartbeats and ACKs on one link), every other message as it comes; the station ends
in the state that taking each message in its turn gives."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.edge import Ack, Decoder, Fix, Heartbeat
from bridge.scenario import load_scenario
from bridge.station import MavlinkStation, Station
from transport import SteppedClock, loopback_pair

ROOT = Path(__file__).resolve().parent.parent


def _packets(sysid: int, t_ms: int, heartbeat: bool) -> bytes:
    mav = M.MAVLink(None, sysid, 1)
    out = b""
    if heartbeat:
        hb = M.MAVLink_heartbeat_message(
            M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 15, M.MAV_STATE_ACTIVE, 3
        )
        out += bytes(hb.pack(mav))
    fix = M.MAVLink_global_position_int_message(
        t_ms, 212_500_000 + sysid * 100, 816_300_000, 100_000, 0, 2500, 0, 0, 9000
    )
    return out + bytes(fix.pack(mav))


def test_a_fleets_heartbeats_between_its_fixes_do_not_break_the_batch(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    sc = load_scenario(ROOT / "scenarios" / "paper_case1.yaml")
    station_end, sim_end = loopback_pair("poll:fleet")
    ids = [v.id for v in sc.vehicles]
    gcs = MavlinkStation(
        sc, dict.fromkeys(ids, station_end), clock=SteppedClock(), log=io.StringIO(), warm=False
    )
    seen: list[tuple[str, int, Any]] = []
    batches: list[list[int]] = []
    deliver, deliver_fixes = Station.deliver, Station.deliver_fixes

    def spy_deliver(self: Station, sysid: int, value: Any) -> None:
        seen.append(("one", sysid, value))
        deliver(self, sysid, value)

    def spy_fixes(self: Station, sysids: list[int], fixes: list[Fix | None]) -> None:
        batches.append(list(sysids))
        seen.extend(("fix", sid, f) for sid, f in zip(sysids, fixes, strict=True))
        deliver_fixes(self, sysids, fixes)

    monkeypatch.setattr(Station, "deliver", spy_deliver)
    monkeypatch.setattr(Station, "deliver_fixes", spy_fixes)
    try:
        # Every vehicle's heartbeat just before its fix, as the simulator sends a tick
        # with heartbeats due; then vehicle 1 again: its heartbeat after its own fix.
        data = b"".join(_packets(sid, 100, heartbeat=True) for sid in ids)
        sim_end.send(data + _packets(ids[0], 200, heartbeat=True))
        gcs.poll(-1.0)
    finally:
        gcs.close()
    # Every fix in one batch, in the order they came (vehicle 1's twice) ...
    assert batches == [[*ids, ids[0]]]
    assert [f.t_s for how, s, f in seen if how == "fix" and s == ids[0]] == [0.1, 0.2]
    # ... after the heartbeats, each delivered as it came.
    assert [s for how, s, _ in seen if how == "one"] == [*ids, ids[0]]
    assert all(isinstance(v, Heartbeat) for how, _, v in seen if how == "one")


def _mixed(rng: Any, ids: list[int], t_ms: int) -> bytes:
    """A random read's worth of one link: fixes (some stale, some repeated), heartbeats
    in several modes, ACKs (some refusals), parameters, status texts, from the link's
    vehicles and one it does not carry."""
    out = b""
    for _ in range(rng.randint(1, 40)):
        sid = rng.choice([*ids, 77])
        mav = M.MAVLink(None, sid, 1)
        mav.seq = rng.randint(0, 255)
        draw = rng.random()
        if draw < 0.45:
            stamp = t_ms + rng.choice([0, 0, -100, -300, 20, 40])
            msg: Any = M.MAVLink_global_position_int_message(
                max(stamp, 0), 212_500_000 + rng.randint(-900, 900), 816_300_000, 100_000, 0,
                rng.randint(-2500, 2500), rng.randint(-2500, 2500), 0, rng.randint(0, 35999),
            )  # fmt: skip
        elif draw < 0.65:
            msg = M.MAVLink_heartbeat_message(
                M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0,
                rng.choice([15, 15, 11, 5]), M.MAV_STATE_ACTIVE, 3,
            )  # fmt: skip
        elif draw < 0.85:
            msg = M.MAVLink_command_ack_message(
                rng.choice([43000, 43002, 511]), rng.choice([0, 0, 0, 4]), 0, 0, 255, 0
            )
        elif draw < 0.95:
            msg = M.MAVLink_param_value_message(
                rng.choice([b"AIRSPEED_MIN", b"ROLL_LIMIT_DEG"]), rng.uniform(10, 40), 9, 2, 0
            )
        else:
            msg = M.MAVLink_statustext_message(6, f"note {rng.randint(0, 9)}".encode())
        out += bytes(msg.pack(mav))
    return out


def _state(gcs: MavlinkStation) -> list[Any]:
    st = gcs.station
    links = []
    for sid, ls in sorted(st.links.items()):
        params = sorted(ls.params.items())
        times = (ls.last_heard_t_s, repr(ls.turn_rate_rad_s))
        counts = (ls.future_fixes, ls.stale_fixes)
        links.append((sid, repr(ls.fix), ls.mode, ls.discovered, ls.profile, params, times, counts))
    commanders = [
        (sid, sorted(c.unacked.items()), c.acked, c.rtt_s, c.miss_rate, c.ack_peak_s)
        for sid, c in sorted(st.commanders.items())
    ]
    return [links, commanders, [repr(r) for r in st.report.refusals]]


@pytest.mark.parametrize("seed", range(4))
def test_a_read_leaves_the_station_as_each_message_in_its_turn_would(seed: int) -> None:
    """Random reads of a fleet's link (fixes, some stale or repeated, between heartbeats
    in several modes, ACKs and refusals, parameters and status texts, and a sender the
    link does not carry), through ``poll`` (the fixes in one batch after the rest)
    and taken one message at a time in the order they came: the same state of every
    vehicle's link (fix, times, mode, parameters, turn rate, counts), the same
    commanders and refusals, the same lines said."""
    import random

    rng = random.Random(seed)
    sc = load_scenario(ROOT / "scenarios" / "paper_case1.yaml")
    ids = [v.id for v in sc.vehicles]
    reads = [_mixed(rng, ids, t_ms) for t_ms in range(100, 3100, 100)]
    states = []
    for by_one in (False, True):
        station_end, sim_end = loopback_pair(f"mixed:{by_one}")
        log = io.StringIO()
        gcs = MavlinkStation(
            sc, dict.fromkeys(ids, station_end), clock=SteppedClock(), log=log, warm=False
        )
        st = gcs.station
        for sid in ids:  # commands out, so that ACKs have something to settle
            st.commanders[sid].set_speed(0.0, 20.0)
        try:
            for k, data in enumerate(reads):
                st.t = 0.1 * (k + 1)
                if by_one:
                    reader = gcs.net.links[0].reader
                    for frame in reader.frames(data, 0):
                        value = st.decoder.decode_frame(frame, reader)
                        if value is not None and frame.sysid in ids:
                            st.deliver(frame.sysid, value)
                else:
                    sim_end.send(data)
                    gcs.poll(-1.0)
        finally:
            gcs.close()
        states.append((_state(gcs), log.getvalue()))
    assert states[0] == states[1]
    links = states[0][0][0]
    assert sum(1 for s in links if s[1] != "None") >= 5  # fixes were taken
    assert any(s[7][1] for s in links)  # stale ones among them
    assert "discovered" in states[0][1]


@pytest.mark.parametrize("seed", range(4))
def test_a_batch_of_fixes_is_taken_as_each_fix_alone(seed: int) -> None:
    """Lockstep, ``deliver_fixes`` takes a run of fixes as ``deliver`` takes each: the
    same fix kept, turn rate, time heard and counts of stale and future fixes, for runs
    with repeated and older stamps, stamps from the future, gaps over a second, NaN
    courses and unknown vehicles."""
    import math
    import random

    sc = load_scenario(ROOT / "scenarios" / "paper_case1.yaml")
    rng = random.Random(seed)
    ids = [v.id for v in sc.vehicles]
    pair = [
        MavlinkStation(
            sc,
            dict.fromkeys(ids, loopback_pair(f"fixes:{k}")[0]),
            clock=SteppedClock(),
            log=io.StringIO(),
            warm=False,
        )
        for k in range(2)
    ]
    batched, alone = (g.station for g in pair)
    try:
        t = 0.0
        for _ in range(60):
            t += rng.choice([0.0, 0.1, 0.1, 0.1, 0.7, 1.3])
            for st in (batched, alone):
                st.t = t
            sids, fixes = [], []
            for _ in range(rng.randint(1, 3 * len(ids))):
                sid = rng.choice([*ids, 99])
                stamp = t + rng.choice([0.0, -0.05, -0.1, -1.5, 0.05, 0.3, 5.0])
                course = rng.choice([rng.uniform(-math.pi, math.pi), math.nan, 3.1, -3.1])
                fix = Fix(round(stamp, 3), rng.uniform(-500, 500), 10.0, 100.0, 25.0, course)
                sids.append(sid)
                fixes.append(None if rng.random() < 0.05 else fix)
            batched.deliver_fixes(sids, fixes)
            for sid, fix in zip(sids, fixes, strict=True):
                if fix is not None:
                    alone.deliver(sid, fix)
            for sid in ids:
                a, b = batched.links[sid], alone.links[sid]
                got = (a.fix, a.last_heard_t_s, a.future_fixes, a.stale_fixes)
                assert got == (b.fix, b.last_heard_t_s, b.future_fixes, b.stale_fixes)
                assert repr(a.turn_rate_rad_s) == repr(b.turn_rate_rad_s)
        counts = [
            sum(getattr(ls, k) for ls in alone.links.values())
            for k in ("future_fixes", "stale_fixes")
        ]
        assert all(counts), counts  # both kinds came
    finally:
        for g in pair:
            g.close()


def _ack(sysid: int, command: int, result: int, seq: int) -> bytes:
    mav = M.MAVLink(None, sysid, 1)
    mav.seq = seq
    return bytes(M.MAVLink_command_ack_message(command, result, 0, 0, 255, 0).pack(mav))


@pytest.mark.parametrize("seed", range(3))
def test_a_datagram_of_acks_reaches_each_vehicle_as_its_frames_would(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The simulator answers a datagram of commands with one of ACKs; read as rows
    (``Decoder.acks``), each vehicle gets the same ACKs in the same order as from the
    frames one by one, its fixes in the same datagrams before and after them; an ACK
    from a sender the link does not carry is dropped either way."""
    import random

    rng = random.Random(seed)
    sc = load_scenario(ROOT / "scenarios" / "paper_case1.yaml")
    ids = [v.id for v in sc.vehicles]
    datagrams: list[bytes] = []
    seq = 0
    for t_ms in range(100, 1100, 100):
        packets = []
        for _ in range(rng.randint(0, 20)):
            seq += 1
            sid = rng.choice([*ids, 77])  # 77: no vehicle of this link
            if rng.random() < 0.7:
                command = rng.choice([43000, 43002, 511])
                packets.append(_ack(sid, command, rng.choice([0, 0, 0, 4]), seq % 256))
            else:
                packets.append(_packets(sid, t_ms + rng.randint(0, 50), heartbeat=False))
        if packets:
            datagrams.append(b"".join(packets))
    # A vehicle's fix, then a run of ACKs with its own among them (long enough to be
    # scanned compiled): the fix reaches it first.
    run = [_ack(ids[k % 4], 43000, 0, k) for k in range(1, 40)]
    datagrams.append(_packets(ids[0], 1200, heartbeat=False) + b"".join(run))
    seen: dict[str, list[tuple[int, Any]]] = {}
    deliver, acks = Station.deliver, Decoder.acks
    rows_read: list[int] = []
    current = [""]

    def spy_deliver(self: Station, sysid: int, value: Any) -> None:
        seen[current[0]].append((sysid, value))
        deliver(self, sysid, value)

    def spy_acks(payloads: bytes, count: int) -> list[Ack]:
        rows_read.append(count)
        return acks(payloads, count)

    deliver_fixes = Station.deliver_fixes

    def spy_fixes(self: Station, sysids: list[int], fixes: list[Fix | None]) -> None:
        seen[current[0]].extend(zip(sysids, fixes, strict=True))
        deliver_fixes(self, sysids, fixes)

    monkeypatch.setattr(Station, "deliver", spy_deliver)
    monkeypatch.setattr(Station, "deliver_fixes", spy_fixes)
    monkeypatch.setattr(Decoder, "acks", staticmethod(spy_acks))
    for name, split in (("rows", False), ("frames", True)):
        station_end, sim_end = loopback_pair(f"acks:{name}")
        gcs = MavlinkStation(
            sc,
            dict.fromkeys(ids, station_end),
            clock=SteppedClock(),
            log=io.StringIO(),
            warm=False,
        )
        seen[name], current[0] = [], name
        try:
            for data in datagrams:
                if split:  # every frame in a datagram of its own: no rows
                    for frame in gcs.net.links[0].reader.frames(data, 0):
                        sim_end.send(frame.raw)
                else:
                    sim_end.send(data)
                gcs.poll(-1.0)
        finally:
            gcs.close()
        if name == "rows":
            assert rows_read, "no datagram of ACKs was read as rows"
            rows_read.clear()
    assert not rows_read  # frames alone never come as rows
    for sid in [*ids, 77]:
        mine = [(type(v).__name__, repr(v)) for s, v in seen["rows"] if s == sid]
        theirs = [(type(v).__name__, repr(v)) for s, v in seen["frames"] if s == sid]
        assert mine == theirs, sid
    assert any(isinstance(v, Ack) for _, v in seen["rows"])
    assert any(isinstance(v, Fix) for _, v in seen["rows"])
    assert not [v for s, v in seen["rows"] if s == 77]
