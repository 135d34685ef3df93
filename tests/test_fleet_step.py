"""The station and its fleet-guidance step without sockets: typed values in, setpoints
and events out, on a stepped clock (no test here sleeps on the wall clock)."""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from pymavlink.dialects.v20 import ardupilotmega as M

import bridge.guidance.fleet as fleet_mod
from bridge.edge import MODE_GUIDED, Ack, Fix, Heartbeat
from bridge.guidance.fleet import Estimate, Phase, Setpoint
from bridge.in_process import fly_in_process
from bridge.runner import run_in_process
from bridge.scenario import ScenarioError, load_scenario
from bridge.station import ServiceAbort, Station
from transport import SteppedClock

ROOT = Path(__file__).resolve().parent.parent
CASE1 = ROOT / "scenarios" / "paper_case1.yaml"


class Recorder:
    def __init__(self) -> None:
        self.sent: list[tuple[int, Any]] = []

    def send(self, sysid: int, msg: Any) -> None:
        self.sent.append((sysid, msg))


def _station() -> tuple[Station, Recorder]:
    rec = Recorder()
    sc = load_scenario(CASE1)
    return Station(sc, rec, clock=SteppedClock(), log=io.StringIO()), rec


def _ideal_fix(st: Station, sid: int, t: float) -> Fix:
    """Where the scenario puts a vehicle at t, flying its lane ideally."""
    sc = st.sc
    spec = next(v for v in sc.vehicles if v.id == sid)
    x, y, _course, speed = sc.initial_pose(spec)
    if spec.lane == "main":
        return Fix(t, x + speed * t, y, 0.0, speed, 0.0)
    r = math.hypot(x, y)
    a = math.atan2(y, x) + speed * t / r
    return Fix(t, r * math.cos(a), r * math.sin(a), 0.0, speed, a + math.pi / 2)


def test_the_decision_is_taken_when_the_slot_reaches_d() -> None:
    st, rec = _station()
    t = 0.0
    while t < 12.45:
        for v in st.sc.vehicles:
            st.deliver(v.id, _ideal_fix(st, v.id, t))
        st.step(t)
        t = round(t + 0.1, 10)
    (dec,) = st.report.decisions
    assert dec.vehicle == 7 and dec.kind.value == "gap"
    assert dec.t_out_s is not None and abs(dec.t_out_s - 25.10) < 0.02
    assert st.phases[7] is Phase.OUTGOING
    left = [e for e in st.report.events if e.event == "left_loiter"]
    assert len(left) == 1 and abs(left[0].t_s - 12.32) < 0.01
    # Every vehicle is commanded (43000 and 43002) and only the ones in the scenario.
    commanded = {sid for sid, m in rec.sent if m.command == M.MAV_CMD_GUIDED_CHANGE_SPEED}
    assert commanded == {v.id for v in st.sc.vehicles}


def test_no_decision_while_a_vehicle_has_no_estimate() -> None:
    """A plan that leaves a vehicle out is not verified against it: defer instead."""
    st, _ = _station()
    t = 0.0
    while t < 12.45:
        for v in st.sc.vehicles:
            if v.id != 3:  # never heard from
                st.deliver(v.id, _ideal_fix(st, v.id, t))
        st.step(t)
        t = round(t + 0.1, 10)
    (dec,) = st.report.decisions
    assert dec.kind.value == "defer" and "no current estimate of 1 vehicle(s) (3)" in dec.reason
    assert st.phases[7] is Phase.LOITER


def test_a_silent_vehicle_is_lost_after_3_s_kept_alive_and_recovered() -> None:
    """Lost after 3 s of silence: no longer guided, but its last setpoints are kept
    alive (the uplink may work); when telemetry returns the link recovers and the
    vehicle is guided again at once."""
    st, rec = _station()
    acked = 0
    for k in range(120):
        t = k * 0.1
        heard = {v.id for v in st.sc.vehicles if v.id != 3 or t < 2.0 or t >= 8.0}
        for sid in heard:
            st.deliver(sid, _ideal_fix(st, sid, t))
        for sid, m in rec.sent[acked:]:  # a healthy link acknowledges what reaches it
            if sid in heard:
                st.deliver(sid, Ack(m.command, M.MAV_RESULT_ACCEPTED))
        st.step(t)
        acked = len(rec.sent)
        if k == 50:
            n_lost = len(rec.sent)
        if k == 79:
            lost_cmds = [m for sid, m in rec.sent[n_lost:] if sid == 3]
            copies = st.commanders[3].copies
    lost = [e for e in st.report.events if e.event == "link_lost"]
    assert [(e.vehicle, e.detail["silent_s"]) for e in lost] == [(3, 3.1)]
    assert abs(lost[0].t_s - 5.0) < 1e-9  # last fix at 1.9 s, silent more than 3 s
    back = [e for e in st.report.events if e.event == "link_recovered"]
    assert [(e.vehicle, e.t_s, e.detail["lost_s"]) for e in back] == [(3, 8.0, 3.0)]
    # While lost (5.1 to 7.9 s): only keep-alives of the last setpoint, once a second;
    # unanswered commands before that made the link count as lossy: 3 copies each.
    assert copies == 3
    speeds = [m.param2 for m in lost_cmds if m.command == M.MAV_CMD_GUIDED_CHANGE_SPEED]
    courses = [m.param2 for m in lost_cmds if m.command == M.MAV_CMD_GUIDED_CHANGE_HEADING]
    assert len(speeds) in (2 * copies, 3 * copies) and len(set(speeds)) == 1
    assert len(courses) in (2 * copies, 3 * copies) and len(set(courses)) == 1
    assert st.commanders[3].speed_sent_t_s >= 8.0  # commanded afresh once recovered
    assert st.report.separation_estimate.minimum is not None


def test_a_vehicle_that_leaves_guided_is_reported_and_left_alone() -> None:
    st, rec = _station()
    for v in st.sc.vehicles:
        st.deliver(v.id, _ideal_fix(st, v.id, 0.0))
    st.deliver(2, Heartbeat(12, M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_TYPE_FIXED_WING))
    st.step(0.0)
    assert [e.event for e in st.report.events if e.vehicle == 2] == ["left_guided"]
    assert 2 not in {sid for sid, _ in rec.sent}
    st.deliver(2, Heartbeat(MODE_GUIDED, M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_TYPE_FIXED_WING))
    st.step(0.1)
    assert [e.event for e in st.report.events if e.vehicle == 2][-1] == "guided_again"
    assert 2 in {sid for sid, _ in rec.sent}


def test_refusals_are_booked() -> None:
    st, _ = _station()
    st.deliver(4, Ack(M.MAV_CMD_GUIDED_CHANGE_SPEED, M.MAV_RESULT_FAILED))
    assert [r.vehicle for r in st.report.refusals] == [4]


def test_guidance_estimates_extrapolate_to_the_frame() -> None:
    est = Estimate(1.0, 0.0, 0.0, 10.0, math.pi / 2)
    x, y = est.at(1.5)
    assert abs(x) < 1e-12 and abs(y - 5.0) < 1e-12


def test_case1_in_process_gives_the_paper_timeline() -> None:
    r = run_in_process(load_scenario(CASE1))
    assert r["ok"], r["problems"]
    ev = {e["event"]: e["t_s"] for e in r["events"] if e["vehicle"] == 7}
    assert abs(ev["left_loiter"] - 12.32) < 0.01 and abs(ev["merged"] - 37.42) < 0.1
    assert r["min_separation"]["m"] >= 50.0 - 0.5


def test_frame_markers_only_from_the_simulator_in_order_and_at_most_a_frame_ahead() -> None:
    from bridge.edge import FrameMarker

    st, _ = _station()
    first = st.sc.simulated[0].id
    other = st.sc.simulated[1].id
    st.deliver(first, FrameMarker(0))
    assert st.marker == 0
    st.marker = None
    st.deliver(first, FrameMarker(0))  # asked again: answer, do not step again
    assert st.marker is None and st.marker_repeat == 0
    st.deliver(other, FrameMarker(100_000_000))  # another vehicle's
    st.deliver(first, FrameMarker(45_000_000_000))  # 45 s ahead
    st.deliver(first, FrameMarker(1000_000_000_000))  # 1000 s ahead
    assert st.marker is None and st.report.markers_refused == 3
    st.deliver(first, FrameMarker(100_000_000))
    assert st.marker == 100_000_000
    st.marker = None
    st.deliver(first, FrameMarker(50_000_000))  # older
    assert st.marker is None and st.report.markers_refused == 4


def test_a_skipped_pass_of_d_is_reported_as_a_missed_decision_window() -> None:
    """Free-running steps that fall far behind can jump over the pass of D: the run
    must not call that ok."""
    from bridge.report import build_results

    st, _ = _station()
    ts = [round(k * 0.1, 10) for k in range(160)]
    ts = [t for t in ts if not 11.0 < t < 14.0]  # UAV 7 passes D at 12.32 s
    for t in ts:
        for v in st.sc.vehicles:
            st.deliver(v.id, _ideal_fix(st, v.id, t))
        st.step(t)
    (missed,) = [e for e in st.report.events if e.event == "decision_window_missed"]
    assert missed.vehicle == 7 and missed.detail == {"pass_t_s": 12.32, "gap_s": 3.0}
    assert not st.report.decisions
    r = build_results(st.sc, st.report, st.phases, 0, None)
    assert not r["ok"]
    assert any("the pass of D at 12.32 s had no decision" in p for p in r["problems"])


class _AckingVehicle:
    """A transport whose vehicle acknowledges the heading-hold release from the
    ``ack_from``-th one on (0: never)."""

    def __init__(self, ack_from: int) -> None:
        self.ack_from = ack_from
        self.releases = 0
        self.inbox: list[bytes] = []
        self.closed_after: int | None = None
        self.mav = M.MAVLink(None, srcSystem=1, srcComponent=1)

    name = "fake:1"
    pending = property(lambda self: bool(self.inbox))

    def send(self, data: bytes) -> None:
        from mavcodec import FrameReader

        for m in FrameReader().datagram(data):
            if m.get_type() == "COMMAND_LONG" and m.command == 43002 and m.param1 == 2:
                self.releases += 1
                if self.ack_from and self.releases >= self.ack_from:
                    self.inbox.append(M.MAVLink_command_ack_message(43002, 0).pack(self.mav))

    def receive(self) -> list[Any]:
        from transport import Datagram

        out, self.inbox = [Datagram(d) for d in self.inbox], []
        return out

    def sockets(self) -> list[Any]:
        return []

    def close(self) -> None:
        self.closed_after = self.releases


def test_closing_releases_external_vehicles_until_they_acknowledge() -> None:
    from bridge.station import MavlinkStation

    sc = load_scenario(ROOT / "scenarios" / "sitl_arduplane.yaml")
    ext = sc.external[0].id
    for ack_from, released in [(2, True), (0, False)]:
        vehicle = _AckingVehicle(ack_from)
        gcs = MavlinkStation(
            sc, {ext: vehicle}, lockstep=False, clock=SteppedClock(), log=io.StringIO(), warm=False
        )  # type: ignore[dict-item]
        st = gcs.station
        st.deliver(
            ext, Heartbeat(MODE_GUIDED, M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_TYPE_FIXED_WING)
        )
        st.deliver(ext, Fix(0.0, 0.0, 100.0, 0.0, 25.0, 0.0))
        gcs.close()
        unacked = [e for e in st.report.events if e.event == "release_unacknowledged"]
        if released:
            # The first release was lost; the second was acknowledged; then it closed.
            assert vehicle.closed_after == 2 and not unacked
        else:
            assert vehicle.releases >= 6 and vehicle.closed_after == vehicle.releases
            assert [e.vehicle for e in unacked] == [ext]


def test_an_airframe_that_sideslips_is_identified_and_still_flies_its_lanes(
    monkeypatch: Any,
) -> None:
    """ArduPlane SITL's plane turns with about 0.73 of the lateral acceleration asked
    for, through roll dynamics; the simulator can fly so (SIM_LAT_RATIO, SIM_ROLL_TAU).
    The guidance identifies the ratio from telemetry and asks for that much more: the
    merge is on time and on the lane."""
    import bridge.in_process as ip
    from bridge.runner import Loop, RunOptions, run_scenario

    base = ip.sim_params

    def sideslipping(sc: Any) -> dict[str, float]:
        return {**base(sc), "SIM_LAT_RATIO": 0.73, "SIM_ROLL_TAU": 0.5}

    monkeypatch.setattr(ip, "sim_params", sideslipping)
    sc = load_scenario(CASE1)
    res = run_scenario(sc, RunOptions(loop=Loop.IN_PROCESS, quiet=True, truth_path=None))
    r = res.results
    assert r["ok"], r["problems"]
    (merged,) = [e for e in r["events"] if e["event"] == "merged"]
    assert abs(merged["t_s"] - merged["planned_t_s"]) < 0.2
    assert abs(merged["cross_track_m"]) < 2.0
    assert r["min_separation"]["m"] >= 50.0


def test_the_sideslip_seen_from_the_lanes(monkeypatch: Any, tmp_path: Path) -> None:
    import bridge.in_process as ip
    from bridge.report import truth_arrays
    from bridge.runner import Loop, RunOptions, run_scenario

    base = ip.sim_params
    for ratio, worst in [(1.0, 1.0), (0.73, 4.0)]:
        monkeypatch.setattr(
            ip,
            "sim_params",
            lambda sc, r=ratio: {**base(sc), "SIM_LAT_RATIO": r, "SIM_ROLL_TAU": 0.5},
        )
        sc = load_scenario(CASE1)
        res = run_scenario(
            sc, RunOptions(loop=Loop.IN_PROCESS, quiet=True, truth_path=tmp_path / "t.truth")
        )
        t, ids, east, north = truth_arrays(res.header, res.truth)
        j = ids.index(7)
        xy = np.array(
            [sc.anchor.en_to_corridor(a, b) for a, b in zip(east[:, j], north[:, j], strict=True)]
        )
        steady = (t > 9.0) & (t < 12.0)  # on the circle, the ratio identified
        err = np.abs(np.hypot(xy[steady, 0], xy[steady, 1]) - sc.design.loiter_radius_m)
        assert err.max() < worst, (ratio, err.max())


def test_an_external_vehicle_is_planned_with_its_own_speed_change_rate() -> None:
    sc = load_scenario(ROOT / "scenarios" / "sitl_arduplane.yaml")
    st = Station(sc, Recorder(), clock=SteppedClock(), log=io.StringIO())
    g = st.guidance
    ext, sim = sc.external[0].id, sc.simulated[0].id
    v_hi = g.v_hi
    fresh = g._planner_for(g.plans[ext])  # nothing identified yet: 0.8 m/s2, V_max - 2
    assert abs(fresh.accel_m_s2 - 0.56) < 1e-9 and fresh.top_speed_m_s == v_hi - 2.0
    # Room for plan keeping above the lowest command, and a wider merge: 0.5 s at V_m.
    assert fresh.bottom_speed_m_s == g.v_lo + 2.0
    assert fresh.merge_margin_m == 0.5 * sc.design.params.main_lane_speed_m_s
    g._accel[ext] = g._accel[sim] = 0.8  # as ArduPlane SITL changes speed
    g._top_speed[ext] = g._top_speed[sim] = 32.7  # its top speed at full throttle
    slow = g._planner_for(g.plans[ext])
    assert abs(slow.accel_m_s2 - 0.56) < 1e-9 and abs(slow.approach_accel_m_s2 - 0.56) < 1e-9
    assert abs(slow.top_speed_m_s - 30.7) < 1e-9  # type: ignore[operator]
    assert g._planner_for(g.plans[sim]) is g.planner  # the simulator's are the corridor's


def test_a_vehicle_that_stops_speeding_up_below_its_command_is_at_its_top_speed() -> None:
    st, _ = _station()
    g = st.guidance
    g._last_setpoint[1] = Setpoint(0.0, 1.0, 35.0)
    accel = g._longitudinal_accel(1, Estimate(1.0, 0.0, 0.0, 30.0, 0.0))
    for k in range(1, 50):  # 32.7 m/s and no faster, told 35
        g._longitudinal_accel(1, Estimate(1.0 + 0.1 * k, 0.0, 0.0, 32.7, 0.0))
        # Only once it has been told to go faster for TOP_SPEED_HOLD_S (from 1.1 s).
        held = (1.0 + 0.1 * k) - (1.0 + 0.1) >= fleet_mod.TOP_SPEED_HOLD_S
        assert g.top_speed_m_s(1) == (32.7 if held else g.v_hi), k
    assert g._accel.get(1, accel) == accel  # saturation is no sample of its rate


def test_a_vehicle_still_slowing_when_told_to_go_faster_is_not_at_its_top_speed() -> None:
    """An autopilot lags its speed commands: told V_min (a join's give-way), then its
    slot speed again, it slows on for a while and turns round slowly. None of that is
    its top speed (taken for one, 23.45 m/s under a slot speed of 25, a joining plane
    waited a lap for its slot)."""
    st, _ = _station()
    g = st.guidance
    v, t = 23.5, 1.0
    g._last_setpoint[1] = Setpoint(0.0, 1.0, 15.0)
    g._longitudinal_accel(1, Estimate(t, 0.0, 0.0, v, 0.0))
    for k in range(1, 80):  # 0.6 m/s2 down, told 25 at 2 s, 1 s to turn round, then up
        t = 1.0 + 0.1 * k
        if k == 10:
            g._last_setpoint[1] = Setpoint(0.0, 1.0, 25.0)
        rate = -0.6 if k < 20 else (-0.6 + 0.6 * (k - 20) / 10 if k < 30 else 0.6)
        v += rate * 0.1
        g._longitudinal_accel(1, Estimate(t, 0.0, 0.0, v, 0.0))
    assert g.top_speed_m_s(1) == g.v_hi


def _guard(
    g: Any,
    t: float,
    ests: dict[int, Estimate],
    out: dict[int, float],
    merging: Any = None,
    room_led: frozenset[int] = frozenset(),
) -> tuple[set[int], dict[int, float]]:
    out = dict(out)
    guarded = g._spacing_guard(t, ests, sorted(out), out, merging, room_led)
    return guarded, out


def test_the_spacing_guard_leaves_a_steady_train_alone() -> None:
    st, _ = _station()
    g = st.guidance
    d_s, v_m = 50.0, 25.0

    def follower(speed: float, gap: float) -> tuple[set[int], float]:
        ests = {
            1: Estimate(10.0, 0.0, 0.0, speed, 0.0),
            2: Estimate(10.0, -d_s - gap, 0.0, speed, 0.0),
        }
        guarded, out = _guard(g, 10.0, ests, {1: speed, 2: speed})
        return guarded, out[2]

    # At V_m, just over the guard's floor apart: left alone.
    assert follower(v_m, 0.5) == (set(), v_m)
    # Sped up together to V_m + 6 (room-making): the leader may drop back to V_m at
    # 3 m/s2 and the follower brakes at 0.7 of that, 2.6 m more room; with it, alone.
    assert follower(v_m + 6.0, 3.5) == (set(), v_m + 6.0)
    guarded, cap = follower(v_m + 6.0, 1.0)
    assert guarded == {2} and v_m < cap < v_m + 6.0


def test_the_spacing_guard_follows_a_braking_leader_down() -> None:
    """Draw 51 of the faults sweep: the leader brakes from V_m + 9 back to V_m while the
    one behind, 52 m back, still speeds up at V_m + 12.6. Judged on the leader's speed
    now (the old guard) the follower had room; it ended 2.3 m under d_s. Following the
    leader down to V_m, it must brake at once."""
    st, _ = _station()
    g = st.guidance
    v_m = 25.0
    ests = {
        1: Estimate(10.0, 0.0, 0.0, v_m + 9.0, 0.0),
        2: Estimate(10.0, -52.4, 0.0, v_m + 12.6, 0.0),
    }
    guarded, out = _guard(g, 10.0, ests, {1: v_m, 2: v_m + 12.6})
    assert guarded == {2} and out[2] < v_m + 12.0


def test_the_spacing_guard_takes_a_train_down_to_its_slowest_speed() -> None:
    """Draw 1502 of the traffic campaign: a UAV capped for a slow one ahead is taken
    down to that one's speed, not to its cap of the frame; the UAV behind it is judged
    on where it is taken (judged on the cap, it had room and came to 0.8 m under d_s)."""
    st, _ = _station()
    g = st.guidance
    v_m, slow = 25.0, 15.0
    train = {
        1: Estimate(10.0, 0.0, 0.0, slow, 0.0),
        2: Estimate(10.0, -64.0, 0.0, v_m, 0.0),
        3: Estimate(10.0, -119.0, 0.0, v_m, 0.0),
    }
    guarded, out = _guard(g, 10.0, train, {1: slow, 2: v_m, 3: v_m})
    assert guarded == {2, 3}
    assert slow < out[2] < v_m and out[3] < v_m
    # The same pair 2-3 with 2 flying its cap for good: 3 has room.
    alone = {2: Estimate(10.0, -64.0, 0.0, v_m, 0.0), 3: train[3]}
    guarded, _ = _guard(g, 10.0, alone, {2: out[2], 3: v_m})
    assert guarded == set()


def test_the_spacing_guard_leaves_a_gap_to_the_room_that_holds_it() -> None:
    """A UAV slowing behind an insertion under Algorithm 2 keeps its own distance to the
    one behind it (it gets back to V_m as that room runs out): the follower is not held
    back for it, unless the gap is already under the guard's floor."""
    st, _ = _station()
    g = st.guidance
    d_s, v_m, slow = 50.0, 25.0, 15.0

    def follower(gap_m: float, room_led: frozenset[int]) -> set[int]:
        ests = {
            1: Estimate(10.0, 0.0, 0.0, slow, 0.0),
            2: Estimate(10.0, -gap_m, 0.0, v_m, 0.0),
        }
        guarded, _ = _guard(g, 10.0, ests, {1: slow, 2: v_m}, room_led=room_led)
        return guarded

    assert follower(64.0, frozenset()) == {2}
    assert follower(64.0, frozenset({1})) == set()
    assert follower(d_s - 1.0, frozenset({1})) == {2}


def test_the_spacing_guard_allows_for_a_follower_still_speeding_up() -> None:
    """Draws 129 and 288 of the faults sweep (30 % loss, 0-200 ms jitter): an ahead UAV
    of a room, told V_max, went on speeding up toward the UAV in front until a cap
    reached it, and came to 2.1 m under d_s. The same pair 0.2 m over the floor: holding
    its speed it has room; speeding up until a cap takes hold, it is capped now."""
    st, _ = _station()
    g = st.guidance
    d_s, v_m = 50.0, 25.0

    def capped(told_m_s: float) -> bool:
        g._last_setpoint[2] = Setpoint(0.0, 1.0, told_m_s)
        ests = {
            1: Estimate(10.0, 0.0, 0.0, v_m, 0.0),
            2: Estimate(10.0, -(d_s + 0.25 + 0.2), 0.0, v_m, 0.0),
        }
        guarded, _ = _guard(g, 10.0, ests, {1: v_m, 2: told_m_s})
        return guarded == {2}

    assert not capped(v_m)
    assert capped(35.0)


def test_an_external_vehicle_under_the_guard_is_trimmed_for_its_bias() -> None:
    """The guard's cap is a speed to fly: an autopilot that flies 0.5 m/s over its
    command is sent the cap less its trim (sent the bare cap, a plane in a two-plane
    ArduPlane SITL run settled 1.1 m under d_s behind the UAV ahead)."""
    sc = load_scenario(ROOT / "scenarios" / "sitl_arduplane.yaml")
    st = Station(sc, Recorder(), clock=SteppedClock(), log=io.StringIO())
    g = st.guidance
    ext, sim = sc.external[0].id, sc.simulated[0].id
    d_s = sc.design.params.safety_distance_m
    v_m = sc.design.params.main_lane_speed_m_s
    y = g.corridor.main_lane_y_m
    for sid in (ext, sim):
        g.plans[sid].phase = Phase.MAIN
    fleet = {
        sim: Estimate(10.0, 0.0, y, v_m, 0.0),
        ext: Estimate(10.0, -(d_s - 1.0), y, v_m, 0.0),  # 1 m under d_s behind it
    }

    def sent(trim_m_s: float) -> float:
        g.plans[ext].speed_trim_m_s = trim_m_s
        return g._main_lane_speeds(10.0, fleet)[ext]

    bare = sent(0.0)
    assert bare < v_m - 0.5  # capped under V_m: it drops back
    assert sent(-0.5) == pytest.approx(bare - 0.5)


def test_an_external_vehicles_trim_does_not_wind_up_on_a_speed_change() -> None:
    """The trim takes out an autopilot's bias, not its lag: a plane still speeding up
    toward a V_max command it has held for 11 s (at 0.6 m/s2) keeps no trim, and one
    flying 0.5 m/s over a held command is trimmed down. Wound up on the lag, the trim
    reached +2 m/s and the plane was told V_m + 2 behind the UAV ahead (ArduPlane
    airframe campaign draw 15, 1.7 m under d_s)."""
    sc = load_scenario(ROOT / "scenarios" / "sitl_arduplane.yaml")
    st = Station(sc, Recorder(), clock=SteppedClock(), log=io.StringIO())
    g = st.guidance
    plan = g.plans[sc.external[0].id]
    v_m, y = sc.design.params.main_lane_speed_m_s, g.corridor.main_lane_y_m
    v_hi = g.v_hi
    for k in range(110):
        t = 10.0 + 0.1 * k
        speed = min(v_m + 0.6 * 0.1 * k, v_hi)
        sent = g._trimmed(plan, Estimate(t, 0.0, y, speed, 0.0), t, v_hi)
        assert plan.speed_trim_m_s == 0.0 and sent == v_hi
    for k in range(100):
        t = 30.0 + 0.1 * k
        sent = g._trimmed(plan, Estimate(t, 0.0, y, v_m + 0.5, 0.0), t, v_m)
    assert -0.5 < plan.speed_trim_m_s < -0.2 and sent < v_m - 0.2


def test_the_spacing_guard_allows_for_a_late_fix() -> None:
    st, _ = _station()
    g = st.guidance
    v_m = 25.0

    def follower_cap(age_s: float) -> float:
        ests = {
            1: Estimate(10.0, 0.0, 0.0, v_m, 0.0),
            2: Estimate(10.0 - age_s, -51.75 - 27.0 * age_s, 0.0, v_m + 2.0, 0.0),
        }
        _, out = _guard(g, 10.0, ests, {1: v_m, 2: v_m + 2.0})
        return out[2]

    # The same pair at the same place now, closing at 2 m/s 1.5 m over the floor: from
    # a fresh fix it still has room; from a fix 0.5 s old it closes 1 m more before a
    # cap reaches it, so it is capped now.
    assert follower_cap(0.0) == v_m + 2.0
    assert follower_cap(0.5) < v_m + 2.0


def test_a_leaver_on_its_link_is_followed_before_it_merges() -> None:
    """Draw 65 of the faults sweep: a leaver 5 m late on its transit link merged 2.7 m
    under d_s ahead of a main-lane UAV that the guard saw only after the merge. Now a
    leaver late on its link is followed; one on its plan is not (its plan holds)."""
    st, _ = _station()
    g = st.guidance
    c = g.corridor
    v_m = 25.0
    plan = g.plans[7]
    plan.phase = Phase.OUTGOING
    plan.out_s_m = c.outgoing_path_m - 60.0  # on the transit link, 60 m short of Q
    plan.out_s_t_s = 10.0
    assert plan.out_s_m > c.outgoing_lane_m

    planned_s_m = plan.out_s_m + 5.0

    class Plan:  # its committed plan, 5 m further along by now
        start_t_s = 0.0

        def s_at(self, tau: Any) -> Any:
            return np.asarray(planned_s_m)

        def s_at_s(self, tau: float) -> float:
            return planned_s_m

    plan.committed = Plan()  # type: ignore[assignment]
    q_x, y = c.Q[0], c.main_lane_y_m
    ests = {
        7: Estimate(10.0, 0.0, 0.0, v_m, 0.0),  # where it is in 2-D does not matter
        5: Estimate(10.0, q_x - 60.0 - 48.0, y, v_m + 1.0, 0.0),  # 48 m behind it
    }
    merging = g._merging(10.0, ests)
    assert set(merging) == {7}
    # As the main-lane UAV it will be: its path still to fly short of Q.
    assert abs(merging[7][0].x_m - (q_x - 60.0)) < 1e-9
    guarded, out = _guard(g, 10.0, {5: ests[5]}, {5: v_m}, merging)
    assert guarded == {5} and out[5] < v_m
    # Without the leaver, nothing ahead: no cap. On its plan, it is left out.
    guarded, out = _guard(g, 10.0, {5: ests[5]}, {5: v_m})
    assert guarded == set() and out[5] == v_m
    plan.out_s_m += 5.0
    assert g._merging(10.0, ests) == {}


def test_a_leaver_lagging_its_plans_speed_up_is_followed_before_it_is_late() -> None:
    """Faults draw 19: a leaver in its last speed-up before Q (3 m/s2, commands lost)
    fell behind its plan, and the guard saw it only once it was 1 m late, 1.3 s before
    the closest approach: the main-lane UAV behind it came to 1.1 m under d_s. A leaver
    0.4 m late but 2 m/s slower than its plan will be over 1 m late before a cap takes
    hold, so it is followed now; on its plan's speed it is not."""
    st, _ = _station()
    g = st.guidance
    c = g.corridor
    plan = g.plans[7]
    plan.phase = Phase.OUTGOING
    plan.out_s_m = c.outgoing_path_m - 60.0
    plan.out_s_t_s = 10.0

    class Plan:  # 0.4 m further along than the leaver, speeding up: 25 m/s at its fix
        start_t_s = 0.0

        def s_at_s(self, tau: float) -> float:
            return plan.out_s_m + 0.4 + 25.0 * (tau - 10.0) + 1.5 * (tau - 10.0) ** 2

    plan.committed = Plan()  # type: ignore[assignment]
    for speed_m_s, followed in ((23.0, True), (25.0, False)):
        ests = {7: Estimate(10.0, 0.0, 0.0, speed_m_s, 0.0)}
        assert (7 in g._merging(10.0, ests)) is followed, speed_m_s


def _auto_slot_station(tmp_path: Path, others: dict[int, int]) -> Station:
    """The SITL scenario with its external vehicle on ``slot: auto`` and the simulated
    loiter vehicles ``others`` (id: slot)."""
    doc = yaml.safe_load((ROOT / "scenarios" / "sitl_arduplane.yaml").read_text())
    for v in doc["vehicles"]:
        if v.get("source") == "external":
            v["slot"] = "auto"
    doc["vehicles"] += [{"id": sid, "lane": "loiter", "slot": k} for sid, k in others.items()]
    path = tmp_path / "auto.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return Station(load_scenario(path), Recorder(), clock=SteppedClock(), log=io.StringIO())


def test_slot_auto_takes_the_free_slot_the_vehicle_reaches_soonest(tmp_path: Path) -> None:
    st = _auto_slot_station(tmp_path, {20: 1})
    g = st.guidance
    plan = g.plans[1]
    r = g.design.loiter_radius_m
    # On the circle 10 m ahead of slot 1 (taken) and so 10 m + a slot spacing ahead of
    # the slot behind it: the nearest free slot is the one in front of it, a slot
    # spacing - 10 m ahead, closed by speeding up (the long way round by slowing costs
    # more).
    a = g.slots.angle_rad(1, 0.0) + 10.0 / r
    x, y = r * math.cos(a), r * math.sin(a)
    g._choose_slot(plan, 0.0, x, y, a + math.pi / 2)
    costs = {
        k: g._slot_close_s(1, g.slots.along_track_error_m(k, 0.0, x, y))
        for k in range(g.slots.count)
        if k != 1
    }
    assert plan.slot == min(costs, key=lambda k: costs[k]) and plan.slot != 1
    (ev,) = [e for e in g._events if e.event == "slot_chosen"]
    assert ev.detail["slot"] == plan.slot and ev.detail["near"] is True
    # On the circle, the choice is made: it is not changed again.
    chosen = plan.slot
    g._choose_slot(plan, 5.0, -x, -y, a - math.pi / 2)
    assert plan.slot == chosen


def test_slot_auto_is_chosen_again_once_near_the_circle(tmp_path: Path) -> None:
    st = _auto_slot_station(tmp_path, {})
    g = st.guidance
    plan = g.plans[1]
    r = g.design.loiter_radius_m
    g._choose_slot(plan, 0.0, 0.0, -(r + 400.0), 0.0)  # far below the circle
    first = plan.slot
    assert first is not None and not plan.slot_near
    # It comes in half a lap from where it started: the slot there is another.
    a = math.atan2(-(r + 400.0), 0.0) + math.pi
    x, y = (r + 10.0) * math.cos(a), (r + 10.0) * math.sin(a)
    g._choose_slot(plan, 0.0, x, y, a + math.pi / 2)
    assert plan.slot_near and plan.slot != first
    assert abs(g.slots.along_track_error_m(plan.slot, 0.0, x, y)) <= math.pi * r / g.slots.count


def test_slot_auto_is_chosen_again_once_on_the_holding_ring(tmp_path: Path) -> None:
    """From inside the circle the first choices are made before the vehicle knows where
    it comes onto the ring: once it flies the ring (within 10 m, its course within 20
    degrees of the ring's), the slot whose come-in window is soonest is taken; once."""
    st = _auto_slot_station(tmp_path, {})
    g = st.guidance
    plan = g.plans[1]
    assert g.ring is not None
    radius = g.ring[0]
    g._choose_slot(plan, 0.0, 0.0, 5.0, math.pi)  # near the centre, flying west
    plan.join_ring = True  # as _join_ring sets it: bound for the ring
    a = 0.3
    x, y = radius * math.cos(a), radius * math.sin(a)
    g._choose_slot(plan, 10.0, x, y, a - math.pi / 2)  # on the ring the wrong way round
    assert plan.slot_near and not plan.slot_ring_checked  # the "near" choice only
    g._choose_slot(plan, 10.0, x, y, a + math.pi / 2)
    assert plan.slot_ring_checked
    assert plan.slot is not None
    reach = g._slot_close_s(1, g.slots.along_track_error_m(plan.slot, 10.0, x, y), True)
    others = [
        g._slot_close_s(1, g.slots.along_track_error_m(k, 10.0, x, y), True)
        for k in range(g.slots.count)
    ]
    assert reach <= min(others) + 3.0  # the soonest (give or take the switch margin)
    chosen = plan.slot
    g._choose_slot(plan, 40.0, x, y, a + math.pi / 2)
    assert plan.slot == chosen  # once


def test_a_vehicle_on_the_circle_flying_the_wrong_way_goes_by_the_ring(tmp_path: Path) -> None:
    st = _auto_slot_station(tmp_path, {})
    g = st.guidance
    plan = g.plans[1]
    plan.slot = 0
    r = g.design.loiter_radius_m
    a = g.slots.angle_rad(0, 0.0)
    x, y = r * math.cos(a), r * math.sin(a)
    wrong = Estimate(0.0, x, y, 25.0, a - math.pi / 2)
    assert g._join_ring(plan, wrong, 0.0, x, y, 0.0) is not None and plan.join_ring
    plan.join_ring = False
    right = Estimate(0.0, x, y, 25.0, a + math.pi / 2)
    assert g._join_ring(plan, right, 0.0, x, y, 0.0) is None and plan.join_descending


def test_slot_auto_is_only_for_joining_vehicles_and_counts_against_the_slots(
    tmp_path: Path,
) -> None:
    doc = yaml.safe_load((ROOT / "scenarios" / "paper_case1.yaml").read_text())
    loiter = next(v for v in doc["vehicles"] if v["lane"] == "loiter")
    loiter["slot"] = "auto"
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(
        ScenarioError, match=r"vehicles\[\d+\]\.slot: 'auto' is for a vehicle that joins in flight"
    ):
        load_scenario(path)
    loiter["start"] = {"x_m": 300.0, "y_m": -250.0, "heading_deg": 270.0}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    assert next(v for v in load_scenario(path).vehicles if v.slot_auto).joins
    doc = yaml.safe_load((ROOT / "scenarios" / "sitl_arduplane.yaml").read_text())
    for v in doc["vehicles"]:
        if v.get("source") == "external":
            v["slot"] = "auto"
    slots = doc["corridor"]["slots"]
    doc["vehicles"] += [{"id": 30 + k, "lane": "loiter", "slot": k} for k in range(slots)]
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(ScenarioError, match=f"{slots + 1} loiter vehicles for {slots} slots"):
        load_scenario(path)


def test_no_decision_while_a_vehicle_is_still_joining(tmp_path: Path) -> None:
    """A joining vehicle is on no lane yet, so a plan cannot be verified against it: a
    loiter UAV's pass of D is deferred, with the reason, until every join is done."""
    st = _auto_slot_station(tmp_path, {20: 1})
    g = st.guidance
    plan = g.plans[20]
    plan.request_t_s = 0.0
    t_pass = g.slots.next_pass_of_d(1, 0.0)
    fleet = {}
    for v in st.sc.simulated:
        f = _ideal_fix(st, v.id, t_pass)
        fleet[v.id] = Estimate(f.t_s, f.x_m, f.y_m, f.speed_m_s, f.course_rad)
    fleet[1] = Estimate(t_pass, 0.0, -600.0, 25.0, 0.0)  # the external, 500 m off
    assert g.plans[1].phase is Phase.JOIN
    g._maybe_decide(plan, t_pass, fleet)
    (dec,) = g._decisions
    assert dec.kind.value == "defer" and "1 still joining" in (dec.reason or "")
    assert plan.phase is Phase.LOITER


def test_a_joining_vehicle_off_the_circle_waits_on_the_ring_and_comes_in_timed(
    tmp_path: Path,
) -> None:
    """From 400 m outside the circle, the join goes by the holding ring d_s + 10 m
    outside it, flown at V_s; the vehicle leaves it when its slot is the ring's lead
    behind it, and never goes back."""
    st = _auto_slot_station(tmp_path, {})
    g = st.guidance
    plan = g.plans[1]
    plan.slot_auto, plan.slot = False, 0
    ring = g.ring
    assert ring is not None
    radius, lead, _window = ring
    r_l = g.design.loiter_radius_m
    assert radius == r_l + g.design.params.safety_distance_m + 10.0
    far = Estimate(0.0, 0.0, -(r_l + 400.0), 25.0, 0.0)
    _cmd, speed = g._loiter(plan, far, 0.0, far.x_m, far.y_m)
    assert plan.join_ring and speed == g.design.params.slot_speed_m_s
    assert [e.event for e in g._events] == ["join_holding"]
    # On the ring, its slot too far behind: it holds there.
    slot_a = g.slots.angle_rad(0, 10.0)
    a = slot_a + (lead + 40.0) / r_l
    on = Estimate(10.0, radius * math.cos(a), radius * math.sin(a), 25.0, a + math.pi / 2)
    g._loiter(plan, on, 10.0, on.x_m, on.y_m)
    assert plan.join_ring and not plan.join_descending
    # The slot the lead behind it: it comes in, for good.
    a = slot_a + (lead - 5.0) / r_l
    on = Estimate(10.0, radius * math.cos(a), radius * math.sin(a), 25.0, a + math.pi / 2)
    g._loiter(plan, on, 10.0, on.x_m, on.y_m)
    assert plan.join_descending and not plan.join_ring
    assert g._events[-1].event == "join_coming_in"
    a = slot_a + 200.0 / r_l  # far from its slot again: it stays on the circle's join
    g._loiter(plan, on, 10.0, radius * math.cos(a), radius * math.sin(a))
    assert not plan.join_ring


def test_a_joining_vehicle_on_the_circle_near_its_slot_comes_straight_in(
    tmp_path: Path,
) -> None:
    st = _auto_slot_station(tmp_path, {})
    g = st.guidance
    plan = g.plans[1]
    plan.slot_auto, plan.slot = False, 0
    r_l = g.design.loiter_radius_m
    a = g.slots.angle_rad(0, 0.0) + 20.0 / r_l  # 20 m ahead of its slot, on the circle
    est = Estimate(0.0, r_l * math.cos(a), r_l * math.sin(a), 25.0, a + math.pi / 2)
    g._loiter(plan, est, 0.0, est.x_m, est.y_m)
    assert plan.join_descending and not plan.join_ring
    assert not [e for e in g._events if e.event == "join_holding"]


def test_a_joining_vehicle_gives_way_by_speed_to_a_predicted_conflict(tmp_path: Path) -> None:
    """The join guard: a joining vehicle on a course that crosses another vehicle's at
    the same time changes speed until its own command is predicted clear; of two
    joining vehicles only the one with the higher id gives way."""
    from bridge.guidance.fleet import JOIN_GUARD_BUFFER_M, Setpoint

    st = _auto_slot_station(tmp_path, {})
    g = st.guidance
    assert g.plans[1].phase is Phase.JOIN and g.plans[2].phase is Phase.MAIN
    d_s = g.design.params.safety_distance_m
    # Both 275 m from the crossing at 25 m/s: there together in 11 s.
    joiner = Estimate(0.0, 0.0, -275.0, 25.0, math.pi / 2)
    other = Estimate(0.0, -275.0, 0.0, 25.0, 0.0)
    fleet = {1: joiner, 2: other}
    setpoints = {1: Setpoint(math.pi / 2, 0.0, 25.0), 2: Setpoint(0.0, 0.0, 25.0)}
    g._join_guard(0.0, fleet, setpoints)
    given = setpoints[1].speed_m_s
    assert given in (g.v_lo, g.top_speed_m_s(1)) and setpoints[2].speed_m_s == 25.0
    (event,) = [e for e in g._events if e.event == "join_give_way"]
    assert event.detail["to"] == 2 and event.detail["predicted_m"] < d_s
    assert event.detail["predicted_m"] < 1.0 and event.detail["clears_m"] > d_s
    # Held while its own command would still bring them within d_s + buffer (+ release).
    setpoints = {1: Setpoint(math.pi / 2, 0.0, 25.0), 2: Setpoint(0.0, 0.0, 25.0)}
    g._join_guard(0.1, fleet, setpoints)
    assert setpoints[1].speed_m_s == given
    # Far apart: left alone, and released.
    fleet = {1: joiner, 2: Estimate(0.0, -2000.0, 0.0, 25.0, 0.0)}
    setpoints = {1: Setpoint(math.pi / 2, 0.0, 25.0), 2: Setpoint(0.0, 0.0, 25.0)}
    g._join_guard(0.2, fleet, setpoints)
    assert setpoints[1].speed_m_s == 25.0 and g._join_guarded == {}
    # Two joining vehicles: the higher id gives way, the lower keeps its command.
    g.plans[2].phase = Phase.JOIN
    fleet = {1: joiner, 2: other}
    setpoints = {1: Setpoint(math.pi / 2, 0.0, 25.0), 2: Setpoint(0.0, 0.0, 25.0)}
    g._join_guard(0.3, fleet, setpoints)
    assert setpoints[1].speed_m_s == 25.0 and setpoints[2].speed_m_s != 25.0
    path_1 = [(1, g._path(1, joiner, 0.3, 25.0))]
    assert g._closest(2, other, 0.3, setpoints[2].speed_m_s, path_1)[0] > d_s
    assert g._closest(2, other, 0.3, 25.0, path_1)[0] < d_s + JOIN_GUARD_BUFFER_M


def test_a_joining_vehicle_that_speed_cannot_clear_gives_way_by_course(tmp_path: Path) -> None:
    """Head on, 400 m apart at 25 m/s each, an airframe that changes speed at 0.6 m/s2:
    no speed keeps them apart (it changes only where they meet). The joining vehicle
    turns off instead, holds that course (not one taken again off its turning course
    each frame) while its own command would bring them within d_s + buffer, and takes
    its command again once past."""
    from bridge.guidance.fleet import JOIN_GUARD_BUFFER_M, JOIN_GUARD_RELEASE_M, Setpoint

    st = _auto_slot_station(tmp_path, {})
    g = st.guidance
    g._accel[1] = g._accel[2] = 0.6
    d_s = g.design.params.safety_distance_m
    joiner = Estimate(0.0, 0.0, -200.0, 25.0, math.pi / 2)
    other = Estimate(0.0, 0.0, 200.0, 25.0, -math.pi / 2)
    fleet = {1: joiner, 2: other}
    setpoints = {1: Setpoint(math.pi / 2, 1.0, 25.0), 2: Setpoint(-math.pi / 2, 0.0, 25.0)}
    for v in (g.v_lo, g.top_speed_m_s(1), 25.0):
        path_2 = [(2, g._path(2, other, 0.0, 25.0, -math.pi / 2))]
        assert g._closest(1, joiner, 0.0, v, path_2, math.pi / 2)[0] < 0.5 * d_s
    g._join_guard(0.0, fleet, setpoints)
    sp = setpoints[1]
    (event,) = [e for e in g._events if e.event == "join_give_way"]
    assert abs(event.detail["course_change_deg"]) >= 45.0
    assert event.detail["clears_m"] >= d_s + JOIN_GUARD_BUFFER_M + JOIN_GUARD_RELEASE_M
    assert sp.lat_accel_m_s2 == g.gains.accel_max_m_s2  # turned off at its bank limit
    held = g._join_guarded[1]
    assert held == (sp.speed_m_s, sp.course_rad)
    # A frame later, turning off: the same course, not one further round.
    turned = Estimate(0.1, 0.0, -197.5, 25.0, math.pi / 2 + 0.05, turn_rate_rad_s=0.5)
    setpoints = {1: Setpoint(math.pi / 2, 1.0, 25.0), 2: Setpoint(-math.pi / 2, 0.0, 25.0)}
    g._join_guard(0.1, {1: turned, 2: other.advanced(0.1)}, setpoints)
    assert g._join_guarded[1] == held and setpoints[1].course_rad == held[1]
    # Past each other and apart: its own command again.
    past = Estimate(20.0, 120.0, 300.0, 25.0, math.pi / 2)
    gone = Estimate(20.0, 0.0, -300.0, 25.0, -math.pi / 2)
    setpoints = {1: Setpoint(math.pi / 2, 1.0, 25.0), 2: Setpoint(-math.pi / 2, 0.0, 25.0)}
    g._join_guard(20.0, {1: past, 2: gone}, setpoints)
    assert setpoints[1] == Setpoint(math.pi / 2, 1.0, 25.0) and g._join_guarded == {}


def _bank_check(roll_limit_deg: float) -> tuple[Station, str]:
    """An ArduPlane-profile vehicle's parameters, as read over PARAM, checked against
    ``scenarios/sitl_arduplane.yaml`` (80 m transit links at 35 m/s)."""
    sc = load_scenario(ROOT / "scenarios" / "sitl_arduplane.yaml")
    log = io.StringIO()
    st = Station(sc, Recorder(), clock=SteppedClock(), log=log)
    ls = st.links[sc.external[0].id]
    ls.profile, ls.discovered = "arduplane", True
    ls.params = {"AIRSPEED_MIN": 14.0, "AIRSPEED_MAX": 36.0, "ROLL_LIMIT_DEG": roll_limit_deg}
    st.check_params()
    assert ls.params_checked
    return st, log.getvalue()


def test_a_bank_limit_for_coordinated_turns_only_is_flown_with_a_warning() -> None:
    """The lanes need 57.4 deg of bank in coordinated turns and 64.9 deg on ArduPlane
    SITL's default plane, which turns with 0.73 of its bank's lateral acceleration:
    under the first the run stops, between the two it is warned (a real aircraft may
    sideslip less), over both it is flown."""
    with pytest.raises(ServiceAbort, match=r"need 57\.4 deg of bank.*ROLL_LIMIT_DEG >= 58"):
        _bank_check(45.0)
    st, log = _bank_check(60.0)
    assert "warning: ROLL_LIMIT_DEG 60 holds the lanes (57.4 deg) only in coordinated" in log
    assert "would need 64.9 deg: set ROLL_LIMIT_DEG >= 65" in log
    (short,) = [e for e in st.report.events if e.event == "bank_limit_short"]
    assert short.detail == {
        "roll_limit_deg": 60.0,
        "coordinated_deg": 57.4,
        "sideslipping_deg": 64.9,
    }
    st, log = _bank_check(65.0)
    assert "warning" not in log and "fit the corridor" in log
    assert not [e for e in st.report.events if e.event == "bank_limit_short"]


def test_the_inline_main_lane_follower_is_the_line_law_to_the_bit() -> None:
    """``FleetGuidance._follow_main`` (every main-lane vehicle, every frame) is
    ``_follow`` on the main lane worked out inline: the same course, the same lateral
    limit and the same cross-track integral after it, on and off the lane, within the
    integral's band and outside it, from a fresh integral and a wound-up one."""
    import random

    from bridge.corridor.lanes import Lane

    st, _ = _station()
    g = st.guidance
    rng = random.Random(3)
    for k in range(2000):
        sid = 1 + k % 7
        x, y = (
            rng.uniform(-900.0, 900.0),
            rng.choice([0.0, rng.gauss(0.0, 4.0), rng.uniform(-60, 60)]),
        )
        speed = rng.uniform(10.0, 35.0)
        if k % 5 == 0:
            g._cross_int.pop(sid, None)
        elif k % 5 == 1:  # wound up, to either side, past its cap too
            g._cross_int[sid] = (g.corridor.segments[Lane.MAIN], rng.uniform(-600.0, 600.0))
        held = dict(g._cross_int)
        course, lat = g._follow_main(sid, x, y, speed)
        after = g._cross_int[sid]
        g._cross_int = held
        cmd = g._follow(sid, Lane.MAIN, x, y, Estimate(0.0, x, y, speed, rng.uniform(-3, 3)))
        assert (course, lat) == (cmd.course_rad, cmd.lat_accel_m_s2)
        assert g._cross_int[sid] == after


def test_plans_allow_for_the_fleets_command_latency() -> None:
    """The station hands the guidance the median of the commandable vehicles' peak
    change-to-ACK times; a decision's spacing buffer grows by that latency (at most
    ``COMMAND_LATENCY_MAX_S``) times the command range's speed difference, and on a
    clean lockstep link (every ACK read before the next step: no latency) it is the
    planner as configured. (Through faults: ``tests/test_faults.py``.)"""
    from bridge.guidance.fleet import COMMAND_LATENCY_MAX_S

    st, _rec = _station()
    t = 0.0
    while t < 2.0:
        for v in st.sc.vehicles:
            st.deliver(v.id, _ideal_fix(st, v.id, t))
        st.step(t)
        for sid, commander in st.commanders.items():  # every command acknowledged at once
            for command in list(commander.unacked):
                st.deliver(sid, Ack(command, M.MAV_RESULT_ACCEPTED))
        t = round(t + 0.1, 10)
    g = st.guidance
    assert g.command_latency_s == 0.0
    assert g._planner_for_links() is g.planner
    for k, commander in enumerate(st.commanders.values()):
        commander.ack_peak_s = [0.1, 0.2, 0.4, 0.4, 0.5, 2.0, 3.0][k]
    st.step(t)
    assert g.command_latency_s == 0.4  # the median of the seven
    buffer = g._planner_for_links().buffer_m
    assert buffer == pytest.approx(g.planner.buffer_m + 0.4 * (g.v_hi - g.v_lo))
    g.command_latency_s = 5.0
    capped = g._planner_for_links().buffer_m
    assert capped == pytest.approx(g.planner.buffer_m + COMMAND_LATENCY_MAX_S * (g.v_hi - g.v_lo))


_TIGHT_LOITER = """name: tight-loiter
duration_s: 200
corridor:
  origin: {lat_deg: 9.41439, lon_deg: -167.51131, alt_m: 614.5}
  main_lane_bearing_deg: 111.856
  slots: 3
  safety_distance_m: 19.924
  speed_min_m_s: 12.68
  speed_max_m_s: 20.44
  main_lane_speed_m_s: 17.36
  slot_speed_m_s: 13.9
  transit_link_radius_m: 99.698
  patch_length_m: 895.938
  slot_phase_deg: 126.399
vehicles:
  - {id: 1, lane: main, x_m: -1300}
  - {id: 2, lane: main, x_m: -1900}
  - {id: 3, lane: loiter, slot: 0}
  - {id: 4, lane: loiter, slot: 1}
requests:
  - {vehicle: 4, reinsert_after_s: 20}
"""
"""A 13.3 m loiter circle flown at 13.9 m/s (1.05 rad/s, most of what the simulator's
airframe turns through its 1 s course loop at the arc law's 60 degree lead), from edge
spec draw 161's corridor."""


def test_a_course_loop_turn_on_a_tight_circle_is_not_read_as_a_sideslip() -> None:
    """On the tight circle the simulated vehicles turn as fast as their course loop
    does, under the limit the arc law asks for; those frames are no samples of a
    sideslip (``LAT_RATIO_COURSE_TAU_S``): the airframe's ratio stays 1, and the leaver
    flies its 100 m transit link on the lane and merges on time. (Read as samples, the
    ratio came to 0.64, the limits were inflated by it, and the leaver flew the link
    7 m inside and merged late.)"""
    from bridge.scenario import parse_scenario

    sc = parse_scenario(_TIGHT_LOITER, "tight-loiter")
    lowest: dict[int, float] = {}

    def on_step(station: Station) -> None:
        for sid, r in station.guidance._lat_ratio.items():
            lowest[sid] = min(lowest.get(sid, 1.0), r)

    run = fly_in_process(sc, log=io.StringIO(), on_step=on_step)
    assert min(lowest.values(), default=1.0) > 0.95, lowest
    events = run.station.report.events
    (merged,) = [e for e in events if e.event == "merged" and e.vehicle == 4]
    assert abs(merged.t_s - merged.detail["planned_t_s"]) < 0.2, merged
    assert abs(merged.detail["cross_track_m"]) < 1.0, merged
