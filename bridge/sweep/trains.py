"""Main-lane trains at a draw's start, in one dimension: how far a leader may slow, and
how fast its follower may then start (``bridge.sweep.families``).

The families' closed-form rule (``_recoverable_closing``) takes each leader to slow no
further than V_m. A leader that starts at V_m close behind a slower UAV does: the
spacing guard slows it below V_m until the UAV ahead has sped up, and the pair behind
it closes all that while (edge spec seed 20261222, draw 92: a UAV 1.9 m/s over V_m,
0.54 m over d_s, behind one the guard took 0.84 m/s under V_m: 0.54 m under d_s at
0.74 s, when the closed form allowed it 0.25 m).

So each UAV's speed over the first seconds is worked out front to back on a grid:
``plain_speeds`` (told V_m after the reaction time, it changes speed at the rate ``a``),
or ``guarded_speeds`` (the same, capped by a law like the guard's on the gap to its
leader's speeds), and a follower behind a leader that slows under its plain speeds
starts no faster than ``fastest_start`` allows: the fastest start from which braking at
``a`` to its leader's speed, then following it, keeps the pair within the margin of d_s.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from bridge.guidance.fleet import GUARD_DECEL_SHARE, GUARD_FLOOR_M, GUARD_GAIN_1_S

DT_S = 0.02
"""The grid's step."""
HORIZON_S = 10.0
"""The grid's length: longer than any start's speed changes take."""
T_S = np.arange(0.0, HORIZON_S + DT_S / 2, DT_S)


def plain_speeds(start_m_s: float, v_m: float, reaction_s: float, a: float) -> np.ndarray:
    """A UAV's speeds on the grid: ``start_m_s`` until ``reaction_s``, then toward V_m
    at ``a``."""
    ramp = np.clip(T_S - reaction_s, 0.0, None) * a
    if start_m_s > v_m:
        out: np.ndarray = np.maximum(start_m_s - ramp, v_m)
    else:
        out = np.minimum(start_m_s + ramp, v_m)
    return out


def gaps(gap_m: float, lead: np.ndarray, follow: np.ndarray) -> np.ndarray:
    """The gap on the grid, from ``gap_m`` at t = 0, the two flying those speeds
    (trapezoids)."""
    closing = follow - lead
    lost = np.concatenate(([0.0], np.cumsum(0.5 * (closing[1:] + closing[:-1]) * DT_S)))
    return gap_m - lost


def guarded_speeds(
    start_m_s: float,
    plain: np.ndarray,
    lead: np.ndarray,
    gap_m: float,
    d_s: float,
    v_m: float,
    reaction_s: float,
    a: float,
) -> np.ndarray:
    """A follower's speeds on the grid behind a leader flying ``lead``, ``gap_m`` apart
    at t = 0 (``plain``: its ``plain_speeds`` from ``start_m_s``, which the caller has
    too): told V_m after ``reaction_s``, capped as the spacing guard caps it (the
    speed from which braking at its share of ``a`` stops the closing at the floor,
    d_s + ``GUARD_FLOOR_M``, above its leader's present speed; under the floor, its
    leader's speed less ``GUARD_GAIN_1_S`` per metre), changing speed at ``a``."""
    floor = d_s + GUARD_FLOOR_M
    decel = GUARD_DECEL_SHARE * a
    room = np.maximum(gaps(gap_m, lead, plain) - floor, 0.0)
    if (np.minimum(lead, v_m) + np.sqrt(2.0 * decel * room) >= v_m).all():
        return plain  # the law asks V_m all along, as the plain speeds do

    def law(lead_m_s: float, gap: float) -> float:
        ref = min(lead_m_s, v_m)
        if gap >= floor:
            return min(v_m, ref + math.sqrt(2.0 * decel * (gap - floor)))
        return min(v_m, ref - GUARD_GAIN_1_S * (floor - gap))

    return _flown(start_m_s, lead, gap_m, reaction_s, a, law)


def slows_under_plain(speeds: np.ndarray, plain: np.ndarray) -> bool:
    """Whether a UAV's speeds fall under its plain ones anywhere (the guard slowed it)."""
    return bool((speeds < plain - 1e-9).any())


def _best_case(
    start_m_s: float, lead: np.ndarray, v_m: float, reaction_s: float, a: float
) -> np.ndarray:
    """A follower's speeds braking at ``a`` after ``reaction_s`` to its leader's speed
    (at most V_m), then following it: the least a pair can close."""
    return _flown(start_m_s, lead, 0.0, reaction_s, a, lambda u, _gap: min(u, v_m))


def _flown(
    start_m_s: float,
    lead: np.ndarray,
    gap_m: float,
    reaction_s: float,
    a: float,
    law: Callable[[float, float], float],
) -> np.ndarray:
    """A follower's speeds on the grid: ``start_m_s`` until ``reaction_s``, then toward
    ``law(leader's speed, gap)`` at ``a``, the gap worked out as it goes (from
    ``gap_m`` at t = 0, trapezoids)."""
    step = a * DT_S
    out = np.empty_like(lead)
    v, gap = start_m_s, gap_m
    lead_l = lead.tolist()
    for k, t in enumerate(T_S.tolist()):
        out[k] = v
        v_next = v if t < reaction_s - 1e-9 else min(max(law(lead_l[k], gap), v - step), v + step)
        if k + 1 < len(lead_l):
            gap -= 0.5 * ((v - lead_l[k]) + (v_next - lead_l[k + 1])) * DT_S
        v = v_next
    return out


def fastest_start(
    lead: np.ndarray,
    gap_m: float,
    d_s: float,
    v_m: float,
    reaction_s: float,
    a: float,
    margin_m: float,
    most_m_s: float,
    least_m_s: float,
) -> float:
    """The fastest start in [``least_m_s``, ``most_m_s``] (on the 0.001 m/s grid,
    rounded down) from which a follower ``gap_m`` behind a leader flying ``lead`` keeps
    the gap at or over d_s - ``margin_m`` in the best case (``_best_case``);
    ``least_m_s`` if none does."""

    def holds(v: float) -> bool:
        best = _best_case(v, lead, v_m, reaction_s, a)
        return bool(gaps(gap_m, lead, best).min() >= d_s - margin_m)

    if holds(most_m_s):
        return most_m_s
    lo, hi = least_m_s, most_m_s
    if not holds(lo):
        return least_m_s
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if holds(mid):
            lo = mid
        else:
            hi = mid
    return math.floor(lo * 1000.0) / 1000.0
