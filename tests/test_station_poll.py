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
