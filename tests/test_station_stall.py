"""A lockstep station whose simulator never sends a frame says so, and what it has
heard, instead of waiting in silence (a UDP lockstep run with faults once hung that way
with nothing on the console)."""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.scenario import Scenario, load_scenario
from bridge.station import STALL_ABORT_S, STALL_WARN_S, MavlinkStation, ServiceAbort
from transport import LoopbackEnd, SteppedClock, loopback_pair

ROOT = Path(__file__).resolve().parent.parent


def _heartbeat(sysid: int) -> bytes:
    mav = M.MAVLink(None, sysid, 1)
    msg = M.MAVLink_heartbeat_message(
        M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 15, M.MAV_STATE_ACTIVE, 3
    )
    return bytes(msg.pack(mav))


def _waiting_station(
    name: str,
) -> tuple[
    Scenario, SteppedClock, dict[int, tuple[LoopbackEnd, LoopbackEnd]], io.StringIO, MavlinkStation
]:
    """A lockstep station for Case 1 on loopback links to which nothing is sent yet."""
    sc = load_scenario(ROOT / "scenarios" / "paper_case1.yaml")
    clock = SteppedClock()
    pairs = {v.id: loopback_pair(f"{name}:{v.id}") for v in sc.vehicles}
    log = io.StringIO()
    gcs = MavlinkStation(
        sc, {sid: ends[0] for sid, ends in pairs.items()}, clock=clock, log=log, warm=False
    )
    return sc, clock, pairs, log, gcs


def test_a_station_waiting_for_frames_says_what_it_has_heard() -> None:
    sc, clock, pairs, log, gcs = _waiting_station("stall")
    heard = sorted(pairs)[:3]
    try:
        start = clock.monotonic_s()
        gcs.run(sc.duration_s, alive=lambda: clock.monotonic_s() - start < 2.5 * STALL_WARN_S)
        for sid in heard:  # some vehicles come up, the simulator still sends no frame
            pairs[sid][1].send(_heartbeat(sid))
        gcs.run(sc.duration_s, alive=lambda: clock.monotonic_s() - start < 4.5 * STALL_WARN_S)
    finally:
        gcs.close()
    said = [ln for ln in log.getvalue().splitlines() if "no frame marker" in ln]
    assert len(said) == 4, said  # every STALL_WARN_S, not every poll
    unheard = ", ".join(str(sid) for sid in sorted(pairs))
    assert f"for {STALL_WARN_S:.1f} s before the first frame" in said[0]
    assert f"no heartbeat yet from vehicle(s) {unheard}" in said[0]
    assert f"for {2 * STALL_WARN_S:.1f} s" in said[1]
    rest = ", ".join(str(sid) for sid in sorted(pairs) if sid not in heard)
    assert f"no heartbeat yet from vehicle(s) {rest}" in said[-1]
    assert gcs.station.steps == 0


def test_a_station_that_never_gets_a_frame_gives_up_with_what_it_has_heard() -> None:
    """Without a frame marker for ``STALL_ABORT_S`` of wall time (a simulator stuck, or
    cut off: every datagram to it lost) the station stops with an error that says so,
    instead of waiting for ever."""
    sc, clock, _, _, gcs = _waiting_station("abort")
    start = clock.monotonic_s()
    try:
        with pytest.raises(ServiceAbort, match=r"no frame marker .* before the first frame") as exc:
            gcs.run(sc.duration_s, alive=lambda: clock.monotonic_s() - start < 2 * STALL_ABORT_S)
    finally:
        gcs.close()
    waited = clock.monotonic_s() - start
    assert STALL_ABORT_S <= waited < STALL_ABORT_S + 2 * STALL_WARN_S, waited
    assert "stopping" in str(exc.value) and gcs.station.steps == 0
