"""The path follower in closed loop with a small airframe model (course loop with a
time constant, turn rate capped by p3 times the lateral-acceleration ratio it achieves,
first-order roll): joining the loiter circle from far outside and from its centre, it
arrives along the circle, not across it, and then holds it."""

from __future__ import annotations

import math

import pytest

from bridge.corridor.geometry import Arc
from bridge.guidance.path_following import FollowerGains, follow

R = 100.0
V = 25.0


def _fly(
    x: float,
    y: float,
    course: float,
    *,
    ratio: float,
    tau_s: float,
    seconds: float = 120.0,
    believed_ratio: float | None = None,
    integral: bool = True,
) -> list[float]:
    """Outward errors (m) every 0.1 s, the follower commanding every 0.1 s and the p3
    it asks for divided by the ratio it believes (the known one unless
    ``believed_ratio``), integrating the cross-track error within 10 m of the circle
    (as the fleet guidance does) unless not ``integral``."""
    circle = Arc("loiter", (0.0, 0.0), R, 0.0, 2.0 * math.pi)
    gains = FollowerGains(accel_max_m_s2=9.80665 * math.tan(math.radians(63.0)))
    believed = ratio if believed_ratio is None else believed_ratio
    dt, lat, cross_int = 0.02, 0.0, 0.0
    out = []
    for k in range(int(seconds / dt)):
        if k % 5 == 0:
            cmd = follow(circle, x, y, course, V, gains, cross_int_m_s=cross_int)
            if integral and abs(cmd.cross_track_m) < 10.0:
                cross_int += cmd.cross_track_m * 0.1
            p3 = min(cmd.lat_accel_m_s2 / believed, gains.accel_max_m_s2)
            out.append(math.hypot(x, y) - R)
        err = math.remainder(cmd.course_rad - course, 2.0 * math.pi)
        w = max(min(err / tau_s, p3 / V), -p3 / V) * ratio
        lat += (V * w - lat) * dt / (0.3 + dt)
        course += lat / V * dt
        x += V * math.cos(course) * dt
        y += V * math.sin(course) * dt
    return out


@pytest.mark.parametrize("ratio", [0.6, 0.73, 1.0])
@pytest.mark.parametrize("start", ["far", "centre"])
def test_a_join_arrives_along_the_circle_and_holds_it(ratio: float, start: str) -> None:
    x, y, course = (0.0, -700.0, 0.0) if start == "far" else (0.0, 0.0, math.pi / 2)
    out = _fly(x, y, course, ratio=ratio, tau_s=2.0)
    arrived = next(k for k, e in enumerate(out) if abs(e) < 3.0)
    # Never deep inside the circle (other UAVs fly it) on the way in.
    assert min(out[arrived:]) > -8.0, min(out[arrived:])
    # Then on it: under 3 m across from 20 s after arriving.
    steady = out[arrived + 200 :]
    assert steady and max(abs(e) for e in steady) < 3.0, max(abs(e) for e in steady)


@pytest.mark.parametrize(("ratio", "believed"), [(0.9, 1.0), (0.73, 0.8), (0.65, 0.6)])
def test_integral_action_trims_what_the_ratio_identification_misses(
    ratio: float, believed: float
) -> None:
    """An airframe that turns with 10 % less (or more) than the guidance believes: the
    proportional laws alone leave it metres off the circle for good; with the integral
    the error is trimmed out."""
    x, y, course = 0.0, -700.0, 0.0
    kept = _fly(x, y, course, ratio=ratio, tau_s=2.0, seconds=240.0, believed_ratio=believed)
    bare = _fly(
        x,
        y,
        course,
        ratio=ratio,
        tau_s=2.0,
        seconds=240.0,
        believed_ratio=believed,
        integral=False,
    )
    last_minute = slice(-600, None)
    assert max(abs(e) for e in bare[last_minute]) > 2.0
    assert max(abs(e) for e in kept[last_minute]) < 0.5
