"""Incoming diversion (pure): a main-lane UAV sent into a free loiter slot.

The entry half of the corridor (SPEC section 1): the vehicle holds its speed on the
main lane to E, leaves it there onto the incoming transit link to C, flies the transit
lane to I and comes onto the loiter circle tangentially, exactly as a free slot passes
I. On the branch (E -> I, as long as the outgoing path) it flies a speed profile from
its main-lane speed to the slot speed that makes the time come out; of the passes of
I by free slots that a profile within the speed limits reaches, the earliest whose plan
keeps every pair at d_s + buffer in 2-D against the whole fleet plan (traffic behind it
on the main lane, other diverters, leavers, the loiter traffic) is taken.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from bridge.corridor.lanes import Corridor
from bridge.corridor.slots import LoiterSlots
from bridge.guidance.fleet_plan import (
    Diverter,
    MainVehicle,
    PlanState,
    check,
    pair_minima,
    predict,
    time_grid,
)
from bridge.guidance.speed_profile import ProfileKind, SpeedProfile, solve_profile
from bridge.separation import MinSeparation

LEAD_MIN_S = 2.0
"""A vehicle is diverted only this long (at its speed) or more before it reaches E."""
LAPS_AHEAD = 3
"""Passes of I looked at for each free slot: this many laps."""
MARGIN_S = 10.0
"""The plan is verified this long past the vehicle's arrival in its slot."""
MAX_CANDIDATES = 24


@dataclass(frozen=True)
class DivertDecision:
    vehicle: int
    t_s: float
    accepted: bool
    reason: str
    slot: int | None = None
    leave_main_t_s: float | None = None
    """At E."""
    enter_loiter_t_s: float | None = None
    """At I, as its slot passes."""
    cruise_m_s: float | None = None
    predicted: MinSeparation | None = None
    """The closest approach of the vehicle to any other in the plan."""
    rejected: tuple[str, ...] = ()
    diverter: Diverter | None = None
    too_late: bool = False
    """Refused because the vehicle is (nearly) at E: no later try can succeed."""

    def to_json(self) -> dict[str, Any]:
        def r(v: float | None, nd: int = 2) -> float | None:
            return None if v is None else round(v, nd)

        return {
            "vehicle": self.vehicle,
            "t_s": r(self.t_s, 3),
            "accepted": self.accepted,
            "reason": self.reason,
            "slot": self.slot,
            "leave_main_t_s": r(self.leave_main_t_s),
            "enter_loiter_t_s": r(self.enter_loiter_t_s),
            "cruise_m_s": r(self.cruise_m_s),
            "predicted_min_separation": None
            if self.predicted is None
            else self.predicted.to_json(),
            "rejected": list(self.rejected),
        }


def _profile(
    to_e_m: float,
    v0: float,
    branch: SpeedProfile,
) -> SpeedProfile:
    """``v0`` for ``to_e_m`` (the main lane to E), then ``branch``, as one profile."""
    t_e = to_e_m / v0
    times = (0.0, *(t_e + t for t in branch.times_s))
    speeds = (v0, *branch.speeds_m_s)
    return SpeedProfile(ProfileKind.BLEND, times, speeds, branch.cruise_m_s)


def plan_diversion(
    corridor: Corridor,
    slots: LoiterSlots,
    state: PlanState,
    vehicle: MainVehicle,
    free_slots: list[int],
    *,
    v_lo_m_s: float,
    v_hi_m_s: float,
    accel_m_s2: float,
    buffer_m: float,
    dt_s: float = 0.1,
) -> DivertDecision:
    """Divert ``vehicle`` (on the main lane, in ``state.main``) into one of
    ``free_slots``: the plan, or the reason there is none (and what to wait for)."""
    p = corridor.design.params
    t = state.t_s
    sid = vehicle.id
    x = corridor.main_lane_x_m(vehicle.upstream_m)
    to_e = corridor.E[0] - x
    v0 = max(vehicle.speed_m_s, 1.0)

    def refuse(reason: str, rejected: tuple[str, ...] = ()) -> DivertDecision:
        return DivertDecision(sid, t, False, reason, rejected=rejected)

    if to_e < LEAD_MIN_S * v0:
        where = "past E" if to_e < 0 else f"{to_e:.0f} m from E"
        reason = (
            f"vehicle {sid} is {where}: a diversion is planned from at least "
            f"{LEAD_MIN_S:g} s before E (it flies on along the main lane)"
        )
        return DivertDecision(sid, t, False, reason, too_late=True)
    t_e = t + to_e / v0
    last_ask = t_e - LEAD_MIN_S
    if not free_slots:
        return refuse(
            f"no free slot: all {slots.count} are held (a slot frees when its loiter UAV "
            f"leaves it); it can be asked again until t = {last_ask:.1f} s, {LEAD_MIN_S:g} s "
            f"before E"
        )
    length = corridor.incoming_path_m
    v_s = p.slot_speed_m_s
    earliest, latest = t_e + length / v_hi_m_s, t_e + length / v_lo_m_s
    candidates: list[tuple[float, int]] = []
    for k in free_slots:
        t_pass = slots.next_pass_of_i(k, earliest)
        while t_pass <= latest and t_pass <= earliest + LAPS_AHEAD * slots.lap_s:
            candidates.append((t_pass, k))
            t_pass += slots.lap_s
    candidates.sort()
    candidates = candidates[:MAX_CANDIDATES]
    rejected: list[str] = []
    # Its own pairs in the plan where it stays on the main lane: a pair that is already
    # closer than d_s + buffer there (packed traffic) must not get closer.
    last = candidates[-1][0] if candidates else t_e
    stay_s = max(last - t, state.settle_s) + MARGIN_S
    stay = predict(corridor, state, time_grid(stay_s, dt_s), accel_m_s2=accel_m_s2)
    floors = pair_minima(stay, only=[sid]).as_dict()
    without = replace(state, main=tuple(v for v in state.main if v.id != sid))
    required = p.safety_distance_m + buffer_m
    for t_pass, k in candidates:
        branch = solve_profile(
            length,
            t_pass - t_e,
            v_start_m_s=v0,
            v_end_m_s=v_s,
            accel_m_s2=accel_m_s2,
            v_min_m_s=v_lo_m_s,
            v_max_m_s=v_hi_m_s,
        )
        if branch is None:
            rejected.append(f"slot {k} at I at t = {t_pass:.1f} s: no speed profile fits")
            continue
        diverter = Diverter(
            sid, corridor.diversion_route(x), _profile(to_e, v0, branch), t, t_pass, k
        )
        trial = replace(without, diverters=(*without.diverters, diverter))
        horizon = max(t_pass - t, without.settle_s) + MARGIN_S
        pred = predict(corridor, trial, time_grid(horizon, dt_s), accel_m_s2=accel_m_s2)
        pairs = pair_minima(pred, only=[sid])
        worst = check(pairs, floors, required)
        if worst is not None:
            a, b = worst.pair
            rejected.append(
                f"slot {k} at I at t = {t_pass:.1f} s: {a} and {b} {worst.m:.1f} m apart at "
                f"t = {t + worst.t_rel_s:.1f} s (needs {worst.floor_m:.1f})"
            )
            continue
        closest = pairs.closest()
        predicted = (
            None if closest is None else MinSeparation(closest.m, t + closest.t_s, closest.pair)
        )
        return DivertDecision(
            sid,
            t,
            True,
            f"slot {k}: leaves the main lane at E at t = {t_e:.1f} s, enters the loiter at "
            f"I at t = {t_pass:.1f} s, cruising {branch.cruise_m_s:.1f} m/s on the branch",
            slot=k,
            leave_main_t_s=t_e,
            enter_loiter_t_s=t_pass,
            cruise_m_s=branch.cruise_m_s,
            predicted=predicted,
            rejected=tuple(rejected),
            diverter=diverter,
        )
    if not candidates:
        return refuse(
            f"no pass of I by a free slot ({', '.join(map(str, free_slots))}) is reachable "
            f"between {earliest:.1f} and {latest:.1f} s within the speed limits; it can be "
            f"asked again until t = {last_ask:.1f} s"
        )
    return refuse(
        f"no plan keeps d_s + buffer ({required:g} m) for any of {len(rejected)} passes of I "
        f"by a free slot; it flies on along the main lane and can be asked again (the "
        f"traffic around it changes) until t = {last_ask:.1f} s, {LEAD_MIN_S:g} s before E",
        tuple(rejected),
    )
