"""Predict every vehicle's 2-D motion along its path and measure separations.

Pure numpy. Main-lane vehicles are stepped in closed loop under Algorithm 2's speed law
(their speed follows the command within an acceleration limit); the outgoing vehicle
follows a speed profile along D -> F -> Q and on along the main lane, then changes to
V_m; every other vehicle (loiter, incoming) keeps its speed along its route.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bridge.corridor.geometry import FloatArray
from bridge.corridor.lanes import Corridor, Route
from bridge.guidance.making_room import RoomPlan, making_room_speeds
from bridge.guidance.speed_profile import SpeedProfile
from bridge.separation import MinSeparation


@dataclass(frozen=True)
class RouteVehicle:
    """A vehicle that keeps ``speed_m_s`` along ``route`` from arc length ``s_m``."""

    id: int
    route: Route
    s_m: float
    speed_m_s: float


@dataclass(frozen=True)
class Traffic:
    """The corridor at the decision instant ``t_s``."""

    t_s: float
    main_ids: tuple[int, ...]
    main_upstream_m: tuple[float, ...]
    """Distance upstream of Q of each main-lane vehicle."""
    main_speed_m_s: tuple[float, ...]
    outgoing_id: int
    outgoing_speed_m_s: float
    others: tuple[RouteVehicle, ...] = ()

    def __post_init__(self) -> None:
        if not len(self.main_ids) == len(self.main_upstream_m) == len(self.main_speed_m_s):
            raise ValueError("main_ids, main_upstream_m and main_speed_m_s differ in length")
        ids = [*self.main_ids, self.outgoing_id, *(v.id for v in self.others)]
        if len(set(ids)) != len(ids):
            raise ValueError(f"vehicle ids must be unique, got {sorted(ids)}")


Separation = MinSeparation
"""A prediction's closest approach; its ``t_s`` counts from the decision instant."""


def time_grid(horizon_s: float, dt_s: float) -> FloatArray:
    n = max(2, int(np.ceil(horizon_s / dt_s)) + 1)
    return np.linspace(0.0, (n - 1) * dt_s, n)


def predict_main_lane(
    traffic: Traffic,
    t_rel_s: FloatArray,
    *,
    main_speed_m_s: float,
    accel_m_s2: float,
    plan: RoomPlan | None = None,
    plan_until_s: float = np.inf,
) -> FloatArray:
    """Distances upstream of Q over the time grid, shape (T, m)."""
    ids = np.asarray(traffic.main_ids, dtype=np.int64)
    d = np.asarray(traffic.main_upstream_m, dtype=np.float64).copy()
    v = np.asarray(traffic.main_speed_m_s, dtype=np.float64).copy()
    out = np.empty((t_rel_s.size, d.size))
    if d.size == 0:
        return out
    out[0] = d
    cmd = np.full(d.shape, main_speed_m_s)
    for k in range(1, t_rel_s.size):
        dt = t_rel_s[k] - t_rel_s[k - 1]
        t_prev = t_rel_s[k - 1]
        if plan is not None and t_prev < plan_until_s:
            cmd = making_room_speeds(plan, traffic.t_s + t_prev, ids, d, v, cmd)
        else:
            cmd = np.full(d.shape, main_speed_m_s)
        v_new = v + np.clip(cmd - v, -accel_m_s2 * dt, accel_m_s2 * dt)
        d = d - 0.5 * (v + v_new) * dt
        v = v_new
        out[k] = d
    return out


def with_merge_transition(
    profile: SpeedProfile, main_speed_m_s: float, accel_m_s2: float
) -> SpeedProfile:
    """The profile extended past the merge by the change to V_m at ``accel_m_s2``."""
    final = profile.final_m_s
    t_change = abs(main_speed_m_s - final) / accel_m_s2
    if t_change < 1e-9:
        return profile
    return SpeedProfile(
        kind=profile.kind,
        times_s=(*profile.times_s, profile.duration_s + t_change),
        speeds_m_s=(*profile.speeds_m_s, main_speed_m_s),
        cruise_m_s=profile.cruise_m_s,
    )


def main_lane_points(corridor: Corridor, upstream_m: FloatArray) -> FloatArray:
    """(T, m) distances upstream of Q -> (T, m, 2) corridor points."""
    out = np.empty((*upstream_m.shape, 2))
    out[..., 0] = corridor.Q[0] - upstream_m
    out[..., 1] = corridor.main_lane_y_m
    return out


def route_points(vehicles: Sequence[RouteVehicle], t_rel_s: FloatArray) -> FloatArray:
    """(T, n, 2) points of constant-speed route vehicles."""
    out = np.empty((t_rel_s.size, len(vehicles), 2))
    for i, veh in enumerate(vehicles):
        out[:, i] = veh.route.points(veh.s_m + veh.speed_m_s * t_rel_s)
    return out


def min_pairwise(points: FloatArray, ids: Sequence[int], t_rel_s: FloatArray) -> Separation | None:
    """Closest approach among all pairs of (T, n, 2) trajectories."""
    n = points.shape[1]
    if n < 2:
        return None
    diff = points[:, :, None, :] - points[:, None, :, :]
    dist = np.sqrt(np.einsum("tijk,tijk->tij", diff, diff))
    iu = np.triu_indices(n, k=1)
    pair_dist = dist[:, iu[0], iu[1]]
    flat = int(np.argmin(pair_dist))
    k, p = np.unravel_index(flat, pair_dist.shape)
    i, j = int(iu[0][p]), int(iu[1][p])
    return Separation(float(pair_dist[k, p]), float(t_rel_s[k]), (ids[i], ids[j]))


def min_along_lane(
    upstream_m: FloatArray, ids: Sequence[int], t_rel_s: FloatArray
) -> Separation | None:
    """Closest approach among vehicles on one straight lane, (T, m) positions along it:
    only neighbours in order along the lane need comparing."""
    if upstream_m.shape[1] < 2:
        return None
    order = np.argsort(upstream_m, axis=1, kind="stable")
    ranked = np.take_along_axis(upstream_m, order, axis=1)
    gaps = np.diff(ranked, axis=1)
    k, p = np.unravel_index(int(np.argmin(gaps)), gaps.shape)
    i, j = int(order[k, p]), int(order[k, p + 1])
    return Separation(float(gaps[k, p]), float(t_rel_s[k]), (ids[i], ids[j]))


def min_against(
    track: FloatArray, track_id: int, points: FloatArray, ids: Sequence[int], t_rel_s: FloatArray
) -> Separation | None:
    """Closest approach of one (T, 2) trajectory to each of (T, n, 2) others."""
    if points.shape[1] == 0:
        return None
    diff = points - track[:, None, :]
    dist = np.sqrt(np.einsum("tik,tik->ti", diff, diff))
    flat = int(np.argmin(dist))
    k, i = np.unravel_index(flat, dist.shape)
    return Separation(float(dist[k, i]), float(t_rel_s[k]), (track_id, ids[int(i)]))


def closest(*seps: Separation | None) -> Separation | None:
    real = [s for s in seps if s is not None]
    return min(real, key=lambda s: s.m) if real else None
