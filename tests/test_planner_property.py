"""Property: no plan the planner accepts loses d_s in an independent, finer prediction."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge.corridor import Corridor, CorridorParams, design_corridor
from bridge.guidance.insertion import Kind
from bridge.guidance.making_room import making_room_speeds
from bridge.guidance.planner import Decision, PlannerConfig, plan_reinsertion
from bridge.guidance.prediction import Traffic, with_merge_transition

CORRIDOR = Corridor(design_corridor(CorridorParams()))
D_S = 50.0
CFG = PlannerConfig()


@st.composite
def main_lane(draw: st.DrawFn) -> tuple[float, ...]:
    """Main-lane traffic that starts separated by at least d_s, around the patch."""
    n = draw(st.integers(min_value=0, max_value=12))
    first = draw(st.floats(min_value=-100.0, max_value=700.0))
    gaps = draw(st.lists(st.floats(min_value=D_S, max_value=260.0), min_size=n, max_size=n))
    out, d = [], first
    for g in gaps:
        out.append(d)
        d += g
    return tuple(out)


def _replay(decision: Decision, traffic: Traffic, dt: float = 0.02) -> float:
    """Step every vehicle with Euler at ``dt`` and return the closest approach. The
    leaver's path is its profile's, worked out for every step at once (it depends on
    nothing the main lane does); the main lane is stepped."""
    assert decision.t_out_s is not None and decision.profile is not None
    v_m = CORRIDOR.design.params.main_lane_speed_m_s
    ids = np.asarray(traffic.main_ids, dtype=np.int64)
    d = np.asarray(traffic.main_upstream_m, dtype=np.float64).copy()
    v = np.full(d.shape, v_m)
    flown = with_merge_transition(decision.profile, v_m, CFG.accel_m_s2)
    times = []
    t = 0.0
    while t <= decision.t_out_s + CFG.margin_s:
        times.append(t)
        t += dt
    leaver = CORRIDOR.outgoing_route().points(flown.distance_at(np.asarray(times)))
    q_x, lane_y = CORRIDOR.Q[0], CORRIDOR.main_lane_y_m
    step = CFG.accel_m_s2 * dt
    worst = math.inf
    cmd = np.full(d.shape, v_m)
    for k, t in enumerate(times):
        ox, oy = leaver[k]
        if d.size:
            worst = min(worst, float(np.hypot(q_x - d - ox, lane_y - oy).min()))
        if d.size > 1:
            worst = min(worst, float(np.diff(np.sort(d)).min()))
        if decision.room is not None and t < decision.t_out_s:
            cmd = making_room_speeds(decision.room, traffic.t_s + t, ids, d, v, cmd)
        else:
            cmd = np.full(d.shape, v_m)
        v = v + np.minimum(np.maximum(cmd - v, -step), step)
        d = d - v * dt
    return worst


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(main_lane())
def test_accepted_plans_keep_separation(upstream: tuple[float, ...]) -> None:
    traffic = Traffic(
        t_s=0.0,
        main_ids=tuple(range(1, len(upstream) + 1)),
        main_upstream_m=upstream,
        main_speed_m_s=(25.0,) * len(upstream),
        outgoing_id=99,
        outgoing_speed_m_s=25.0,
    )
    decision = plan_reinsertion(CORRIDOR, traffic, CFG)
    if decision.kind is Kind.DEFER:
        assert decision.reason
        assert decision.next_attempt_s is not None
        return
    assert decision.predicted is None or decision.predicted.m >= D_S - 0.05
    assert _replay(decision, traffic) >= D_S - 0.1
