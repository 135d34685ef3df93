"""The reinsertion decision: Algorithm 1's candidates, each verified by prediction.

A plan is accepted only when the prediction of every vehicle's 2-D motion to the merge
plus a margin keeps every pair involving the outgoing vehicle at least d_s apart, and
does not bring any other pair closer than d_s (or closer than it already was, for
traffic that starts in conflict). Candidates are tried in order: the paper's choice,
then the next fitting gaps, then compression into the gaps from the largest down; each
with the paper's constant-speed profile first and a profile that blends to V_m before
the merge second. The record says what was chosen, what the paper would have chosen,
and why every earlier attempt was turned down.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from bridge.corridor.lanes import Corridor
from bridge.guidance.insertion import (
    Candidate,
    Kind,
    Patch,
    candidates,
    find_patch,
    paper_choice,
    patch_is_full,
)
from bridge.guidance.making_room import RoomPlan
from bridge.guidance.prediction import (
    Separation,
    Traffic,
    closest,
    main_lane_points,
    min_against,
    min_along_lane,
    min_pairwise,
    predict_main_lane,
    route_points,
    time_grid,
    with_merge_transition,
)
from bridge.guidance.speed_profile import ProfileKind, SpeedProfile, solve_profile

TOLERANCE_M = 0.05
"""Integration error allowed in a 0.1 s prediction (the truth allowance is 0.5 m)."""


@dataclass(frozen=True)
class PlannerConfig:
    buffer_m: float = 2.0
    """Added to d_s for every planned spacing (SPEC section 8)."""
    accel_m_s2: float = 3.0
    """Longitudinal acceleration the vehicles are assumed to manage."""
    approach_accel_m_s2: float = 2.4
    """Deceleration planned for closing up on a vehicle or the patch edge (Algorithm 2)."""
    margin_s: float = 10.0
    """Prediction horizon past the planned merge."""
    dt_s: float = 0.1

    def __post_init__(self) -> None:
        if self.buffer_m < 0:
            raise ValueError(f"buffer_m must be >= 0, got {self.buffer_m}")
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
) -> list[tuple[SpeedProfile, float]]:
    """Profiles of ``kind`` to try: for the t_out in the window nearest the paper's that
    the limits allow, and for the middle of the window (the most room on both sides)."""
    p = corridor.design.params
    length = corridor.outgoing_path_m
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
                v_min_m_s=p.speed_min_m_s,
                v_max_m_s=p.speed_max_m_s,
            )
            if prof is not None:
                out.append((prof, float(t)))
                break
    return out


def plan_reinsertion(
    corridor: Corridor, traffic: Traffic, cfg: PlannerConfig | None = None
) -> Decision:
    """Decide the reinsertion of ``traffic.outgoing_id``, which is at D at ``traffic.t_s``."""
    cfg = cfg or PlannerConfig()
    design = corridor.design
    p = design.params
    v_m = p.main_lane_speed_m_s
    spacing = p.safety_distance_m + cfg.buffer_m
    d_s = p.safety_distance_m
    upstream = np.asarray(traffic.main_upstream_m, dtype=np.float64)
    patch = find_patch(design, upstream)
    patch_ids = tuple(traffic.main_ids[i] for i in patch.indices)
    paper = paper_choice(patch, v_m, spacing)
    template = Decision(
        vehicle=traffic.outgoing_id,
        t_s=traffic.t_s,
        kind=Kind.DEFER,
        paper_kind=paper.kind if paper else Kind.DEFER,
        paper_t_out_s=paper.t_out_s if paper else None,
        patch_ids=patch_ids,
    )
    next_lap = traffic.t_s + design.lap_time_s
    if patch_is_full(patch, spacing):
        return replace(
            template,
            reason=(
                f"patch full: dP = {patch.length_m:.1f} m < m (d_s + buffer) = "
                f"{patch.count} x {spacing:g} m = {patch.count * spacing:.1f} m"
            ),
            next_attempt_s=next_lap,
        )

    # Everything but the outgoing vehicle, without a plan: shared by the gap candidates.
    cands = candidates(patch, v_m, spacing)
    horizon = max(c.t_out_s for c in cands) + cfg.margin_s
    t_rel = time_grid(horizon, cfg.dt_s)
    main_ids = list(traffic.main_ids)
    other_ids = [v.id for v in traffic.others]
    others_pts = route_points(traffic.others, t_rel)

    def everyone_else(
        plan: RoomPlan | None, until_s: float
    ) -> tuple[np.ndarray, Separation | None]:
        d = predict_main_lane(
            traffic,
            t_rel,
            main_speed_m_s=v_m,
            accel_m_s2=cfg.accel_m_s2,
            plan=plan,
            plan_until_s=until_s,
        )
        main_pts = main_lane_points(corridor, d)
        pts = np.concatenate([main_pts, others_pts], axis=1)
        seps = [min_along_lane(d, main_ids, t_rel), min_pairwise(others_pts, other_ids, t_rel)]
        for k, vid in enumerate(other_ids):
            seps.append(min_against(others_pts[:, k], vid, main_pts, main_ids, t_rel))
        return pts, closest(*seps)

    cruise_pts, cruise_sep = everyone_else(None, 0.0)
    floor_m = d_s if cruise_sep is None else min(d_s, cruise_sep.m)
    route = corridor.outgoing_route()
    rejected: list[str] = []

    for cand in cands:
        label = cand.kind.value if cand.kind is not Kind.GAP else f"gap g_{cand.gap_index}"
        if cand.kind is Kind.COMPRESS:
            label = f"compress h={cand.h}"
            h = cand.gap_index + 1
            room = RoomPlan(
                t_decision_s=traffic.t_s,
                ahead_ids=patch_ids[: h - 1],
                behind_ids=patch_ids[h - 1 :],
                patch_front_m=patch.front_m,
                patch_end_m=patch.end_m,
                main_speed_m_s=v_m,
                speed_min_m_s=p.speed_min_m_s,
                speed_max_m_s=p.speed_max_m_s,
                spacing_m=spacing,
                approach_accel_m_s2=cfg.approach_accel_m_s2,
                leader_brake_m_s2=cfg.accel_m_s2,
            )
            pts, sep_rest = everyone_else(room, cand.t_out_s)
        else:
            room = None
            pts, sep_rest = cruise_pts, cruise_sep
        if sep_rest is not None and sep_rest.m < floor_m - TOLERANCE_M:
            rejected.append(
                f"{label}: making room brings {sep_rest.pair[0]} and {sep_rest.pair[1]} "
                f"to {sep_rest.m:.1f} m at t = {traffic.t_s + sep_rest.t_s:.1f} s"
            )
            continue
        lo_m, hi_m = _window_m(patch, cand, spacing, upstream)
        if hi_m < lo_m:
            rejected.append(
                f"{label}: no room for d_s + buffer = {spacing:g} m from the main-lane "
                f"vehicles on both sides"
            )
            continue
        window_s = (lo_m / v_m, hi_m / v_m)
        tries = [
            (kind, found)
            for kind in (ProfileKind.CONSTANT, ProfileKind.BLEND)
            for found in _profiles_for(kind, cand.t_out_s, window_s, corridor, traffic, cfg)
        ]
        if not tries:
            rejected.append(
                f"{label}: cannot cover L = {corridor.outgoing_path_m:.1f} m in "
                f"{window_s[0]:.2f}-{window_s[1]:.2f} s within the speed and acceleration limits"
            )
        for kind, (prof, t_out) in tries:
            flown = with_merge_transition(prof, v_m, cfg.accel_m_s2)
            n = min(t_rel.size, int(np.ceil((t_out + cfg.margin_s) / cfg.dt_s)) + 1)
            track = route.points(flown.distance_at(t_rel[:n]))
            sep_out = min_against(
                track, traffic.outgoing_id, pts[:n], main_ids + other_ids, t_rel[:n]
            )
            if sep_out is not None and sep_out.m < d_s - TOLERANCE_M:
                rejected.append(
                    f"{label} ({kind.value}, t_out {t_out:.2f} s): predicted "
                    f"{sep_out.m:.1f} m between "
                    f"{sep_out.pair[0]} and {sep_out.pair[1]} at "
                    f"t = {traffic.t_s + sep_out.t_s:.1f} s < d_s = {d_s:g} m"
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
                predicted=closest(sep_out, sep_rest),
            )
    return replace(
        template,
        reason="no candidate keeps d_s in prediction" if rejected else "no candidate",
        rejected=tuple(rejected),
        next_attempt_s=next_lap,
    )
