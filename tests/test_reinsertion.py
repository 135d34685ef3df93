"""Algorithm 1 and 2 against SPEC section 7, and the verifying planner."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.corridor import Corridor, Lane
from bridge.guidance.insertion import Kind, candidates, find_patch, paper_choice
from bridge.guidance.making_room import RoomPlan, making_room_speeds
from bridge.guidance.planner import PlannerConfig, plan_reinsertion
from bridge.guidance.prediction import RouteVehicle, Traffic
from tests.conftest import CASE1_UPSTREAM_M, CASE2_UPSTREAM_M, main_lane_traffic


def _patch(corridor: Corridor, upstream: tuple[float, ...]):  # type: ignore[no-untyped-def]
    return find_patch(corridor.design, np.asarray(upstream))


def test_case1_paper_choice_is_the_gap_between_5_and_6(corridor: Corridor) -> None:
    patch = _patch(corridor, CASE1_UPSTREAM_M)
    assert patch.gaps_m() == pytest.approx((15, 53, 53, 53, 53, 171, 22))
    c = paper_choice(patch, 25.0, 50.0)
    assert c is not None
    assert c.kind is Kind.GAP
    assert c.gap_index == 5
    assert c.t_out_s == pytest.approx(25.10)
    assert corridor.outgoing_path_m / c.t_out_s == pytest.approx(17.57, abs=0.005)
    assert c.insert_at_m == pytest.approx(627.5)


def test_case2_paper_choice_compresses_into_h5(corridor: Corridor) -> None:
    patch = _patch(corridor, CASE2_UPSTREAM_M)
    assert patch.gaps_m() == pytest.approx((25, 80, 80, 80, 95, 55, 5))
    c = paper_choice(patch, 25.0, 50.0)
    assert c is not None
    assert c.kind is Kind.COMPRESS
    assert c.h == 5
    assert c.t_out_s == pytest.approx(25.40)
    assert corridor.outgoing_path_m / c.t_out_s == pytest.approx(17.36, abs=0.005)


def test_planner_case1(corridor: Corridor) -> None:
    dec = plan_reinsertion(corridor, main_lane_traffic(CASE1_UPSTREAM_M))
    assert dec.kind is Kind.GAP
    assert dec.t_out_s == pytest.approx(25.10)
    assert dec.v_out_m_s == pytest.approx(17.57, abs=0.005)
    assert dec.h is None
    assert dec.merge_t_s == pytest.approx(37.42)
    # The paper's constant V_out passes vehicle 5 at 51.6 m on the transit link, under
    # d_s + buffer = 52 m: the same t_out with a profile that blends back to V_m.
    assert dec.profile is not None and dec.profile.kind.value == "blend"
    assert len(dec.rejected) == 1 and "constant" in dec.rejected[0]
    assert dec.predicted is not None and dec.predicted.m >= 52.0 - 0.05
    j = dec.to_json()
    assert {"vehicle", "t_s", "kind", "t_out_s", "v_out_m_s", "h", "insert_at_m"} <= set(j)
    assert j["kind"] == "gap" and j["t_out_s"] == 25.1 and j["v_out_m_s"] == 17.57


def test_planner_case2_without_buffer_is_the_papers_plan(corridor: Corridor) -> None:
    dec = plan_reinsertion(corridor, main_lane_traffic(CASE2_UPSTREAM_M), PlannerConfig(buffer_m=0))
    assert dec.kind is Kind.COMPRESS
    assert dec.h == 5
    assert dec.t_out_s == pytest.approx(25.40)
    assert dec.v_out_m_s == pytest.approx(17.36, abs=0.005)
    assert dec.room is not None
    assert dec.room.ahead_ids == (1, 2, 3, 4)
    assert dec.room.behind_ids == (5, 6)
    # Packed at exactly d_s, as the paper plans: no margin left, but not lost.
    assert dec.predicted is not None and dec.predicted.m >= 50.0 - 0.05


def test_planner_case2_with_the_default_buffer(corridor: Corridor) -> None:
    dec = plan_reinsertion(corridor, main_lane_traffic(CASE2_UPSTREAM_M))
    assert dec.kind is Kind.COMPRESS and dec.h == 5
    # t_out = (735 - 2 x (50 + 2)) / 25
    assert dec.t_out_s == pytest.approx(25.24)
    assert dec.v_out_m_s == pytest.approx(441.0 / 25.24)
    assert dec.room is not None
    assert dec.room.ahead_ids == (1, 2, 3, 4)
    assert dec.room.behind_ids == (5, 6)
    # The constant profile merges ahead of UAV 5 at 17.5 m/s and is then caught up
    # while it accelerates to V_m: the planner blends to V_m before the merge instead.
    assert dec.profile is not None and dec.profile.kind.value == "blend"
    assert dec.profile.final_m_s == pytest.approx(25.0)
    assert any("constant" in r and "between 5 and 99" in r for r in dec.rejected)
    assert dec.predicted is not None and dec.predicted.m >= 50.0


def test_patch_too_full_defers_to_the_next_lap(corridor: Corridor) -> None:
    upstream = tuple(320.0 + 51.0 * i for i in range(9))  # 9 UAVs in 420 m
    dec = plan_reinsertion(corridor, main_lane_traffic(upstream), PlannerConfig(buffer_m=0))
    assert dec.kind is Kind.DEFER
    assert "patch full" in dec.reason and "9 x 50" in dec.reason
    assert dec.next_attempt_s == pytest.approx(12.32 + 2 * math.pi * 100 / 25)


def test_empty_patch_inserts_at_the_front(corridor: Corridor) -> None:
    dec = plan_reinsertion(corridor, main_lane_traffic((100.0, 900.0)))
    assert dec.kind is Kind.FRONT
    # V_max cannot be reached at once from V_s = 25 m/s: t_out moves back within the gap.
    assert dec.t_out_s is not None and dec.t_out_s >= 315.0 / 25.0
    assert "moved" in dec.reason


def test_end_insertion(corridor: Corridor) -> None:
    # Packed at d_s from the patch front: only the end of the patch has room.
    upstream = (316.0, 367.0, 418.0, 469.0, 520.0, 571.0, 622.0)
    patch = _patch(corridor, upstream)
    cands = candidates(patch, 25.0, 52.0)
    assert [c.kind for c in cands][:1] == [Kind.END]
    dec = plan_reinsertion(corridor, main_lane_traffic(upstream))
    assert dec.paper_kind is Kind.END
    assert dec.kind in (Kind.END, Kind.COMPRESS, Kind.DEFER)
    if dec.kind is not Kind.DEFER:
        assert dec.predicted is not None and dec.predicted.m >= 50.0


def test_neighbour_just_outside_the_patch_is_seen(corridor: Corridor) -> None:
    # The paper's in-patch check sees a free patch front; a UAV 20 m ahead of d_Pmin
    # (outside the patch) would be 20 m from the insertion point at the merge.
    traffic = main_lane_traffic((295.0, 500.0, 560.0, 620.0, 680.0))
    patch = _patch(corridor, traffic.main_upstream_m)
    assert paper_choice(patch, 25.0, 52.0) is not None
    assert paper_choice(patch, 25.0, 52.0).kind is Kind.FRONT  # type: ignore[union-attr]
    dec = plan_reinsertion(corridor, traffic)
    assert dec.paper_kind is Kind.FRONT
    assert any(r.startswith("front") and "between 1 and 99" in r for r in dec.rejected)
    assert dec.kind is not Kind.FRONT or (dec.insert_at_m or 0) >= 295.0 + 50.0


def test_loiter_neighbours_are_checked(corridor: Corridor) -> None:
    loiter = corridor.loiter_route()
    spacing = 2 * math.pi * 100.0 / 6
    others = tuple(
        RouteVehicle(id=20 + k, route=loiter, s_m=k * spacing, speed_m_s=25.0) for k in (1, 5)
    )
    t = main_lane_traffic(CASE1_UPSTREAM_M)
    traffic = Traffic(
        t_s=t.t_s,
        main_ids=t.main_ids,
        main_upstream_m=t.main_upstream_m,
        main_speed_m_s=t.main_speed_m_s,
        outgoing_id=99,
        outgoing_speed_m_s=25.0,
        others=others,
    )
    dec = plan_reinsertion(corridor, traffic)
    assert dec.kind is Kind.GAP
    assert dec.predicted is not None and dec.predicted.m >= 50.0


def test_making_room_law(corridor: Corridor) -> None:
    plan = RoomPlan(
        t_decision_s=0.0,
        ahead_ids=(1, 2),
        behind_ids=(3,),
        patch_front_m=315.0,
        patch_end_m=735.0,
        main_speed_m_s=25.0,
        speed_min_m_s=15.0,
        speed_max_m_s=35.0,
        spacing_m=50.0,
        approach_accel_m_s2=1.5,
    )
    ids = np.array([0, 1, 2, 3, 9])  # 0 is ahead of the patch, 9 behind it
    cruise = np.full(5, 25.0)
    d = np.array([200.0, 400.0, 460.0, 600.0, 900.0])
    v = making_room_speeds(plan, 0.0, ids, d, cruise)
    # The paper's commands: V_max ahead, V_min behind, V_m outside the plan.
    assert list(v) == [25.0, 35.0, 35.0, 15.0, 25.0]
    # At V_max it stays there while the room left exceeds what it takes to get back to
    # V_m at 1.5 m/s^2 after 0.3 s (10^2 / 3 + 3 = 36.3 m) ...
    moving = np.array([25.0, 25.0, 35.0, 25.0, 25.0])  # the one in front back at V_m
    fast = np.array([25.0, 35.0, 35.0, 15.0, 25.0])
    d2 = np.array([200.0, 400.0, 400.0 + 50.0 + 36.5, 600.0, 900.0])
    assert making_room_speeds(plan, 0.0, ids, d2, moving, fast)[2] == 35.0
    # ... then it is commanded down the braking curve, V_m when the room is gone.
    d2[2] = 400.0 + 50.0 + 20.0
    braking = making_room_speeds(plan, 0.0, ids, d2, moving, fast)[2]
    a, tr = 1.5, 0.3
    expect = 25.0 - a * tr + math.sqrt((a * tr) ** 2 + 2 * a * 20.0)
    assert braking == pytest.approx(expect)
    assert 25.0 < braking < 35.0
    d2[2] = 400.0 + 50.0
    assert making_room_speeds(plan, 0.0, ids, d2, moving, fast)[2] == 25.0
    # A vehicle settled at V_m is sent off again only with more than restart_m of room.
    at_vm = np.full(5, 25.0)
    d3 = np.array([200.0, 250.0, 300.5, 600.0, 900.0])
    assert list(making_room_speeds(plan, 0.0, ids, d3, cruise, at_vm)[1:3]) == [
        25.0,
        pytest.approx(25.0 + (-a * tr + math.sqrt((a * tr) ** 2 + 2 * a * 0.5))),
    ]
    d3[2] = 300.0 + 3.0
    assert making_room_speeds(plan, 0.0, ids, d3, cruise, at_vm)[2] == 35.0
    # The vehicle it closes up on counts the way it still goes when braking from V_max.
    # 25 m of room alone is less than the 36.3 m it needs, plus the leader's 10^2 / 6 m.
    d4 = np.array([200.0, 400.0, 475.0, 600.0, 900.0])
    both_fast = np.array([25.0, 35.0, 35.0, 25.0, 25.0])
    assert making_room_speeds(plan, 0.0, ids, d4, both_fast, fast)[2] == 35.0
    assert making_room_speeds(plan, 0.0, ids, d4, moving, fast)[2] < 35.0
    # A vehicle outside the patch just behind stops the slow-down.
    d5 = np.array([200.0, 400.0, 460.0, 600.0, 650.0])
    assert making_room_speeds(plan, 0.0, ids, d5, cruise)[3] == 25.0
    # The patch end moves at V_m: after 5 s it is 125 m nearer Q.
    d6 = np.array([200.0, 400.0, 460.0, 610.0, 900.0])
    assert making_room_speeds(plan, 0.0, ids, d6, cruise)[3] == 15.0
    assert making_room_speeds(plan, 5.0, ids, d6, cruise)[3] == 25.0


def _fly(corridor: Corridor, v_out: float, dt: float = 0.001) -> dict[str, float]:
    """Ideal kinematics: V_s on the loiter from 183.53 deg, then V_out along D -> F -> Q."""
    loiter = corridor.loiter_route()
    out = corridor.outgoing_route()
    s = math.radians(183.53) * 100.0
    t = 0.0
    events: dict[str, float] = {}
    on_loiter = True
    while t < 60.0:
        if on_loiter:
            s_next = s + 25.0 * dt
            if s_next >= loiter.length_m:
                frac = (loiter.length_m - s) / 25.0
                events["D"] = t + frac
                s, t, on_loiter = (dt - frac) * v_out, t + dt, False
                continue
            s, t = s_next, t + dt
        else:
            s_next = s + v_out * dt
            for name, mark in (("F", corridor.outgoing_lane_m), ("Q", corridor.outgoing_path_m)):
                if s < mark <= s_next:
                    events[name] = t + (mark - s) / v_out
            s, t = s_next, t + dt
            if "Q" in events:
                break
    # The geometry the vehicle flew through: F is where the link starts, Q on the main lane.
    assert corridor.nearest_lane(*out.point(corridor.outgoing_lane_m + 1.0))[0] is Lane.OUT_LINK
    return events


def test_ideal_kinematics_case1_timeline(corridor: Corridor) -> None:
    events = _fly(corridor, 441.0 / 25.10)
    assert events["D"] == pytest.approx(12.32, abs=0.05)
    assert events["F"] == pytest.approx(30.27, abs=0.05)
    assert events["Q"] == pytest.approx(37.42, abs=0.05)


def test_a_merge_margin_keeps_more_room_along_the_lane(corridor: Corridor) -> None:
    """An external vehicle merges with ``merge_margin_m`` more room from the main-lane
    vehicles on both sides; the 2-D floor stays d_s + buffer."""
    traffic = main_lane_traffic(CASE1_UPSTREAM_M)
    plain = plan_reinsertion(corridor, traffic)
    margin = 12.5
    wide = plan_reinsertion(corridor, traffic, PlannerConfig(merge_margin_m=margin))
    assert plain.kind is Kind.GAP and wide.kind is not Kind.DEFER
    assert wide.insert_at_m is not None
    lane = [u for u in traffic.main_upstream_m if abs(u - wide.insert_at_m) < 500.0]
    nearest = min(abs(u - wide.insert_at_m) for u in lane)
    assert nearest >= 52.0 + margin - 1e-6
    assert wide.predicted is not None and wide.predicted.m >= 52.0 - 0.05
    with pytest.raises(ValueError, match="merge_margin_m"):
        PlannerConfig(merge_margin_m=-1.0)


def test_a_bottom_speed_keeps_every_profile_above_it(corridor: Corridor) -> None:
    """Case 2 compresses with a slow profile (V_out 17.4 m/s, SPEC section 7); a leaver
    that must cruise at 20 m/s or more is given another plan that does (a compression
    that moves fewer UAVs)."""
    traffic = main_lane_traffic(CASE2_UPSTREAM_M)
    plain = plan_reinsertion(corridor, traffic)
    assert plain.profile is not None and min(plain.profile.speeds_m_s) < 20.0
    dec = plan_reinsertion(corridor, traffic, PlannerConfig(bottom_speed_m_s=20.0))
    assert dec.kind is Kind.COMPRESS and dec.h is not None and dec.h < (plain.h or 99)
    assert dec.profile is not None and dec.profile.cruise_m_s >= 20.0 - 1e-9
