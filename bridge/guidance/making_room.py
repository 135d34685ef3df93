"""The paper's Algorithm 2, made precise (SPEC section 5): main-lane speed commands that
make room for a compressing insertion. Called every guidance step with the current
along-track state; nothing is computed once and replayed.

Main-lane UAV i (1-based, nearest Q first, at the decision) is *ahead* of the insertion
gap when i < h and *behind* it when i >= h. Ahead UAVs are commanded V_max towards the
patch front (a point that left d_Pmin at the decision and moves at V_m) or the UAV in
front of them; behind UAVs V_min back towards the patch end or the UAV behind them;
otherwise V_m. The commands are the paper's three speeds, with a memory of the
previous step's command (a Schmitt trigger, so that they do not chatter). The paper switches back to
V_m the instant a gap reaches d_s, which a vehicle that cannot change speed instantly
overshoots; here it switches when the room left is no more than the distance the
vehicle needs to return to V_m decelerating at ``approach_accel_m_s2`` (an
acceleration it can surely manage) after ``reaction_s``, and it does not start again for less than
``restart_m`` of room. The nearest vehicle in front or behind is whichever main-lane
vehicle it is, inside the patch or not, so compression never squeezes a vehicle
outside the patch.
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
    restart_m: float = 1.0
    """Room below which a vehicle back at V_m is not sent off again (no chatter)."""
    reaction_s: float = 0.3
    """Delay between a command and the vehicle acting on it (guidance step, link)."""


def _command(
    room_m: float, speed_m_s: float, previous_m_s: float, plan: RoomPlan, target_m_s: float
) -> float:
    """V_max / V_min (``target_m_s``) while there is room to get back to V_m, else V_m;
    once back at V_m, start again only when settled there and with restart_m to spare."""
    v_m = plan.main_speed_m_s
    rel = abs(speed_m_s - v_m)
    stopping = rel * rel / (2.0 * plan.approach_accel_m_s2) + rel * plan.reaction_s
    if previous_m_s == target_m_s:
        return target_m_s if room_m > stopping else v_m
    if rel < 0.5 and room_m > stopping + plan.restart_m:
        return target_m_s
    return v_m


def making_room_speeds(
    plan: RoomPlan,
    t_s: float,
    ids: IntArray,
    upstream_m: FloatArray,
    speed_m_s: FloatArray,
    previous_m_s: FloatArray | None = None,
) -> FloatArray:
    """Speed command for every main-lane vehicle (``ids`` with distances upstream of Q,
    current speeds, and the commands of the previous step, V_m if None). Vehicles
    outside the plan fly V_m."""
    d = np.asarray(upstream_m, dtype=np.float64)
    v = np.asarray(speed_m_s, dtype=np.float64)
    v_m = plan.main_speed_m_s
    prev = np.full(d.shape, v_m) if previous_m_s is None else np.asarray(previous_m_s)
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
    for n, vid in enumerate(plan.ahead_ids):
        k = index_of.get(vid)
        if k is None:
            continue
        room = d[k] - front if n == 0 else math.inf
        r = rank[k]
        if r > 0:
            room = min(room, d[k] - d[order[r - 1]] - plan.spacing_m)
        out[k] = _command(room, float(v[k]), float(prev[k]), plan, plan.speed_max_m_s)
    last = len(plan.behind_ids) - 1
    for n, vid in enumerate(plan.behind_ids):
        k = index_of.get(vid)
        if k is None:
            continue
        room = end - d[k] if n == last else math.inf
        r = rank[k]
        if r + 1 < order.size:
            room = min(room, d[order[r + 1]] - d[k] - plan.spacing_m)
        out[k] = _command(room, float(v[k]), float(prev[k]), plan, plan.speed_min_m_s)
    return out


def cruise_speeds(main_speed_m_s: float, count: int) -> FloatArray:
    """Speeds with no plan: every main-lane vehicle at V_m."""
    return np.full(count, main_speed_m_s)
