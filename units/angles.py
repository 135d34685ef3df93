"""Compass headings and mathematical courses.

A compass heading is measured from north, clockwise, in degrees, as MAVLink carries it.
A course is measured from the frame's +x axis, counter-clockwise, in radians. With
``bearing_deg`` the compass bearing of the frame's +x axis (90 for east), the two are
``heading = bearing - degrees(course)``.
"""

from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def wrap_pi(angle_rad: float) -> float:
    """An angle in [-pi, pi)."""
    return (angle_rad + math.pi) % TWO_PI - math.pi


def course_to_heading_deg(course_rad: float, bearing_deg: float = 90.0) -> float:
    """Course (rad, counter-clockwise from +x) -> compass heading in [0, 360) degrees."""
    return (bearing_deg - math.degrees(course_rad)) % 360.0


def heading_to_course_rad(heading_deg: float, bearing_deg: float = 90.0) -> float:
    """Compass heading (deg) -> course in [-pi, pi) counter-clockwise from +x."""
    return wrap_pi(math.radians(bearing_deg - heading_deg))


def compass_to_math_rad(heading_deg: float) -> float:
    """Compass heading -> east/north course (0 = east, counter-clockwise), not wrapped."""
    return math.radians(90.0 - heading_deg)


def math_to_compass_deg(course_rad: float) -> float:
    """East/north course -> compass heading in [0, 360)."""
    return course_to_heading_deg(course_rad, 90.0)
