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

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from sim.kernels import unicycle_step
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
    lat_ratio: FloatArray = field(default_factory=lambda: np.zeros(0))
    """Achieved over demanded lateral acceleration (1: a coordinated turn; ArduPlane
    SITL's default plane sideslips to about 0.73)."""
    roll_tau_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    """First-order lag of the lateral acceleration (bank) behind its demand; 0: none."""
    throttle_speed_max_m_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    """The top speed full throttle reaches (0: AIRSPEED_MAX is reached)."""

    def __post_init__(self) -> None:
        n = self.speed_min_m_s.size
        if self.lat_ratio.size != n:
            self.lat_ratio = np.ones(n)
        if self.roll_tau_s.size != n:
            self.roll_tau_s = np.zeros(n)
        if self.throttle_speed_max_m_s.size != n:
            self.throttle_speed_max_m_s = np.zeros(n)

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
    """Advance every vehicle by ``dt_s`` in place (one compiled loop,
    ``sim.kernels.unicycle_step``):

    - the speed slews to its setpoint, clipped to the vehicle's limits, at the setpoint's
      rate if that is positive and below the limit, else at the limit;
    - the turn rate is the feed-forward plus the course error / tau, clipped to the
      lateral-acceleration limit (the setpoint's if positive and below the vehicle's);
      a pure course hold never turns past its setpoint within a step;
    - the position moves along the exact arc for that turn rate at the step's mean
      speed (chord factor sin(d/2) / (d/2) along the mid course).
    """
    n = state.count
    tau = np.ascontiguousarray(np.broadcast_to(np.asarray(course_tau_s, dtype=np.float64), (n,)))
    unicycle_step(
        state.east_m, state.north_m, state.speed_m_s, state.course_rad, state.lat_accel_m_s2,
        sp.speed_m_s, sp.speed_accel_m_s2, sp.course_rad, sp.lat_accel_limit_m_s2,
        sp.turn_rate_rad_s,
        limits.speed_min_m_s, limits.speed_max_m_s, limits.accel_max_m_s2,
        limits.lat_accel_max_m_s2, tau,
        limits.lat_ratio, limits.roll_tau_s, limits.throttle_speed_max_m_s, dt_s,
    )  # fmt: skip


def bank_angle_rad(lat_accel_m_s2: FloatArray) -> FloatArray:
    """Coordinated-turn bank for a lateral acceleration, positive for a right turn."""
    out: FloatArray = np.arctan(-lat_accel_m_s2 / G_M_S2)
    return out
