"""The paper's Algorithm 2, made precise (SPEC section 5): main-lane speed commands that
make room for a compressing insertion. Called every guidance step with the current
along-track state; nothing is computed once and replayed.

Main-lane UAV i (1-based, nearest Q first, at the decision) is *ahead* of the insertion
gap when i < h and *behind* it when i >= h. Ahead UAVs fly V_max towards the patch front
(a point that left d_Pmin at the decision and moves at V_m) or the UAV in front of
them; behind UAVs fly V_min back towards the patch end or the UAV behind them. The
paper switches V_max/V_min -> V_m the instant a gap reaches d_s; a real vehicle cannot
change speed instantly, so the speed offset here shrinks as sqrt(2 a room), which is
the paper's bang-bang law in the limit of infinite acceleration and arrives at the
spacing without overshoot when the vehicle can decelerate at ``approach_accel_m_s2``.
The nearest vehicle in front or behind is whichever main-lane vehicle it is, inside
the patch or not, so compression never squeezes a vehicle outside the patch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class RoomPlan:
    t_decision_s: float
    ahead_ids: tuple[int, ...]
    """Vehicles that speed up, nearest Q first."""
    behind_ids: tuple[int, ...]
    """Vehicles that slow down, nearest Q first."""
    patch_front_m: float
    patch_end_m: float
    main_speed_m_s: float
    speed_min_m_s: float
    speed_max_m_s: float
    spacing_m: float
    approach_accel_m_s2: float


def _offset(room_m: float, limit_m_s: float, accel_m_s2: float) -> float:
    if room_m <= 0.0:
        return 0.0
    return min(limit_m_s, math.sqrt(2.0 * accel_m_s2 * room_m))


def making_room_speeds(
    plan: RoomPlan,
    t_s: float,
    ids: IntArray,
    upstream_m: FloatArray,
) -> FloatArray:
    """Speed command for every main-lane vehicle (``ids`` with distances upstream of Q).

    Vehicles outside the plan fly V_m (with no plan at all, use ``cruise_speeds``).
    """
    d = np.asarray(upstream_m, dtype=np.float64)
    v_m = plan.main_speed_m_s
    out = np.full(d.shape, v_m)
    if d.size == 0:
        return out
    order = np.argsort(d, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    index_of = {int(i): k for k, i in enumerate(ids)}
    elapsed = t_s - plan.t_decision_s
    front = plan.patch_front_m - v_m * elapsed
    end = plan.patch_end_m - v_m * elapsed
    up = plan.speed_max_m_s - v_m
    down = v_m - plan.speed_min_m_s
    a = plan.approach_accel_m_s2
    for n, vid in enumerate(plan.ahead_ids):
        k = index_of.get(vid)
        if k is None:
            continue
        room = d[k] - front if n == 0 else math.inf
        r = rank[k]
        if r > 0:
            room = min(room, d[k] - d[order[r - 1]] - plan.spacing_m)
        out[k] = v_m + _offset(room, up, a)
    last = len(plan.behind_ids) - 1
    for n, vid in enumerate(plan.behind_ids):
        k = index_of.get(vid)
        if k is None:
            continue
        room = end - d[k] if n == last else math.inf
        r = rank[k]
        if r + 1 < order.size:
            room = min(room, d[order[r + 1]] - d[k] - plan.spacing_m)
        out[k] = v_m - _offset(room, down, a)
    return out


def cruise_speeds(main_speed_m_s: float, count: int) -> FloatArray:
    """Speeds with no plan: every main-lane vehicle at V_m."""
    return np.full(count, main_speed_m_s)
