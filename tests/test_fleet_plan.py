"""The fleet plan: every committed future verified together (no sockets)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from bridge.corridor import Corridor, CorridorParams, design_corridor
from bridge.guidance.fleet_plan import (
    Leaver,
    MainVehicle,
    PlanState,
    RunningRoom,
    pair_minima,
    predict,
    time_grid,
)
from bridge.guidance.insertion import Kind
from bridge.guidance.limits import COMMAND_MARGIN_M_S, wire_speed
from bridge.guidance.making_room import RoomPlan, making_room_speeds
from bridge.guidance.planner import PlannerConfig, plan_in_fleet
from bridge.guidance.prediction import with_merge_transition
from bridge.guidance.speed_profile import solve_profile
from bridge.runner import run_in_process
from bridge.scenario import load_scenario
from sim.autopilot import Fleet, Result, VehicleInit

CORRIDOR = Corridor(design_corridor(CorridorParams()))
P = CORRIDOR.design.params
CFG = PlannerConfig()
CASES = sorted((Path(__file__).parent / "cases").glob("*.yaml"))


def _leaver(vid: int, t_start: float, t_out: float, blend: bool = False) -> Leaver:
    prof = solve_profile(
        CORRIDOR.outgoing_path_m,
        t_out,
        v_start_m_s=25.0,
        v_end_m_s=25.0 if blend else None,
        accel_m_s2=3.0,
        v_min_m_s=15.02,
        v_max_m_s=34.98,
    )
    assert prof is not None
    return Leaver(vid, with_merge_transition(prof, 25.0, 3.0), t_start, t_start + t_out)


def test_a_later_leaver_is_never_planned_to_overtake_an_earlier_one() -> None:
    # A slow leaver left D 4 s ago (t_out 24 s); the main lane is empty, so a front
    # insertion at high speed would catch it on the branch.
    slow = _leaver(50, 0.0, 24.0)
    state = PlanState(4.0, leavers=(slow,))
    dec = plan_in_fleet(CORRIDOR, state, 51, 25.0, CFG)
    assert dec.kind is not Kind.DEFER
    assert any("front" in r and "between 50 and 51" in r for r in dec.rejected)
    t_rel = time_grid(dec.t_out_s + 20.0, 0.1)  # type: ignore[operator]
    assert dec.profile is not None
    mine = Leaver(51, with_merge_transition(dec.profile, 25.0, 3.0), 4.0, dec.merge_t_s or 0.0)
    pred = predict(CORRIDOR, PlanState(4.0, leavers=(slow, mine)), t_rel, accel_m_s2=3.0)
    closest = pair_minima(pred).closest()
    assert closest is not None and closest.m >= P.safety_distance_m + CFG.buffer_m - 0.05
    # Along the branch the later one stays behind: it merges after the earlier one.
    assert (dec.merge_t_s or 0.0) > slow.merge_t_s


def test_a_running_compression_is_predicted_as_it_flies() -> None:
    """The main lane under a running room plan is the closed loop of Algorithm 2,
    exactly as ``making_room_speeds`` steps it."""
    ids = (1, 2, 3, 4)
    d0 = np.array([330.0, 383.0, 436.0, 520.0])
    room = RoomPlan(0.0, (1, 2), (3, 4), 320.0, 740.0, 25.0, 15.02, 34.98, 52.0, 2.4)
    state = PlanState(
        0.0,
        main=tuple(MainVehicle(i, float(d), 25.0, 25.0) for i, d in zip(ids, d0, strict=True)),
        rooms=(RunningRoom(room, 20.0),),
    )
    t_rel = time_grid(30.0, 0.1)
    pred = predict(CORRIDOR, state, t_rel, accel_m_s2=3.0)
    d, v, cmd = d0.copy(), np.full(4, 25.0), np.full(4, 25.0)
    for k in range(1, t_rel.size):
        dt = t_rel[k] - t_rel[k - 1]
        if t_rel[k - 1] < 20.0:
            cmd = making_room_speeds(room, t_rel[k - 1], np.array(ids), d, v, cmd)
        else:
            cmd = np.full(4, 25.0)
        v_new = v + np.clip(cmd - v, -3.0 * dt, 3.0 * dt)
        d = d - 0.5 * (v + v_new) * dt
        v = v_new
        assert pred.upstream_m[k, :4] == pytest.approx(d, abs=1e-9)
    assert pred.upstream_m[-1, 0] < 330.0 - 25.0 * 30.0  # 1 went faster than V_m


def test_a_second_compression_waits_for_the_running_one() -> None:
    room = RoomPlan(0.0, (1,), (2, 3), 320.0, 740.0, 25.0, 15.02, 34.98, 52.0, 2.4)
    ups = (340.0, 400.0, 452.0, 504.0, 556.0, 608.0, 660.0)
    state = PlanState(
        5.0,
        main=tuple(MainVehicle(i + 1, u, 25.0, 25.0) for i, u in enumerate(ups)),
        leavers=(_leaver(40, 0.0, 25.0),),
        rooms=(RunningRoom(room, 25.0),),
    )
    dec = plan_in_fleet(CORRIDOR, state, 41, 25.0, CFG)
    assert any("still making room" in r for r in dec.rejected)
    assert dec.kind is not Kind.COMPRESS


@pytest.mark.parametrize(
    "v_min,v_max", [(15.0, 35.0), (13.25, 36.0), (12.347, 27.251), (18.0049, 31.9951)]
)
def test_wire_speeds_stay_inside_the_vehicle_limits_after_rounding_and_float32(
    v_min: float, v_max: float
) -> None:
    fleet = Fleet(
        [VehicleInit(1, 0, 0, 0, 20, 90)],
        params={"AIRSPEED_MIN": v_min, "AIRSPEED_MAX": v_max},
    )
    for want in (v_min, v_max, v_min - 1, v_max + 1, v_min + COMMAND_MARGIN_M_S):
        sent = float(np.float32(wire_speed(want, v_min, v_max)))
        assert v_min < sent < v_max
        assert fleet.guided_change_speed(0, 0.0, 0, sent, 0) is Result.ACCEPTED


@pytest.mark.slow
@pytest.mark.parametrize("path", CASES, ids=[p.stem for p in CASES])
def test_the_failure_classes_of_issue_9_fly_safely(path: Path) -> None:
    """Two leavers overtaking, a plan against a running compression, a marginal front
    insertion, refused speeds at off-grid limits, a profile that stops solving."""
    res = run_in_process(load_scenario(path))
    d_s = load_scenario(path).design.params.safety_distance_m
    assert res["ok"], res["problems"]
    assert res["min_separation"]["m"] >= d_s - 0.5
    assert res["refusals"] == []
    assert not math.isnan(res["min_separation"]["m"])


def test_a_profile_read_at_one_time_gives_the_array_reading_to_the_bit() -> None:
    """The guidance reads each leaver's plan once a frame in plain floats
    (``distance_at_s``), the verification in arrays (``distance_at``): the same
    distance, bit for bit, before the start, at every breakpoint and past the end."""
    rng = np.random.default_rng(5)
    checked = 0
    for k in range(600):
        v_min, v_max = float(rng.uniform(15, 20)), float(rng.uniform(28, 35))
        prof = solve_profile(
            float(rng.uniform(300, 2000)),
            float(rng.uniform(20, 80)),
            v_start_m_s=float(rng.uniform(v_min, v_max)),
            v_end_m_s=None if k % 3 == 0 else float(rng.uniform(v_min, v_max)),
            accel_m_s2=float(rng.uniform(0.5, 3.0)),
            v_min_m_s=v_min,
            v_max_m_s=v_max,
        )
        if prof is None:
            continue
        times = [*rng.uniform(-5.0, prof.duration_s + 20.0, 20).tolist(), *prof.times_s]
        for t in times:
            assert prof.distance_at_s(t) == float(prof.distance_at(np.asarray(t)))
            checked += 1
    assert checked > 3000
