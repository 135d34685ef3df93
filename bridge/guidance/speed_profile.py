"""Speed profiles that cover a distance in a given time within speed and acceleration
limits (SPEC section 6).

A profile starts at the vehicle's current speed, changes at ``accel_m_s2`` to a cruise
speed, holds it, and (for a blended profile) changes at ``accel_m_s2`` to a final speed
so that it arrives with that speed, exactly at the end, exactly on time. The paper's
constant-speed profile is the one with no final change (final speed = cruise speed).
"""

from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from enum import StrEnum
from functools import cached_property

import numpy as np

from bridge.corridor.geometry import FloatArray


class ProfileKind(StrEnum):
    CONSTANT = "constant"
    """The paper's: one speed V_out over the whole outgoing branch."""
    BLEND = "blend"
    """Cruise, then change to the main-lane speed before the merge."""


@dataclass(frozen=True)
class SpeedProfile:
    """Piecewise-linear speed against time from t = 0 (breakpoints), then constant."""

    kind: ProfileKind
    times_s: tuple[float, ...]
    speeds_m_s: tuple[float, ...]
    cruise_m_s: float

    @property
    def duration_s(self) -> float:
        return self.times_s[-1]

    @property
    def final_m_s(self) -> float:
        return self.speeds_m_s[-1]

    def speed_at(self, t_s: FloatArray) -> FloatArray:
        return np.interp(t_s, self.times_s, self.speeds_m_s)

    @cached_property
    def _cumulative_m(self) -> tuple[float, ...]:
        """The distance at each breakpoint, summed as ``distance_at`` sums it."""
        cum = [0.0]
        t, v = self.times_s, self.speeds_m_s
        for k in range(len(t) - 1):
            cum.append(cum[-1] + (t[k + 1] - t[k]) * (v[k + 1] + v[k]) / 2)
        return tuple(cum)

    def distance_at_s(self, t_s: float) -> float:
        """``distance_at`` for one time, in plain floats (the guidance asks it for every
        leaver every frame, where numpy's call overheads cost ten times the sums): the
        same operations in the same order, so the same bits (a test checks)."""
        times, speeds, cum = self.times_s, self.speeds_m_s, self._cumulative_m
        last = len(times) - 1
        if t_s >= times[last]:
            return cum[last] + speeds[last] * (t_s - times[last])
        idx = bisect_right(times, t_s) - 1
        idx = min(max(idx, 0), last)
        t0, v0 = times[idx], speeds[idx]
        nxt = min(idx + 1, last)
        span = times[nxt] - t0
        slope = (speeds[nxt] - v0) / span if span > 0 else 0.0
        dt = t_s - t0
        return cum[idx] + v0 * dt + 0.5 * slope * dt * dt

    def distance_at(self, t_s: FloatArray) -> FloatArray:
        """Distance covered by ``t_s`` (past the end, at the final speed)."""
        t = np.asarray(t_s, dtype=np.float64)
        times = np.asarray(self.times_s)
        speeds = np.asarray(self.speeds_m_s)
        cum = np.concatenate(([0.0], np.cumsum(np.diff(times) * (speeds[1:] + speeds[:-1]) / 2)))
        idx = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
        t0 = times[idx]
        v0 = speeds[idx]
        nxt = np.minimum(idx + 1, len(times) - 1)
        span = times[nxt] - t0
        slope = np.where(span > 0, (speeds[nxt] - v0) / np.where(span > 0, span, 1.0), 0.0)
        dt = np.where(t < times[-1], t - t0, 0.0)
        inside = cum[idx] + v0 * dt + 0.5 * slope * dt * dt
        after = cum[-1] + speeds[-1] * (t - times[-1])
        out: FloatArray = np.where(t >= times[-1], after, inside)
        return out


def _shape(
    cruise: float, duration: float, v_start: float, v_end: float | None, accel: float
) -> tuple[tuple[float, ...], tuple[float, ...], float] | None:
    """Breakpoints and distance for a cruise speed; None if the changes do not fit."""
    t_a = abs(cruise - v_start) / accel
    final = cruise if v_end is None else v_end
    t_b = abs(final - cruise) / accel
    if t_a + t_b > duration + 1e-9:
        return None
    times = (0.0, t_a, duration - t_b, duration)
    speeds = (v_start, cruise, cruise, final)
    dist = (
        (v_start + cruise) / 2 * t_a + cruise * (duration - t_a - t_b) + (cruise + final) / 2 * t_b
    )
    return times, speeds, dist


def solve_profile(
    distance_m: float,
    duration_s: float,
    *,
    v_start_m_s: float,
    v_end_m_s: float | None,
    accel_m_s2: float,
    v_min_m_s: float,
    v_max_m_s: float,
) -> SpeedProfile | None:
    """The profile that covers ``distance_m`` in exactly ``duration_s``, or None.

    ``v_end_m_s`` None gives the constant profile (cruise to the end); a number gives the
    blended profile arriving at that speed. The cruise speed is found by bisection: the
    distance covered grows with it wherever the changes fit in the time.
    """
    if distance_m <= 0 or duration_s <= 0 or accel_m_s2 <= 0:
        return None
    kind = ProfileKind.CONSTANT if v_end_m_s is None else ProfileKind.BLEND
    lo, hi = v_min_m_s, v_max_m_s
    feasible = [
        c
        for c in np.linspace(lo, hi, 41)
        if _shape(float(c), duration_s, v_start_m_s, v_end_m_s, accel_m_s2) is not None
    ]
    if not feasible:
        return None
    lo, hi = float(min(feasible)), float(max(feasible))

    def dist(c: float) -> float:
        shape = _shape(c, duration_s, v_start_m_s, v_end_m_s, accel_m_s2)
        return math.nan if shape is None else shape[2]

    d_lo, d_hi = dist(lo), dist(hi)
    if not d_lo - 1e-6 <= distance_m <= d_hi + 1e-6:
        return None
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        d_mid = dist(mid)
        if math.isnan(d_mid):
            break
        if d_mid < distance_m:
            lo = mid
        else:
            hi = mid
    cruise = 0.5 * (lo + hi)
    shape = _shape(cruise, duration_s, v_start_m_s, v_end_m_s, accel_m_s2)
    if shape is None:
        return None
    times, speeds, _ = shape
    return SpeedProfile(kind=kind, times_s=times, speeds_m_s=speeds, cruise_m_s=cruise)
