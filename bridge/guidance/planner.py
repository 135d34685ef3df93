"""The reinsertion decision: Algorithm 1's candidates, each verified against the fleet plan.

``plan_in_fleet`` takes the fleet plan at the instant the leaver's slot passes D
(``bridge.guidance.fleet_plan.PlanState``: the main lane with its running room-making,
the leavers already on the branch with their committed profiles, the loiter UAVs).
Algorithm 1 runs on the main lane as it will be once those are done. Each candidate,
with the paper's constant-speed profile first and a profile that blends to V_m before
the merge second, is added to the plan and the whole plan predicted in 2-D: it is
accepted only when every pair that can meet stays at least d_s + buffer apart, or, for
a pair already closer in the plan without it, no closer than that. A compression waits
while another is still making room. The record says what was chosen, what the paper
would have chosen, and why every earlier attempt was turned down.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from bridge.corridor.lanes import Corridor
from bridge.guidance.fleet_plan import (
    Leaver,
    MainVehicle,
    PairMinima,
    PlanState,
    Prediction,
    RunningRoom,
    check,
    leaver_pairs,
    merged,
    pair_minima,
    predict,
    time_grid,
)
from bridge.guidance.insertion import (
    Candidate,
    Kind,
    Patch,
    candidates,
    find_patch,
    paper_choice,
    patch_is_full,
)
from bridge.guidance.limits import PLAN_HEADROOM_M_S, command_limits
from bridge.guidance.making_room import RoomPlan, making_room_speeds
from bridge.guidance.prediction import Separation, Traffic, with_merge_transition
from bridge.guidance.speed_profile import ProfileKind, SpeedProfile, solve_profile


@dataclass(frozen=True)
class PlannerConfig:
    buffer_m: float = 2.0
    """Added to d_s for every planned spacing (SPEC section 8)."""
    merge_margin_m: float = 0.0
    """Added to d_s + buffer along the main lane at the merge only: the insertion point
    keeps this much more room from the main-lane vehicles on both sides (for a vehicle
    whose merge time is less sure than the prediction's, an external autopilot). The
    2-D verification keeps d_s + buffer."""
    accel_m_s2: float = 3.0
    """Longitudinal acceleration the vehicles are assumed to manage."""
    approach_accel_m_s2: float = 2.4
    """Deceleration planned for closing up on a vehicle or the patch edge (Algorithm 2)."""
    margin_s: float = 10.0
    """Prediction horizon past the planned merge."""
    dt_s: float = 0.1
    bottom_speed_m_s: float | None = None
    """The slowest the leaver's profiles cruise, when above the command limit (an
    external vehicle: room for its plan keeping to slow it further)."""
    top_speed_m_s: float | None = None
    """The leaver's own top speed when it cannot reach V_max: its profiles cruise at
    least ``PLAN_HEADROOM_M_S`` under it."""
    paper_rule: bool = False
    """Decide by the paper's rule as printed instead: Algorithm 1 on the main lane as it
    is, d_s with no buffer, the constant V_out, no prediction (for comparison)."""

    def __post_init__(self) -> None:
        for name in ("buffer_m", "merge_margin_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("accel_m_s2", "approach_accel_m_s2", "margin_s", "dt_s"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class Decision:
    vehicle: int
    t_s: float
    kind: Kind
    t_out_s: float | None = None
    """Planned time from D to the merge at Q."""
    v_out_m_s: float | None = None
    """L / t_out, the paper's outgoing speed."""
    gap_index: int | None = None
    insert_at_m: float | None = None
    profile: SpeedProfile | None = None
    room: RoomPlan | None = None
    paper_kind: Kind = Kind.DEFER
    paper_t_out_s: float | None = None
    reason: str = ""
    rejected: tuple[str, ...] = ()
    predicted: Separation | None = None
    next_attempt_s: float | None = None
    patch_ids: tuple[int, ...] = field(default=())
    start_s_m: float = 0.0
    """Where the leaver was along the route (from D) when planned; the profile covers
    the rest, L - start_s_m."""

    @property
    def h(self) -> int | None:
        return (
            self.gap_index + 1
            if self.kind is Kind.COMPRESS and self.gap_index is not None
            else None
        )

    @property
    def merge_t_s(self) -> float | None:
        return None if self.t_out_s is None else self.t_s + self.t_out_s

    def to_json(self) -> dict[str, object]:
        """The ``decisions`` entry of the results file (SPEC section 9), plus detail."""

        def r(x: float | None, nd: int = 3) -> float | None:
            return None if x is None else round(x, nd)

        out: dict[str, object] = {
            "vehicle": self.vehicle,
            "t_s": r(self.t_s),
            "kind": self.kind.value,
            "t_out_s": r(self.t_out_s),
            "v_out_m_s": r(self.v_out_m_s),
            "h": self.h,
            "insert_at_m": r(self.insert_at_m),
            "paper_kind": self.paper_kind.value,
            "paper_t_out_s": r(self.paper_t_out_s),
            "profile": None if self.profile is None else self.profile.kind.value,
            "cruise_m_s": None if self.profile is None else r(self.profile.cruise_m_s),
            "reason": self.reason,
            "rejected": list(self.rejected),
            "patch_vehicles": list(self.patch_ids),
            "next_attempt_s": r(self.next_attempt_s),
            "merge_t_s": r(self.merge_t_s),
        }
        if self.room is not None:
            out["speed_up"] = list(self.room.ahead_ids)
            out["slow_down"] = list(self.room.behind_ids)
        if self.predicted is not None:
            out["predicted_min_separation"] = {
                "m": r(self.predicted.m),
                "t_s": r(self.t_s + self.predicted.t_s),
                "pair": list(self.predicted.pair),
            }
        return out


def _window_m(
    patch: Patch, cand: Candidate, spacing: float, upstream_m: np.ndarray
) -> tuple[float, float]:
    """Insertion points (upstream of Q) that keep d_s + buffer from every main-lane
    vehicle at the merge, inside the candidate's gap: (nearest Q, farthest)."""
    if cand.kind is Kind.COMPRESS:
        return cand.insert_at_m, cand.insert_at_m
    d = patch.upstream_m
    if cand.kind is Kind.FRONT:
        lo, hi = patch.front_m, (d[0] - spacing if d else patch.end_m)
    elif cand.kind is Kind.END:
        lo, hi = d[-1] + spacing, patch.end_m
    else:
        lo, hi = d[cand.gap_index - 1] + spacing, d[cand.gap_index] - spacing
    ahead = upstream_m[upstream_m < patch.front_m]
    behind = upstream_m[upstream_m > patch.end_m]
    if ahead.size:
        lo = max(lo, float(ahead.max()) + spacing)
    if behind.size:
        hi = min(hi, float(behind.min()) - spacing)
    return lo, hi


def _profiles_for(
    kind: ProfileKind,
    t_out: float,
    window_s: tuple[float, float],
    corridor: Corridor,
    traffic: Traffic,
    cfg: PlannerConfig,
    start_s_m: float = 0.0,
) -> list[tuple[SpeedProfile, float]]:
    """Profiles of ``kind`` to try: for the t_out in the window nearest the paper's that
    the limits allow, and for the middle of the window (the most room on both sides)."""
    p = corridor.design.params
    v_lo, v_hi = command_limits(p)
    length = corridor.outgoing_path_m - start_s_m
    v_end = None if kind is ProfileKind.CONSTANT else p.main_lane_speed_m_s
    lo, hi = window_s
    wanted = min(max(t_out, lo), hi)
    grid = sorted(np.linspace(lo, hi, 21), key=lambda t: abs(t - wanted))
    out: list[tuple[SpeedProfile, float]] = []
    for targets in ([wanted, *grid], [0.5 * (lo + hi)]):
        for t in targets:
            if any(abs(t - done) < 1e-6 for _, done in out):
                break
            prof = solve_profile(
                length,
                float(t),
                v_start_m_s=traffic.outgoing_speed_m_s,
                v_end_m_s=v_end,
                accel_m_s2=cfg.accel_m_s2,
                v_min_m_s=max(v_lo, cfg.bottom_speed_m_s or v_lo),
                v_max_m_s=min(v_hi, cfg.top_speed_m_s or v_hi) - PLAN_HEADROOM_M_S,
            )
            if prof is not None:
                out.append((prof, float(t)))
                break
    return out


def plan_reinsertion(
    corridor: Corridor, traffic: Traffic, cfg: PlannerConfig | None = None
) -> Decision:
    """Decide the reinsertion of ``traffic.outgoing_id``, which is at D at ``traffic.t_s``
    (every main-lane vehicle under V_m, the others on their routes)."""
    cfg = cfg or PlannerConfig()
    v_m = corridor.design.params.main_lane_speed_m_s
    state = PlanState(
        t_s=traffic.t_s,
        main=tuple(
            MainVehicle(i, d, v, v_m)
            for i, d, v in zip(
                traffic.main_ids, traffic.main_upstream_m, traffic.main_speed_m_s, strict=True
            )
        ),
        others=traffic.others,
    )
    return plan_in_fleet(corridor, state, traffic.outgoing_id, traffic.outgoing_speed_m_s, cfg)


def plan_in_fleet(
    corridor: Corridor,
    state: PlanState,
    outgoing_id: int,
    outgoing_speed_m_s: float,
    cfg: PlannerConfig | None = None,
    outgoing_s_m: float = 0.0,
) -> Decision:
    """Decide the reinsertion of ``outgoing_id`` (at D at ``state.t_s``, not in
    ``state``) against the fleet plan ``state``: the candidates from Algorithm 1 on the
    main lane as it will be once every running plan is done, each verified in 2-D
    against the whole plan (``bridge.guidance.fleet_plan``). ``outgoing_s_m``: where
    it is along the route at that instant (a little ahead of D or behind it), so the
    plan starts where the vehicle is."""
    cfg = cfg or PlannerConfig()
    design = corridor.design
    p = design.params
    v_m = p.main_lane_speed_m_s
    spacing = p.safety_distance_m + cfg.buffer_m
    t0 = state.t_s
    # Algorithm 1 is time-based: a point d upstream of Q reaches Q d / V_m later. Each
    # main-lane vehicle (and each earlier leaver) is placed where, flying V_m from now,
    # it would be where the plan puts it once every running room and leaver is done.
    settle = state.settle_s
    if settle > 0.0:
        grid = time_grid(settle, cfg.dt_s)
        ahead = predict(corridor, state, grid, accel_m_s2=cfg.accel_m_s2)
        lane_now = ahead.upstream_m[-1] + v_m * grid[-1]
    else:
        ahead = None
        lane_now = np.array(
            [v.upstream_m for v in state.main]
            + [corridor.outgoing_path_m - lv.s_at_s(t0 - lv.start_t_s) for lv in state.leavers]
        )
    lane_ids = [v.id for v in state.main] + [v.id for v in state.leavers]
    upstream = np.asarray(lane_now, dtype=np.float64)
    patch = find_patch(design, upstream)
    patch_ids = tuple(lane_ids[i] for i in patch.indices)
    paper = paper_choice(patch, v_m, spacing)
    template = Decision(
        vehicle=outgoing_id,
        t_s=t0,
        kind=Kind.DEFER,
        paper_kind=paper.kind if paper else Kind.DEFER,
        paper_t_out_s=paper.t_out_s if paper else None,
        patch_ids=patch_ids,
    )
    next_lap = t0 + design.lap_time_s
    if patch_is_full(patch, spacing):
        return replace(
            template,
            reason=(
                f"patch full: dP = {patch.length_m:.1f} m < m (d_s + buffer) = "
                f"{patch.count} x {spacing:g} m = {patch.count * spacing:.1f} m"
            ),
            next_attempt_s=next_lap,
        )

    if cfg.paper_rule:
        return _paper_rule(corridor, state, outgoing_id, outgoing_speed_m_s, cfg, template)
    # Along the lane at the merge, the leaver keeps its merge margin as well.
    lane_spacing = spacing + cfg.merge_margin_m
    margin_note = " + merge margin" if cfg.merge_margin_m > 0 else ""
    cands = candidates(patch, v_m, lane_spacing)
    # Past a merge the leaver and any vehicle slowed for it settle back to V_m within
    # ``recover_s``; a candidate is predicted to its own merge, the margin and that. The
    # base plan goes as far as any insertion point the candidates' windows allow.
    v_lo, v_hi = command_limits(p)
    recover_s = (v_hi - v_lo) / cfg.accel_m_s2
    latest = max([settle, patch.end_m / v_m, *(c.t_out_s for c in cands)])
    t_rel = time_grid(latest + cfg.margin_s + recover_s, cfg.dt_s)
    base = predict(corridor, state, t_rel, accel_m_s2=cfg.accel_m_s2)
    base_pairs = pair_minima(base)
    floors = base_pairs.as_dict()
    running = [r for r in state.rooms if r.until_s > t0 + 1e-9]
    rejected: list[str] = []
    cache: dict[object, tuple[Prediction, PairMinima]] = {}
    fake = _traffic_for_profiles(outgoing_id, outgoing_speed_m_s, t0)

    for cand in cands:
        label = cand.kind.value if cand.kind is not Kind.GAP else f"gap g_{cand.gap_index}"
        room: RoomPlan | None = None
        if cand.kind is Kind.COMPRESS:
            label = f"compress h={cand.h}"
            if running:
                until = max(r.until_s for r in running)
                rejected.append(
                    f"{label}: a compression is still making room (until t = {until:.1f} s)"
                )
                continue
            # Earlier leavers still on the branch keep their own profiles: Algorithm 2
            # moves main-lane vehicles only (a leaver counts as a neighbour once merged).
            movable = {v.id for v in state.main}
            ids_main = tuple(i for i in patch_ids if i in movable)
            room = _room_plan(corridor, patch, patch_ids, ids_main, cand, t0, lane_spacing, cfg)
        lo_m, hi_m = _window_m(patch, cand, lane_spacing, upstream)
        if hi_m < lo_m:
            rejected.append(
                f"{label}: no room for d_s + buffer{margin_note} = {lane_spacing:g} m from "
                f"the main-lane vehicles on both sides"
            )
            continue
        window_s = (lo_m / v_m, hi_m / v_m)
        tries = [
            (kind, found)
            for kind in (ProfileKind.CONSTANT, ProfileKind.BLEND)
            for found in _profiles_for(
                kind, cand.t_out_s, window_s, corridor, fake, cfg, outgoing_s_m
            )
        ]
        if not tries:
            rejected.append(
                f"{label}: cannot cover L = {corridor.outgoing_path_m:.1f} m in "
                f"{window_s[0]:.2f}-{window_s[1]:.2f} s within the speed and acceleration limits"
            )
        for kind, (prof, t_out) in tries:
            leaver = Leaver(
                outgoing_id,
                with_merge_transition(prof, v_m, cfg.accel_m_s2),
                t0,
                t0 + t_out,
                outgoing_s_m,
            )
            extra = [] if room is None else [RunningRoom(room, t0 + t_out)]
            steps = min(
                t_rel.size,
                int(np.ceil((max(settle, t_out) + cfg.margin_s + recover_s) / cfg.dt_s)) + 1,
            )
            t_own = t_rel[:steps]
            if running:
                trial = replace(state, leavers=(*state.leavers, leaver))
                pred = predict(corridor, trial, t_rel, accel_m_s2=cfg.accel_m_s2, extra_rooms=extra)
                pairs = pair_minima(pred)
                start = _start_distances(pred, outgoing_id)
            else:
                # No room-making outlives the merge (a new room ends at it): the leaver
                # changes nothing else, so the lane is predicted once per room plan and
                # only the leaver's own pairs are added.
                key = (cand.gap_index, cand.kind, round(t_out, 9))
                if room is None:
                    lane_pairs = base_pairs
                    lane = base.head(steps)
                elif key in cache:
                    lane, lane_pairs = cache[key]
                else:
                    lane = predict(
                        corridor, state, t_own, accel_m_s2=cfg.accel_m_s2, extra_rooms=extra
                    )
                    lane_pairs = pair_minima(lane)
                    cache[key] = (lane, lane_pairs)
                own, at_start = leaver_pairs(corridor, lane, t0, leaver)
                pairs = merged(lane_pairs, own)
                start = {
                    (int(a), int(b)): float(m)
                    for (a, b), m in zip(own.pairs, at_start, strict=True)
                }
            viol = check(pairs, {**floors, **start}, spacing)
            if viol is not None:
                rejected.append(
                    f"{label} ({kind.value}, t_out {t_out:.2f} s): predicted "
                    f"{viol.m:.1f} m between {viol.pair[0]} and {viol.pair[1]} at "
                    f"t = {t0 + viol.t_rel_s:.1f} s < {viol.floor_m:.1f} m"
                )
                continue
            moved = ""
            if abs(t_out - cand.t_out_s) > 1e-9:
                middle = 0.5 * (window_s[0] + window_s[1])
                if abs(t_out - middle) < 1e-6:
                    why = "to the middle of the free stretch (nearer, separation was lost)"
                elif window_s[0] - 1e-9 <= cand.t_out_s <= window_s[1] + 1e-9:
                    why = "to fit the acceleration limit"
                else:
                    why = "to keep d_s + buffer from the main-lane vehicles outside the patch"
                moved = f"; t_out moved from {cand.t_out_s:.2f} s to {t_out:.2f} s {why}"
            paper_note = (
                "the paper's choice"
                if paper is not None and cand == paper
                else f"the paper's choice was {paper.kind.value if paper else 'defer'}"
            )
            predicted = pairs.closest()
            return replace(
                template,
                kind=cand.kind,
                t_out_s=t_out,
                v_out_m_s=corridor.outgoing_path_m / t_out,
                gap_index=cand.gap_index,
                insert_at_m=t_out * v_m,
                profile=prof,
                room=room,
                reason=f"{label}, {kind.value} profile: {paper_note}{moved}",
                rejected=tuple(rejected),
                predicted=predicted,
                start_s_m=outgoing_s_m,
            )
    del ahead
    return replace(
        template,
        reason="no candidate keeps d_s + buffer in prediction" if rejected else "no candidate",
        rejected=tuple(rejected),
        next_attempt_s=next_lap,
    )


def _paper_rule(
    corridor: Corridor,
    state: PlanState,
    outgoing_id: int,
    outgoing_speed_m_s: float,
    cfg: PlannerConfig,
    template: Decision,
) -> Decision:
    """The paper's Algorithm 1 as printed: the main lane as it is now (an earlier leaver
    where it would be at V_m from its merge), spacing d_s, constant V_out = L / t_out,
    no check of any kind."""
    design = corridor.design
    p = design.params
    v_m = p.main_lane_speed_m_s
    d_s = p.safety_distance_m
    t0 = state.t_s
    ups = [v.upstream_m for v in state.main] + [v_m * (lv.merge_t_s - t0) for lv in state.leavers]
    ids = [v.id for v in state.main] + [lv.id for lv in state.leavers]
    patch = find_patch(design, np.asarray(ups, dtype=np.float64))
    choice = paper_choice(patch, v_m, d_s)
    if choice is None:
        return replace(
            template,
            reason="paper rule: patch full",
            next_attempt_s=t0 + design.lap_time_s,
        )
    length = corridor.outgoing_path_m
    v_out = length / choice.t_out_s
    v_lo, v_hi = command_limits(p)
    v_out = min(max(v_out, v_lo), v_hi)
    prof = solve_profile(
        length,
        choice.t_out_s,
        v_start_m_s=outgoing_speed_m_s,
        v_end_m_s=None,
        accel_m_s2=cfg.accel_m_s2,
        v_min_m_s=v_lo,
        v_max_m_s=v_hi,
    ) or SpeedProfile(ProfileKind.CONSTANT, (0.0, choice.t_out_s), (v_out, v_out), v_out)
    room = None
    patch_ids = tuple(ids[i] for i in patch.indices)
    if choice.kind is Kind.COMPRESS:
        room = _room_plan(corridor, patch, patch_ids, patch_ids, choice, t0, d_s, cfg)
    return replace(
        template,
        kind=choice.kind,
        t_out_s=choice.t_out_s,
        v_out_m_s=length / choice.t_out_s,
        gap_index=choice.gap_index,
        insert_at_m=choice.insert_at_m,
        profile=prof,
        room=room,
        reason="the paper's rule as printed (no verification)",
    )


def _room_plan(
    corridor: Corridor,
    patch: Patch,
    patch_ids: tuple[int, ...],
    movable: tuple[int, ...],
    cand: Candidate,
    t0: float,
    spacing_m: float,
    cfg: PlannerConfig,
) -> RoomPlan:
    """Algorithm 2's plan for compressing into gap ``cand``: the patch's UAVs before the
    gap speed up, the rest slow down (of them, only those in ``movable``)."""
    p = corridor.design.params
    v_lo, v_hi = command_limits(p)
    h = cand.gap_index + 1
    keep = set(movable)
    return RoomPlan(
        t_decision_s=t0,
        ahead_ids=tuple(i for i in patch_ids[: h - 1] if i in keep),
        behind_ids=tuple(i for i in patch_ids[h - 1 :] if i in keep),
        patch_front_m=patch.front_m,
        patch_end_m=patch.end_m,
        main_speed_m_s=p.main_lane_speed_m_s,
        speed_min_m_s=v_lo,
        speed_max_m_s=v_hi,
        spacing_m=spacing_m,
        approach_accel_m_s2=cfg.approach_accel_m_s2,
        leader_brake_m_s2=cfg.accel_m_s2,
    )


def _traffic_for_profiles(outgoing_id: int, speed_m_s: float, t_s: float) -> Traffic:
    """The outgoing vehicle's start, in the form ``_profiles_for`` reads."""
    return Traffic(t_s, (), (), (), outgoing_id, speed_m_s)


def _start_distances(pred: Prediction, vehicle: int) -> dict[tuple[int, int], float]:
    """Distances at the start between ``vehicle`` and every other (a pair that starts
    closer than d_s + buffer is held to not closing in)."""
    k = pred.ids.index(vehicle)
    pts = pred.points_at(0)
    diff = pts - pts[k]
    dist = np.hypot(diff[:, 0], diff[:, 1])
    return {
        (min(vehicle, other), max(vehicle, other)): float(dist[j])
        for j, other in enumerate(pred.ids)
        if other != vehicle
    }


_warmed = False
"""Whether this process has run ``warm_up``."""


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel a decision uses, by deciding a
    small compression, once a process: a first decision in a real-time run must not
    stall the loop for the seconds a cold compile takes, nor a lockstep flight for the
    tens of ms that loading the kernels from the cache takes (Case 1's first decision
    took 37 ms of a 0.35 s flight)."""
    global _warmed
    if _warmed:
        return
    _warmed = True
    from bridge.corridor import CorridorParams, design_corridor

    corridor = Corridor(design_corridor(CorridorParams()))
    traffic = Traffic(
        t_s=0.0,
        main_ids=(1, 2, 3, 4, 5, 6),
        main_upstream_m=(340.0, 420.0, 500.0, 580.0, 675.0, 730.0),
        main_speed_m_s=(25.0,) * 6,
        outgoing_id=7,
        outgoing_speed_m_s=25.0,
    )
    state = PlanState(
        0.0,
        main=tuple(
            MainVehicle(i, d, v, 25.0)
            for i, d, v in zip(
                traffic.main_ids, traffic.main_upstream_m, traffic.main_speed_m_s, strict=True
            )
        ),
    )
    plan_in_fleet(corridor, state, 7, 25.0)
    dec = plan_reinsertion(corridor, traffic)
    if dec.room is not None:
        running = PlanState(0.0, main=state.main, rooms=(RunningRoom(dec.room, 20.0),))
        plan_in_fleet(corridor, running, 8, 25.0)
        ids = np.array(traffic.main_ids, dtype=np.int64)
        ups = np.array(traffic.main_upstream_m)
        making_room_speeds(dec.room, 0.0, ids, ups, ups * 0 + 25.0, ups * 0 + 25.0)
