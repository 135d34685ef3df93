"""Fleet dynamics: the paper's unicycle for N vehicles as arrays (no I/O).

    east' = V cos(theta), north' = V sin(theta), a = V theta'

theta is the course as a mathematical angle in the local east/north plane (0 = east,
counter-clockwise, radians); compass headings appear only at the MAVLink edge.

An autopilot inner loop turns speed and course setpoints into V' and a within each
vehicle's limits: the speed slews towards its setpoint at the acceleration limit (or a
commanded lower rate), and the course turns towards its setpoint with the turn rate
error / tau, clipped to the lateral-acceleration limit, so a large course change is
flown at exactly that limit (a circle of radius V^2 / a). Within a step V changes
linearly and the turn rate is constant, and the position is integrated exactly for
that motion when V is constant (arc of a circle), with a midpoint rule otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from units import G_M_S2

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
TWO_PI = 2.0 * np.pi


def wrap_pi(a: FloatArray) -> FloatArray:
    out: FloatArray = (a + np.pi) % TWO_PI - np.pi
    return out


@dataclass
class FleetState:
    """Struct of arrays, one entry per vehicle."""

    east_m: FloatArray
    north_m: FloatArray
    up_m: FloatArray
    speed_m_s: FloatArray
    course_rad: FloatArray
    lat_accel_m_s2: FloatArray
    """Last step's lateral acceleration, positive turning left (counter-clockwise)."""

    @classmethod
    def create(
        cls,
        east_m: FloatArray,
        north_m: FloatArray,
        up_m: FloatArray,
        speed_m_s: FloatArray,
        course_rad: FloatArray,
    ) -> FleetState:
        n = len(east_m)
        e, no, u, v, c = (
            np.asarray(a, dtype=np.float64).copy()
            for a in (east_m, north_m, up_m, speed_m_s, course_rad)
        )
        if any(a.shape != (n,) for a in (e, no, u, v, c)):
            raise ValueError("every state array must have one entry per vehicle")
        return cls(
            east_m=e, north_m=no, up_m=u, speed_m_s=v, course_rad=c, lat_accel_m_s2=np.zeros(n)
        )

    @property
    def count(self) -> int:
        return int(self.east_m.size)


@dataclass
class Limits:
    speed_min_m_s: FloatArray
    speed_max_m_s: FloatArray
    accel_max_m_s2: FloatArray
    lat_accel_max_m_s2: FloatArray

    @classmethod
    def uniform(
        cls, n: int, speed_min: float, speed_max: float, accel_max: float, lat_accel_max: float
    ) -> Limits:
        if not 0 < speed_min < speed_max:
            raise ValueError(f"need 0 < speed_min < speed_max, got {speed_min}, {speed_max}")
        if accel_max <= 0 or lat_accel_max <= 0:
            raise ValueError("acceleration limits must be positive")
        return cls(
            np.full(n, speed_min),
            np.full(n, speed_max),
            np.full(n, accel_max),
            np.full(n, lat_accel_max),
        )


@dataclass
class Setpoints:
    """What the autopilot flies to, per vehicle."""

    speed_m_s: FloatArray
    speed_accel_m_s2: FloatArray
    """Slew rate for the speed setpoint; 0 or above the limit means the limit."""
    course_rad: FloatArray
    lat_accel_limit_m_s2: FloatArray
    """0 or above the vehicle's limit means its limit."""
    turn_rate_rad_s: FloatArray
    """Feed-forward turn rate added to the course loop (circling); 0 for a course hold."""

    @classmethod
    def holding(cls, state: FleetState) -> Setpoints:
        n = state.count
        return cls(
            speed_m_s=state.speed_m_s.copy(),
            speed_accel_m_s2=np.zeros(n),
            course_rad=state.course_rad.copy(),
            lat_accel_limit_m_s2=np.zeros(n),
            turn_rate_rad_s=np.zeros(n),
        )


def step(
    state: FleetState,
    sp: Setpoints,
    limits: Limits,
    dt_s: float,
    course_tau_s: float | FloatArray = 1.0,
) -> None:
    """Advance every vehicle by ``dt_s`` in place."""
    v0 = state.speed_m_s
    target = np.clip(sp.speed_m_s, limits.speed_min_m_s, limits.speed_max_m_s)
    rate = np.where(
        (sp.speed_accel_m_s2 > 0) & (sp.speed_accel_m_s2 < limits.accel_max_m_s2),
        sp.speed_accel_m_s2,
        limits.accel_max_m_s2,
    )
    v1 = v0 + np.clip(target - v0, -rate * dt_s, rate * dt_s)
    v_mid = 0.5 * (v0 + v1)

    a_lim = np.where(
        (sp.lat_accel_limit_m_s2 > 0) & (sp.lat_accel_limit_m_s2 < limits.lat_accel_max_m_s2),
        sp.lat_accel_limit_m_s2,
        limits.lat_accel_max_m_s2,
    )
    w_max = a_lim / np.maximum(v_mid, 1e-3)
    err = wrap_pi(sp.course_rad - state.course_rad)
    # Proportional turn plus feed-forward, at most the limit; a pure course hold never
    # turns past its setpoint within a step.
    ff = sp.turn_rate_rad_s
    w = np.clip(ff + err / course_tau_s, -w_max, w_max)
    w = np.where((ff == 0.0) & (np.abs(w * dt_s) > np.abs(err)), err / dt_s, w)

    th0 = state.course_rad
    dth = w * dt_s
    small = np.abs(dth) < 1e-9
    safe = np.where(small, 1.0, dth)
    # Exact arc for a constant turn rate; chord factor sin(d/2)/(d/2) along the mid course.
    factor = np.where(small, 1.0, np.sin(safe / 2.0) / (safe / 2.0))
    dist = v_mid * dt_s * factor
    mid = th0 + dth / 2.0
    state.east_m += dist * np.cos(mid)
    state.north_m += dist * np.sin(mid)
    state.course_rad = wrap_pi(th0 + dth)
    state.speed_m_s = v1
    state.lat_accel_m_s2 = v_mid * w


def bank_angle_rad(lat_accel_m_s2: FloatArray) -> FloatArray:
    """Coordinated-turn bank for a lateral acceleration, positive for a right turn."""
    out: FloatArray = np.arctan(-lat_accel_m_s2 / G_M_S2)
    return out


def circle_course(
    state: FleetState,
    center_east_m: FloatArray,
    center_north_m: FloatArray,
    radius_m: FloatArray,
    clockwise: BoolArray,
    gain: float = 2.0,
) -> FloatArray:
    """Course that converges onto circles about the given centres (a vector field):
    the tangent direction, turned towards the circle by atan(gain * (r - R) / R)."""
    de = state.east_m - center_east_m
    dn = state.north_m - center_north_m
    r = np.hypot(de, dn)
    polar = np.arctan2(dn, de)
    sign = np.where(clockwise, -1.0, 1.0)
    tangent = polar + sign * np.pi / 2.0
    correction = np.arctan(gain * (r - radius_m) / np.maximum(radius_m, 1.0))
    out: FloatArray = wrap_pi(tangent + sign * correction)
    return out
