from __future__ import annotations

import math

import numpy as np
import pytest

from sim.dynamics import FleetState, Limits, Setpoints, step, wrap_pi


def fleet(n: int = 1, speed: float = 25.0, course: float = 0.0) -> FleetState:
    z = np.zeros(n)
    return FleetState.create(z, z.copy(), z.copy(), np.full(n, speed), np.full(n, course))


def limits(n: int = 1, accel: float = 3.0, lat: float = 9.8) -> Limits:
    return Limits.uniform(n, 15.0, 35.0, accel, lat)


def test_turn_at_the_lateral_acceleration_limit_flies_radius_v2_over_a() -> None:
    st = fleet(speed=25.0)
    sp = Setpoints.holding(st)
    sp.course_rad[:] = 3.0  # nearly a half turn to the left: turn at the limit
    sp.lat_accel_limit_m_s2[:] = 25.0**2 / 80.0  # a = V^2 / R for R = 80 m
    lim = limits()
    pts = []
    for _ in range(100):
        step(st, sp, lim, 0.02)
        pts.append((st.east_m[0], st.north_m[0]))
    # Every point lies on the circle of radius 80 m about (0, 80).
    for x, y in pts:
        assert math.hypot(x, y - 80.0) == pytest.approx(80.0, abs=1e-6)
    assert st.lat_accel_m_s2[0] == pytest.approx(25.0**2 / 80.0)


def test_a_full_circle_closes() -> None:
    st = fleet(speed=20.0)
    sp = Setpoints.holding(st)
    sp.turn_rate_rad_s[:] = 20.0 / 80.0  # feed-forward turn rate for an 80 m circle
    sp.course_rad[:] = 0.0
    lim = limits(lat=20.0)
    lap_s = 2 * math.pi * 80.0 / 20.0
    # Turn rate error keeps the loop from closing unless course follows: circle open-loop.
    sp_course = sp.course_rad
    t, dt = 0.0, 0.02
    while t < lap_s - 1e-9:
        sp_course[:] = st.course_rad  # no course error: the feed-forward alone turns it
        step(st, sp, lim, dt)
        t += dt
    closure = math.hypot(st.east_m[0], st.north_m[0])
    assert closure < 0.5


def test_speed_slews_at_the_acceleration_limit_and_stops_at_the_setpoint() -> None:
    st = fleet(speed=20.0)
    sp = Setpoints.holding(st)
    sp.speed_m_s[:] = 30.0
    lim = limits(accel=2.0)
    step(st, sp, lim, 1.0)
    assert st.speed_m_s[0] == pytest.approx(22.0)
    for _ in range(10):
        step(st, sp, lim, 1.0)
    assert st.speed_m_s[0] == pytest.approx(30.0)
    sp.speed_accel_m_s2[:] = 0.5  # a gentler commanded rate (43000's p3)
    sp.speed_m_s[:] = 25.0
    step(st, sp, lim, 1.0)
    assert st.speed_m_s[0] == pytest.approx(29.5)


def test_speed_setpoint_is_clipped_to_the_limits() -> None:
    st = fleet(speed=25.0)
    sp = Setpoints.holding(st)
    sp.speed_m_s[:] = 80.0
    lim = limits(accel=100.0)
    step(st, sp, lim, 1.0)
    assert st.speed_m_s[0] == pytest.approx(35.0)
    sp.speed_m_s[:] = 1.0
    step(st, sp, lim, 1.0)
    assert st.speed_m_s[0] == pytest.approx(15.0)


def test_lateral_acceleration_never_exceeds_the_vehicle_limit() -> None:
    st = fleet(speed=30.0)
    sp = Setpoints.holding(st)
    sp.course_rad[:] = 2.0
    sp.lat_accel_limit_m_s2[:] = 100.0  # asks for more than the airframe can
    lim = limits(lat=5.0)
    for _ in range(20):
        step(st, sp, lim, 0.05)
        assert abs(st.lat_accel_m_s2[0]) <= 5.0 + 1e-9


def test_heading_wraps_around_the_short_way() -> None:
    st = fleet(course=math.radians(170.0))
    sp = Setpoints.holding(st)
    sp.course_rad[:] = math.radians(-170.0)  # 20 deg to the left through 180
    lim = limits()
    step(st, sp, lim, 0.02)
    assert st.lat_accel_m_s2[0] > 0  # turned left, not 340 deg to the right
    for _ in range(500):
        step(st, sp, lim, 0.02)
    assert wrap_pi(st.course_rad - math.radians(-170.0))[0] == pytest.approx(0.0, abs=1e-4)
    assert -math.pi <= st.course_rad[0] < math.pi


def test_course_hold_never_overshoots() -> None:
    st = fleet()
    sp = Setpoints.holding(st)
    sp.course_rad[:] = 0.3
    lim = limits()
    prev = 0.0
    for _ in range(400):
        step(st, sp, lim, 0.02)
        assert st.course_rad[0] <= 0.3 + 1e-12
        assert st.course_rad[0] >= prev - 1e-12
        prev = float(st.course_rad[0])


def test_straight_flight_is_exact_and_vectorized() -> None:
    st = fleet(n=3, speed=25.0, course=0.5)
    sp = Setpoints.holding(st)
    step(st, sp, limits(n=3), 2.0)
    assert st.east_m == pytest.approx(np.full(3, 50.0 * math.cos(0.5)))
    assert st.north_m == pytest.approx(np.full(3, 50.0 * math.sin(0.5)))


def test_bad_limits_are_rejected() -> None:
    with pytest.raises(ValueError, match="speed_min < speed_max"):
        Limits.uniform(1, 30.0, 20.0, 1.0, 1.0)
