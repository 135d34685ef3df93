"""How the station's MAVLink loop hands what it reads to the station: a tick's position
fixes in one batch, even with a fleet's heartbeats between them (one link for the
fleet: each vehicle's HEARTBEAT goes out just before its fix), and each vehicle's own
messages still in the order they came."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.edge import Fix, Heartbeat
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
    # The first fixes go in one batch, flushed only by vehicle 1's second heartbeat...
    assert batches[0] == ids
    assert [sid for sid in batches[1]] == [ids[0]]
    # ... and each vehicle's messages came in their order: heartbeat, fix (, heartbeat,
    # fix for vehicle 1).
    for sid in ids:
        kinds = [type(v).__name__ for how, s, v in seen if s == sid]
        want = ["Heartbeat", "Fix"] * (2 if sid == ids[0] else 1)
        assert kinds == want, (sid, kinds)
    assert all(isinstance(v, (Heartbeat, Fix)) for _, _, v in seen)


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
