"""The fleet plan: every vehicle's committed future, predicted in 2-D and checked pair by
pair (pure; numba for the closed-loop main lane).

What the plan holds at an instant ``t_s``:

- main-lane vehicles, under Algorithm 2 for every room-making plan still running
  (``RunningRoom``) and V_m otherwise, each speed following its command within the
  acceleration limit;
- leavers on the outgoing branch, each on its own speed profile to its planned merge
  at Q and then changing to V_m on the main lane, where from the merge on they count
  as neighbours for Algorithm 2;
- everything else on a route at constant speed (loiter UAVs in their slots).

``predict`` gives every vehicle's corridor points over a time grid; ``pair_minima``
the closest approach of every pair that can meet: neighbours along the main lane,
and every leaver against every vehicle (the loiter circle and the main lane are
apart by the corridor's design, d_L + R_T > d_s, so their own vehicles never meet).
``check`` holds a new plan to the floors of the current one: every pair at least
d_s + buffer, or, for a pair already closer in the current plan, no closer than that.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from bridge.corridor.geometry import FloatArray
from bridge.corridor.lanes import Corridor, Route
from bridge.guidance.making_room import IntArray, RoomPlan, room_commands
from bridge.guidance.prediction import RouteVehicle
from bridge.guidance.speed_profile import SpeedProfile
from bridge.separation import MinSeparation
from units.compiled import jit

TOLERANCE_M = 0.05
"""Numerical slack of a floor (the prediction's own error is in the buffer)."""


@dataclass(frozen=True)
class MainVehicle:
    id: int
    upstream_m: float
    """Distance upstream of Q."""
    speed_m_s: float
    command_m_s: float
    """Its speed command of the last step (Algorithm 2 remembers it)."""


@dataclass(frozen=True)
class Leaver:
    """A vehicle on the outgoing branch (or leaving D now) on its committed plan: the
    arc length along D -> F -> Q -> main lane ``s_at(t - start_t_s)`` (the guidance
    holds it to that, ``FleetGuidance``'s plan keeping)."""

    id: int
    profile: SpeedProfile
    """From ``s0_m`` at ``start_t_s``, to the merge and on to V_m."""
    start_t_s: float
    merge_t_s: float
    s0_m: float = 0.0
    """Its arc length along the route when the plan starts (0 at D)."""

    def s_at(self, tau_s: FloatArray) -> FloatArray:
        """Arc length ``tau_s`` after the plan's start."""
        out: FloatArray = self.s0_m + self.profile.distance_at(tau_s)
        return out

    def s_at_s(self, tau_s: float) -> float:
        """``s_at`` for one time, in plain floats (``SpeedProfile.distance_at_s``)."""
        return self.s0_m + self.profile.distance_at_s(tau_s)


@dataclass(frozen=True)
class Diverter:
    """A main-lane vehicle diverted into the loiter, on its committed plan: arc length
    ``s_at(t - start_t_s)`` along its ``route`` (the main lane from where it was at the
    decision to E, the incoming transit link to C, the transit lane to I, then round
    the loiter circle in its slot)."""

    id: int
    route: Route
    profile: SpeedProfile
    """From its position at ``start_t_s``: V_m to E, the branch profile to I (arriving
    at the slot speed), then on at it."""
    start_t_s: float
    arrive_t_s: float
    """At I, as its slot passes."""
    slot: int

    def s_at(self, tau_s: FloatArray) -> FloatArray:
        out: FloatArray = self.profile.distance_at(tau_s)
        return out

    def s_at_s(self, tau_s: float) -> float:
        return self.profile.distance_at_s(tau_s)

    @property
    def leave_main_m(self) -> float:
        """Arc length at E."""
        return self.route.offsets_m[1]

    @property
    def entry_m(self) -> float:
        """Arc length at I."""
        return self.route.offsets_m[3]


@dataclass(frozen=True)
class RunningRoom:
    plan: RoomPlan
    until_s: float
    """Algorithm 2 runs until this time (the merge of the leaver it made room for)."""


@dataclass(frozen=True)
class PlanState:
    """The fleet at the plan's instant ``t_s``."""

    t_s: float
    main: tuple[MainVehicle, ...] = ()
    leavers: tuple[Leaver, ...] = ()
    others: tuple[RouteVehicle, ...] = ()
    rooms: tuple[RunningRoom, ...] = ()
    diverters: tuple[Diverter, ...] = ()

    def __post_init__(self) -> None:
        ids = [v.id for v in self.main] + [v.id for v in self.leavers]
        ids += [v.id for v in self.diverters] + [v.id for v in self.others]
        if len(set(ids)) != len(ids):
            raise ValueError(f"vehicle ids must be unique, got {sorted(ids)}")

    @property
    def settle_s(self) -> float:
        """Time after ``t_s`` when every running room and every leaver is done."""
        ends = [r.until_s for r in self.rooms] + [lv.merge_t_s for lv in self.leavers]
        ends += [d.arrive_t_s for d in self.diverters]
        return max([0.0, *(e - self.t_s for e in ends)])


@dataclass
class Prediction:
    t_rel_s: FloatArray
    ids: list[int]
    """main, then leavers, then diverters, then others."""
    n_main: int
    n_leavers: int
    upstream_m: FloatArray
    """(T, main + leavers): distance upstream of Q (leavers: L - s, along their path)."""
    route_points: FloatArray
    """(T, leavers + diverters + others, 2) corridor points of the vehicles off the main
    lane (the main lane's are ``Q_x - upstream``, ``main_lane_y``: not stored, computed
    where needed)."""
    q_x_m: float
    main_y_m: float
    n_diverters: int = 0
    """Diverters are tracked like leavers (every pair with them is checked) but are
    not main-lane vehicles for Algorithm 2 (it does not make room around them)."""

    @property
    def points(self) -> FloatArray:
        """(T, n, 2) corridor points of every vehicle."""
        m = self.n_main
        out = np.empty((self.t_rel_s.size, len(self.ids), 2))
        out[:, :m, 0] = self.q_x_m - self.upstream_m[:, :m]
        out[:, :m, 1] = self.main_y_m
        out[:, m:] = self.route_points
        return out

    def points_at(self, k: int) -> FloatArray:
        """(n, 2) every vehicle's point at step ``k``."""
        m = self.n_main
        out = np.empty((len(self.ids), 2))
        out[:m, 0] = self.q_x_m - self.upstream_m[k, :m]
        out[:m, 1] = self.main_y_m
        out[m:] = self.route_points[k]
        return out

    def head(self, steps: int) -> Prediction:
        """The first ``steps`` steps."""
        if steps >= self.t_rel_s.size:
            return self
        return replace(
            self,
            t_rel_s=self.t_rel_s[:steps],
            upstream_m=self.upstream_m[:steps],
            route_points=self.route_points[:steps],
        )


@jit
def _predict_lane(
    d0: FloatArray,
    v0: FloatArray,
    cmd0: FloatArray,
    forced_d: FloatArray,
    forced_v: FloatArray,
    prms: FloatArray,
    untils: FloatArray,
    aheads: IntArray,
    behinds: IntArray,
    t0: float,
    t_rel: FloatArray,
    v_m: float,
    accel: float,
) -> FloatArray:
    """Main lane in closed loop: (T, m + l) distances upstream of Q.
    The first m vehicles are free; the last l follow ``forced_*`` and count as
    neighbours once at or past Q. Room r runs while t < ``untils[r]`` (relative)."""
    m = d0.size
    l_ = forced_d.shape[1]
    n = m + l_
    steps = t_rel.size
    out = np.empty((steps, n))
    d = np.empty(n)
    v = np.empty(n)
    prev = np.empty(n)
    cmd = np.empty(n)
    for i in range(m):
        d[i], v[i], prev[i] = d0[i], v0[i], cmd0[i]
    for j in range(l_):
        d[m + j], v[m + j], prev[m + j] = forced_d[0, j], forced_v[0, j], forced_v[0, j]
    out[0] = d
    rank = np.empty(n, dtype=np.int64)
    # Every vehicle nearest Q first, kept sorted by insertion (nearly sorted from one
    # step to the next: O(n), no allocation); ``order`` is its present part.
    by_d = np.argsort(d, kind="mergesort")
    order_buf = np.empty(n, dtype=np.int64)
    for k in range(1, steps):
        dt = t_rel[k] - t_rel[k - 1]
        t_prev = t_rel[k - 1]
        for i in range(n):
            cmd[i] = v_m
        active = False
        for r in range(untils.size):
            if t_prev < untils[r]:
                active = True
        if active:
            for a in range(1, n):
                cur = by_d[a]
                b = a - 1
                while b >= 0 and (d[by_d[b]] > d[cur] or (d[by_d[b]] == d[cur] and by_d[b] > cur)):
                    by_d[b + 1] = by_d[b]
                    b -= 1
                by_d[b + 1] = cur
            count = 0
            for a in range(n):
                i = by_d[a]
                rank[i] = -1
                if i < m or d[i] <= 0.0:
                    order_buf[count] = i
                    count += 1
            order = order_buf[:count]
            for p in range(count):
                rank[order[p]] = p
            for r in range(untils.size):
                if t_prev < untils[r]:
                    room_commands(
                        cmd, prms[r], aheads[r], behinds[r], t0 + t_prev, order, rank, d, v, prev
                    )
        for i in range(m):
            dv = min(max(cmd[i] - v[i], -accel * dt), accel * dt)
            v_new = v[i] + dv
            d[i] -= 0.5 * (v[i] + v_new) * dt
            v[i] = v_new
            prev[i] = cmd[i]
        for j in range(l_):
            d[m + j] = forced_d[k, j]
            v[m + j] = forced_v[k, j]
        out[k] = d
    return out


def time_grid(horizon_s: float, dt_s: float) -> FloatArray:
    n = max(2, int(np.ceil(horizon_s / dt_s)) + 1)
    return np.linspace(0.0, (n - 1) * dt_s, n)


def predict(
    corridor: Corridor,
    state: PlanState,
    t_rel_s: FloatArray,
    *,
    accel_m_s2: float,
    extra_rooms: Sequence[RunningRoom] = (),
) -> Prediction:
    """Every vehicle of ``state`` over ``t_rel_s`` (from ``state.t_s``)."""
    v_m = corridor.design.params.main_lane_speed_m_s
    length = corridor.outgoing_path_m
    route = corridor.outgoing_route()
    main, leavers, others = state.main, state.leavers, state.others
    diverters = state.diverters
    ids = [v.id for v in main] + [v.id for v in leavers] + [v.id for v in diverters]
    ids += [v.id for v in others]
    steps = t_rel_s.size
    s_lv = np.empty((steps, len(leavers)))
    v_lv = np.empty((steps, len(leavers)))
    for j, lv in enumerate(leavers):
        tau = t_rel_s + (state.t_s - lv.start_t_s)
        s_lv[:, j] = lv.s_at(tau)
        v_lv[:, j] = lv.profile.speed_at(tau)
    rooms = [*state.rooms, *extra_rooms]
    lane_ids = np.array([v.id for v in main] + [v.id for v in leavers], dtype=np.int64)
    width_a = max([1, *(len(r.plan.ahead_ids) for r in rooms)])
    width_b = max([1, *(len(r.plan.behind_ids) for r in rooms)])
    prms = np.zeros((len(rooms), 11))
    untils = np.zeros(len(rooms))
    aheads = np.full((len(rooms), width_a), -1, dtype=np.int64)
    behinds = np.full((len(rooms), width_b), -1, dtype=np.int64)
    for r, room in enumerate(rooms):
        prms[r] = room.plan.params()
        untils[r] = room.until_s - state.t_s
        a, b = room.plan.members(lane_ids)
        aheads[r, : a.size] = a
        behinds[r, : b.size] = b
    upstream = _predict_lane(
        np.array([v.upstream_m for v in main], dtype=np.float64),
        np.array([v.speed_m_s for v in main], dtype=np.float64),
        np.array([v.command_m_s for v in main], dtype=np.float64),
        np.ascontiguousarray(length - s_lv),
        np.ascontiguousarray(v_lv),
        prms,
        untils,
        aheads,
        behinds,
        state.t_s,
        np.ascontiguousarray(t_rel_s, dtype=np.float64),
        v_m,
        accel_m_s2,
    )
    nl, nd = len(leavers), len(diverters)
    off = np.empty((steps, nl + nd + len(others), 2))
    if leavers:
        off[:, :nl] = route.points(s_lv)
    for j, dv in enumerate(diverters):
        off[:, nl + j] = dv.route.points(dv.s_at(t_rel_s + (state.t_s - dv.start_t_s)))
    for k, veh in enumerate(others):
        off[:, nl + nd + k] = veh.route.points(veh.s_m + veh.speed_m_s * t_rel_s)
    return Prediction(
        t_rel_s,
        ids,
        len(main),
        nl,
        upstream,
        off,
        float(corridor.Q[0]),
        float(corridor.main_lane_y_m),
        nd,
    )


@dataclass(frozen=True)
class PairMinima:
    """Closest approach of each pair that can meet: ids (P, 2), metres (P,), when (P,)."""

    pairs: IntArray
    min_m: FloatArray
    t_rel_s: FloatArray

    def as_dict(self) -> dict[tuple[int, int], float]:
        return {
            (int(a), int(b)): float(m) for (a, b), m in zip(self.pairs, self.min_m, strict=True)
        }

    def closest(self) -> MinSeparation | None:
        if self.min_m.size == 0:
            return None
        k = int(np.argmin(self.min_m))
        a, b = self.pairs[k]
        return MinSeparation(float(self.min_m[k]), float(self.t_rel_s[k]), (int(a), int(b)))


def _key(a: int, b: int) -> tuple[int, int]:
    return (a, b) if a < b else (b, a)


@jit
def _neighbour_minima(
    d: FloatArray, order: IntArray, keep: IntArray
) -> tuple[FloatArray, IntArray]:
    """Along one lane, (T, m) distances upstream of Q: for each kept neighbour pair j
    (``order[j]`` then ``order[j + 1]``, their order at the start) the least gap and its
    step; a negative gap means they swapped places."""
    mins = np.full(keep.size, np.inf)
    when = np.zeros(keep.size, dtype=np.int64)
    for p in range(keep.size):
        a, b = order[keep[p]], order[keep[p] + 1]
        for k in range(d.shape[0]):
            g = d[k, b] - d[k, a]
            if g < mins[p]:
                mins[p] = g
                when[p] = k
    return mins, when


def pair_minima(pred: Prediction, only: Sequence[int] | None = None) -> PairMinima:
    """Every main-lane neighbour pair (in their order at the start) and every leaver
    and diverter against every other vehicle; ``only``: just the pairs involving these
    ids."""
    ids = pred.ids
    m, nl = pred.n_main, pred.n_leavers + pred.n_diverters
    rows: list[tuple[int, int]] = []
    mins: list[FloatArray] = []
    whens: list[FloatArray] = []
    t = pred.t_rel_s
    wanted = None if only is None else set(only)
    if m >= 2:
        d = np.ascontiguousarray(pred.upstream_m[:, :m])
        order = np.argsort(d[0], kind="stable")
        keep = np.array(
            [
                j
                for j in range(m - 1)
                if wanted is None or ids[order[j]] in wanted or ids[order[j + 1]] in wanted
            ],
            dtype=np.int64,
        )
        if keep.size:
            g, k = _neighbour_minima(d, order, keep)
            mins.append(g)
            whens.append(t[k])
            rows += [_key(ids[order[j]], ids[order[j + 1]]) for j in keep]
    for j in range(nl):
        a = m + j
        others = [b for b in range(len(ids)) if b != a and not (m <= b < a)]  # pairs once
        if wanted is not None and ids[a] not in wanted:
            others = [b for b in others if ids[b] in wanted]
        if not others:
            continue
        dist, k = _track_against_split(
            pred,
            np.array([b for b in others if b < m], dtype=np.int64),
            np.array([b - m for b in others if b >= m], dtype=np.int64),
            np.ascontiguousarray(pred.route_points[:, j]),
        )
        mins.append(dist)
        whens.append(t[k])
        rows += [_key(ids[a], ids[b]) for b in others]
    if not rows:
        return PairMinima(np.zeros((0, 2), dtype=np.int64), np.zeros(0), np.zeros(0))
    return PairMinima(np.array(rows, dtype=np.int64), np.concatenate(mins), np.concatenate(whens))


@jit
def _track_against_lane(
    upstream: FloatArray,
    cols: IntArray,
    q_x: float,
    y_m: float,
    route: FloatArray,
    rcols: IntArray,
    track: FloatArray,
) -> tuple[FloatArray, IntArray]:
    """Closest approach of a (T, 2) track to main-lane vehicles given by their distances
    upstream of Q (columns ``cols`` of ``upstream``, on the line y = ``y_m``: their
    points are never built) and then to route vehicles (columns ``rcols`` of the
    (T, k, 2) ``route``), and when."""
    nm, nr = cols.size, rcols.size
    mins = np.full(nm + nr, np.inf)
    when = np.zeros(nm + nr, dtype=np.int64)
    for k in range(track.shape[0]):
        xa, ya = track[k, 0], track[k, 1]
        dy = y_m - ya
        for b in range(nm):
            dx = q_x - upstream[k, cols[b]] - xa
            dist = math.sqrt(dx * dx + dy * dy)
            if dist < mins[b]:
                mins[b] = dist
                when[b] = k
        for b in range(nr):
            dx, dyr = route[k, rcols[b], 0] - xa, route[k, rcols[b], 1] - ya
            dist = math.sqrt(dx * dx + dyr * dyr)
            if dist < mins[nm + b]:
                mins[nm + b] = dist
                when[nm + b] = k
    return mins, when


def _track_against_split(
    pred: Prediction, main_cols: IntArray, route_cols: IntArray, track: FloatArray
) -> tuple[FloatArray, IntArray]:
    """A track against main-lane columns then route columns of ``pred`` (in that
    order)."""
    return _track_against_lane(
        pred.upstream_m,
        main_cols,
        pred.q_x_m,
        pred.main_y_m,
        pred.route_points,
        route_cols,
        track,
    )


def leaver_pairs(
    corridor: Corridor, pred: Prediction, t_s: float, leaver: Leaver
) -> tuple[PairMinima, FloatArray]:
    """The pairs of one more leaver with every vehicle of ``pred``, for a plan where it
    changes nothing else (no room-making runs while it is on the main lane, so no
    vehicle reacts to it); and its distance to each at the start."""
    tau = pred.t_rel_s + (t_s - leaver.start_t_s)
    track = np.ascontiguousarray(corridor.outgoing_route().points(leaver.s_at(tau)))
    m = pred.n_main
    dist, k = _track_against_split(
        pred,
        np.arange(m, dtype=np.int64),
        np.arange(len(pred.ids) - m, dtype=np.int64),
        track,
    )
    start = np.hypot(*(pred.points_at(0) - track[0]).T)
    pairs = np.array([_key(leaver.id, b) for b in pred.ids], dtype=np.int64).reshape(-1, 2)
    return PairMinima(pairs, dist, pred.t_rel_s[k]), start


def merged(*parts: PairMinima) -> PairMinima:
    return PairMinima(
        np.concatenate([p.pairs for p in parts]).reshape(-1, 2),
        np.concatenate([p.min_m for p in parts]),
        np.concatenate([p.t_rel_s for p in parts]),
    )


@dataclass(frozen=True)
class Violation:
    pair: tuple[int, int]
    m: float
    t_rel_s: float
    floor_m: float


def check(
    new: PairMinima, floors: dict[tuple[int, int], float], required_m: float
) -> Violation | None:
    """The worst pair of ``new`` under its floor: ``required_m`` (d_s + buffer), or the
    pair's minimum in the current plan when that is lower (it is not made worse)."""
    worst: Violation | None = None
    # A pair's floor is at most ``required_m``: only the pairs under it can be under
    # their floor (the rest are not looked at one by one).
    under = np.flatnonzero(new.min_m < required_m - TOLERANCE_M)
    for i in under.tolist():
        a, b = new.pairs[i]
        m, t = new.min_m[i], new.t_rel_s[i]
        key = (int(a), int(b))
        floor = min(required_m, floors.get(key, required_m)) - TOLERANCE_M
        if m < floor and (worst is None or m - floor < worst.m - worst.floor_m):
            worst = Violation(key, float(m), float(t), floor + TOLERANCE_M)
    return worst
