"""Path segments: straight lines and circular arcs in the corridor frame.

Conventions: course angles are mathematical (0 = +x, counter-clockwise, radians);
curvature is signed, positive for a left (counter-clockwise) turn; cross-track error is
signed, positive when the point lies to the left of the direction of travel.
Every method that takes an arc length accepts a float or a numpy array.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from units import wrap_pi

FloatArray = NDArray[np.float64]
TWO_PI = 2.0 * math.pi


@dataclass(slots=True)
class Projection:
    """Where a point falls on a segment."""

    along_m: float
    """Arc length from the segment start (may lie outside [0, length] for lines)."""
    cross_m: float
    """Signed cross-track error, positive to the left of the direction of travel."""


class Segment(Protocol):
    @property
    def name(self) -> str: ...

    @property
    def length_m(self) -> float: ...

    def point(self, s_m: float) -> tuple[float, float]: ...

    def points(self, s_m: FloatArray) -> FloatArray: ...

    def course_rad(self, s_m: float) -> float: ...

    def curvature_1_m(self, s_m: float) -> float: ...

    def project(self, x_m: float, y_m: float) -> Projection: ...


@dataclass(frozen=True)
class Line:
    """A straight segment from ``start`` along ``course_rad`` for ``length_m``.

    Points, courses and projections extend beyond both ends along the same line.
    """

    name: str
    start: tuple[float, float]
    course: float
    length: float

    @property
    def length_m(self) -> float:
        return self.length

    @property
    def end(self) -> tuple[float, float]:
        return self.point(self.length)

    def point(self, s_m: float) -> tuple[float, float]:
        return (
            self.start[0] + s_m * math.cos(self.course),
            self.start[1] + s_m * math.sin(self.course),
        )

    def points(self, s_m: FloatArray) -> FloatArray:
        s = np.asarray(s_m, dtype=np.float64)
        out = np.empty((*s.shape, 2))
        out[..., 0] = self.start[0] + s * math.cos(self.course)
        out[..., 1] = self.start[1] + s * math.sin(self.course)
        return out

    def course_rad(self, s_m: float) -> float:
        return self.course

    def curvature_1_m(self, s_m: float) -> float:
        return 0.0

    @cached_property
    def _cos_sin(self) -> tuple[float, float]:
        """The course's cosine and sine, worked out once (every vehicle on the line
        is projected on it every frame)."""
        return math.cos(self.course), math.sin(self.course)

    def project(self, x_m: float, y_m: float) -> Projection:
        dx = x_m - self.start[0]
        dy = y_m - self.start[1]
        c, s = self._cos_sin
        return Projection(dx * c + dy * s, -dx * s + dy * c)


@dataclass(frozen=True)
class Arc:
    """A circular arc about ``center`` of ``radius``, starting at polar angle
    ``start_angle`` (from the centre) and sweeping ``sweep`` radians: positive is
    counter-clockwise (a left turn), negative clockwise. A sweep of +-2 pi is a full
    circle, on which arc lengths wrap around.
    """

    name: str
    center: tuple[float, float]
    radius: float
    start_angle: float
    sweep: float

    @property
    def length_m(self) -> float:
        return self.radius * abs(self.sweep)

    @property
    def direction(self) -> float:
        """+1 counter-clockwise, -1 clockwise."""
        return 1.0 if self.sweep > 0 else -1.0

    @property
    def is_full_circle(self) -> bool:
        return abs(abs(self.sweep) - TWO_PI) < 1e-12

    @property
    def start(self) -> tuple[float, float]:
        return self.point(0.0)

    @property
    def end(self) -> tuple[float, float]:
        return self.point(self.length_m)

    def polar_angle(self, s_m: float) -> float:
        return self.start_angle + self.direction * s_m / self.radius

    def point(self, s_m: float) -> tuple[float, float]:
        a = self.polar_angle(s_m)
        return (
            self.center[0] + self.radius * math.cos(a),
            self.center[1] + self.radius * math.sin(a),
        )

    def points(self, s_m: FloatArray) -> FloatArray:
        s = np.asarray(s_m, dtype=np.float64)
        a = self.start_angle + self.direction * s / self.radius
        out = np.empty((*s.shape, 2))
        out[..., 0] = self.center[0] + self.radius * np.cos(a)
        out[..., 1] = self.center[1] + self.radius * np.sin(a)
        return out

    def course_rad(self, s_m: float) -> float:
        return wrap_pi(self.polar_angle(s_m) + self.direction * math.pi / 2.0)

    def curvature_1_m(self, s_m: float) -> float:
        return self.direction / self.radius

    def project(self, x_m: float, y_m: float) -> Projection:
        dx = x_m - self.center[0]
        dy = y_m - self.center[1]
        r = math.hypot(dx, dy)
        beta = math.atan2(dy, dx)
        # Angle travelled from the start, in the direction of travel.
        travelled = (self.direction * (beta - self.start_angle)) % TWO_PI
        if not self.is_full_circle:
            span = abs(self.sweep)
            # Outside the arc: take the nearer end (negative before the start).
            if travelled > span and (travelled - span) > (TWO_PI - travelled):
                travelled -= TWO_PI
        return Projection(
            along_m=travelled * self.radius,
            cross_m=self.direction * (self.radius - r),
        )
