"""The paper's Algorithm 2, made precise (SPEC section 5): main-lane speed commands that
make room for a compressing insertion. Called every guidance step with the current
along-track state; nothing is computed once and replayed.

Main-lane UAV i (1-based, nearest Q first, at the decision) is *ahead* of the insertion
gap when i < h and *behind* it when i >= h. Ahead UAVs are commanded V_max towards the
patch front (a point that left d_Pmin at the decision and moves at V_m) or the UAV in
front of them; behind UAVs V_min back towards the patch end or the UAV behind them;
otherwise V_m. The paper switches back to V_m the instant a gap reaches d_s, which a
vehicle that cannot change speed instantly overshoots. Here a vehicle is sent off at
the paper's V_max / V_min and keeps it while the room left is more than it needs to
get back to V_m decelerating at ``approach_accel_m_s2`` after ``reaction_s``; then it
is commanded down that braking curve, so it arrives at V_m just as the room runs out.
A memory of the previous step's command keeps it from chattering between the two, and
a vehicle settled at V_m is sent off again only for more than ``restart_m`` of room.
The room to the vehicle it closes up on counts the
distance that vehicle will still cover if it brakes now (a train of vehicles moves
together rather than one after the other). The nearest vehicle in front or behind is
whichever main-lane vehicle it is, inside the patch or not, so compression never
squeezes a vehicle outside the patch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from units.compiled import jit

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
    leader_brake_m_s2: float = 3.0
    """The hardest a vehicle ahead in the same group can brake back to V_m: the room it
    is sure to add while it does is counted (the vehicles' acceleration limit)."""

    def params(self) -> FloatArray:
        """The plan's numbers in the order the compiled law reads them (``P_*``)."""
        return np.array(
            [
                self.t_decision_s,
                self.patch_front_m,
                self.patch_end_m,
                self.main_speed_m_s,
                self.speed_min_m_s,
                self.speed_max_m_s,
                self.spacing_m,
                self.approach_accel_m_s2,
                self.restart_m,
                self.reaction_s,
                self.leader_brake_m_s2,
            ]
        )

    def members(self, ids: IntArray) -> tuple[IntArray, IntArray]:
        """Indices into ``ids`` of the ahead and the behind vehicles, in the plan's
        order; -1 for a vehicle not among ``ids``."""
        index_of = {int(i): k for k, i in enumerate(ids)}
        ahead = np.array([index_of.get(v, -1) for v in self.ahead_ids], dtype=np.int64)
        behind = np.array([index_of.get(v, -1) for v in self.behind_ids], dtype=np.int64)
        return ahead, behind


(P_T_DECISION, P_FRONT, P_END, P_VM, P_VMIN, P_VMAX, P_SPACING, P_APPROACH, P_RESTART,
 P_REACTION, P_LEADER_BRAKE) = range(11)  # fmt: skip


@jit
def _command(
    room_m: float,
    speed_m_s: float,
    previous_m_s: float,
    target_m_s: float,
    v_m: float,
    approach_m_s2: float,
    reaction_s: float,
    restart_m: float,
) -> float:
    """The paper's V_max / V_min (``target_m_s``) while there is room to get back to V_m;
    then down the braking curve to V_m, so the vehicle arrives at the spacing. The
    plan's numbers come in as scalars (``room_commands`` reads them once a call: read
    from the plan's array, the compiled loop loaded them again for every vehicle, as a
    store to ``out`` might have changed them)."""
    if room_m <= 0.0:
        return v_m
    a, tr = approach_m_s2, reaction_s
    rel = abs(speed_m_s - v_m)
    stopping = rel * rel / (2.0 * a) + rel * tr
    if previous_m_s == target_m_s and room_m > stopping:
        return target_m_s
    if previous_m_s == v_m and rel < 0.5 and room_m > stopping + restart_m:
        return target_m_s
    # The speed offset from which braking at approach_accel_m_s2 (after the reaction
    # time) ends at V_m just as the room runs out.
    offset = -a * tr + math.sqrt((a * tr) ** 2 + 2.0 * a * room_m)
    offset = min(offset, abs(target_m_s - v_m))
    return v_m + math.copysign(offset, target_m_s - v_m)


@jit
def _runout(rel_m_s: float, leader_brake_m_s2: float) -> float:
    """How far a vehicle moving away at ``rel_m_s`` relative to V_m still goes while it
    brakes back to V_m as hard as it can (0 when it is not moving away)."""
    if rel_m_s <= 0.0:
        return 0.0
    return rel_m_s * rel_m_s / (2.0 * leader_brake_m_s2)


@jit
def room_commands(
    out: FloatArray,
    prm: FloatArray,
    ahead: IntArray,
    behind: IntArray,
    t_s: float,
    order: IntArray,
    rank: IntArray,
    d: FloatArray,
    v: FloatArray,
    prev: FloatArray,
) -> None:
    """Algorithm 2 for one plan: write the command of each of its vehicles into ``out``
    (others untouched). ``order`` lists the main-lane vehicles nearest Q first (the
    ones that count as neighbours), ``rank`` each one's place in it (-1: not there)."""
    v_m = float(prm[P_VM])
    elapsed = t_s - prm[P_T_DECISION]
    front = prm[P_FRONT] - v_m * elapsed
    end = prm[P_END] - v_m * elapsed
    spacing = float(prm[P_SPACING])
    v_max, v_min = float(prm[P_VMAX]), float(prm[P_VMIN])
    a, tr = float(prm[P_APPROACH]), float(prm[P_REACTION])
    restart, brake = float(prm[P_RESTART]), float(prm[P_LEADER_BRAKE])
    for n in range(ahead.size):
        k = ahead[n]
        if k < 0 or rank[k] < 0:
            continue
        room = d[k] - front if n == 0 else math.inf
        r = rank[k]
        if r > 0:
            lead = order[r - 1]
            room = min(room, d[k] - d[lead] - spacing + _runout(v[lead] - v_m, brake))
        out[k] = _command(room, v[k], prev[k], v_max, v_m, a, tr, restart)
    last = behind.size - 1
    for n in range(behind.size):
        k = behind[n]
        if k < 0 or rank[k] < 0:
            continue
        room = end - d[k] if n == last else math.inf
        r = rank[k]
        if r + 1 < order.size:
            lead = order[r + 1]
            room = min(room, d[lead] - d[k] - spacing + _runout(v_m - v[lead], brake))
        out[k] = _command(room, v[k], prev[k], v_min, v_m, a, tr, restart)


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
    d = np.ascontiguousarray(upstream_m, dtype=np.float64)
    v = np.ascontiguousarray(speed_m_s, dtype=np.float64)
    v_m = plan.main_speed_m_s
    prev = (
        np.full(d.shape, v_m)
        if previous_m_s is None
        else np.ascontiguousarray(previous_m_s, dtype=np.float64)
    )
    out = np.full(d.shape, v_m)
    if d.size == 0:
        return out
    order = np.argsort(d, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    ahead, behind = plan.members(np.asarray(ids, dtype=np.int64))
    room_commands(out, plan.params(), ahead, behind, t_s, order, rank, d, v, prev)
    return out
