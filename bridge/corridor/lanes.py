"""The corridor's lanes as a path graph of lines and arcs (SPEC section 1).

Frame: O = (0, 0) is the loiter centre; the main lane is y = y_M flown in +x; the
loiter circle turns counter-clockwise; the outgoing branch leaves it at D = (R_L, 0),
runs straight to F, turns clockwise about A onto the main lane at Q. The incoming
branch is its mirror image (E -> C -> I). Along-track position on the main lane is the
corridor x coordinate; on the loiter circle it is the arc length counter-clockwise
from D.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum
from functools import cached_property

import numpy as np

from bridge.corridor.design import CorridorDesign
from bridge.corridor.geometry import TWO_PI, Arc, FloatArray, Line, Projection, Segment

Point = tuple[float, float]


class Lane(StrEnum):
    """The path graph's segments."""

    MAIN = "main"
    IN_LINK = "in_link"
    IN_LANE = "in_lane"
    LOITER = "loiter"
    OUT_LANE = "out_lane"
    OUT_LINK = "out_link"


@dataclass(frozen=True)
class Junction:
    """Leaving segment ``src`` at arc length ``src_m`` onto ``dst`` at ``dst_m``."""

    src: Lane
    src_m: float
    dst: Lane
    dst_m: float


@dataclass(frozen=True)
class Route:
    """A chain of segments flown one after the other.

    Arc length runs from the start of the first segment. Past the end, a route runs on
    along its last segment: a line extends, a full circle wraps around.
    """

    name: str
    segments: tuple[Segment, ...]

    @property
    def offsets_m(self) -> tuple[float, ...]:
        out = [0.0]
        for seg in self.segments[:-1]:
            out.append(out[-1] + seg.length_m)
        return tuple(out)

    @property
    def length_m(self) -> float:
        return sum(seg.length_m for seg in self.segments)

    def locate(self, s_m: float) -> tuple[int, float]:
        """Index of the segment that holds arc length ``s_m`` and the length along it."""
        offsets = self.offsets_m
        for i in range(len(self.segments) - 1, -1, -1):
            if s_m >= offsets[i] or i == 0:
                local = s_m - offsets[i]
                last = self.segments[i]
                if i == len(self.segments) - 1 and isinstance(last, Arc) and last.is_full_circle:
                    local %= last.length_m
                return i, local
        raise AssertionError("unreachable")

    def point(self, s_m: float) -> Point:
        i, local = self.locate(s_m)
        return self.segments[i].point(local)

    def course_rad(self, s_m: float) -> float:
        i, local = self.locate(s_m)
        return self.segments[i].course_rad(local)

    def curvature_1_m(self, s_m: float) -> float:
        i, local = self.locate(s_m)
        return self.segments[i].curvature_1_m(local)

    def points(self, s_m: FloatArray) -> FloatArray:
        """Points at an array of arc lengths, shape ``s_m.shape + (2,)``."""
        s = np.asarray(s_m, dtype=np.float64)
        out = np.empty((*s.shape, 2))
        offsets = self.offsets_m
        n = len(self.segments)
        for i, seg in enumerate(self.segments):
            lo = offsets[i] if i > 0 else -np.inf
            hi = offsets[i + 1] if i + 1 < n else np.inf
            mask = (s >= lo) & (s < hi)
            if not np.any(mask):
                continue
            local = s[mask] - offsets[i]
            if i == n - 1 and isinstance(seg, Arc) and seg.is_full_circle:
                local = np.mod(local, seg.length_m)
            out[mask] = seg.points(local)
        return out


class Corridor:
    """The laid-out corridor of a design: named points, segments, junctions, routes."""

    def __init__(self, design: CorridorDesign) -> None:
        self.design = design
        r_l = design.loiter_radius_m
        d_l = design.loiter_separation_m
        r_t = design.params.transit_link_radius_m
        self.main_lane_y_m = r_l + d_l + r_t
        y_m = self.main_lane_y_m
        self.O: Point = (0.0, 0.0)
        self.D: Point = (r_l, 0.0)
        self.F: Point = (r_l, r_l + d_l)
        self.A: Point = (r_l + r_t, r_l + d_l)
        self.Q: Point = (r_l + r_t, y_m)
        self.E: Point = (-(r_l + r_t), y_m)
        self.C: Point = (-r_l, r_l + d_l)
        self.I: Point = (-r_l, 0.0)
        self.in_link_center: Point = (-(r_l + r_t), r_l + d_l)
        half_pi = math.pi / 2.0

        main = Line(Lane.MAIN.value, (0.0, y_m), 0.0, math.inf)
        in_link = Arc(Lane.IN_LINK.value, self.in_link_center, r_t, half_pi, -half_pi)
        in_lane = Line(Lane.IN_LANE.value, self.C, -half_pi, r_l + d_l)
        loiter = Arc(Lane.LOITER.value, self.O, r_l, 0.0, TWO_PI)
        out_lane = Line(Lane.OUT_LANE.value, self.D, half_pi, r_l + d_l)
        out_link = Arc(Lane.OUT_LINK.value, self.A, r_t, math.pi, -half_pi)
        self.segments: dict[Lane, Segment] = {
            Lane.MAIN: main,
            Lane.IN_LINK: in_link,
            Lane.IN_LANE: in_lane,
            Lane.LOITER: loiter,
            Lane.OUT_LANE: out_lane,
            Lane.OUT_LINK: out_link,
        }
        self.junctions: tuple[Junction, ...] = (
            Junction(Lane.MAIN, self.E[0], Lane.IN_LINK, 0.0),
            Junction(Lane.IN_LINK, in_link.length_m, Lane.IN_LANE, 0.0),
            Junction(Lane.IN_LANE, in_lane.length_m, Lane.LOITER, math.pi * r_l),
            Junction(Lane.LOITER, 0.0, Lane.OUT_LANE, 0.0),
            Junction(Lane.OUT_LANE, out_lane.length_m, Lane.OUT_LINK, 0.0),
            Junction(Lane.OUT_LINK, out_link.length_m, Lane.MAIN, self.Q[0]),
        )
        self.main_after_q = Line("main_after_q", self.Q, 0.0, math.inf)
        self.loiter_from_i = Arc("loiter_from_i", self.O, r_l, math.pi, TWO_PI)

    # -- lengths (fixed with the layout; read every frame) -----------------------
    @cached_property
    def outgoing_lane_m(self) -> float:
        """D -> F."""
        return self.segments[Lane.OUT_LANE].length_m

    @cached_property
    def outgoing_link_m(self) -> float:
        """F -> Q."""
        return self.segments[Lane.OUT_LINK].length_m

    @cached_property
    def outgoing_path_m(self) -> float:
        """D -> Q: L = R_L + d_L + pi R_T / 2."""
        return self.outgoing_lane_m + self.outgoing_link_m

    # -- routes ----------------------------------------------------------------
    def main_route(self) -> Route:
        """The main lane; arc length is corridor x."""
        return Route("main", (self.segments[Lane.MAIN],))

    def loiter_route(self) -> Route:
        """The loiter circle from D, counter-clockwise, wrapping around."""
        return Route("loiter", (self.segments[Lane.LOITER],))

    def outgoing_route(self) -> Route:
        """D -> F -> Q, then on along the main lane."""
        return Route(
            "outgoing",
            (self.segments[Lane.OUT_LANE], self.segments[Lane.OUT_LINK], self.main_after_q),
        )

    def incoming_route(self) -> Route:
        """E -> C -> I, then round the loiter circle."""
        return Route(
            "incoming",
            (self.segments[Lane.IN_LINK], self.segments[Lane.IN_LANE], self.loiter_from_i),
        )

    def diversion_route(self, x_m: float) -> Route:
        """From main-lane point ``x_m`` (upstream of E) along the main lane to E, then
        E -> C -> I and round the loiter circle: a diverted vehicle's route."""
        ex = self.E[0]
        if x_m > ex:
            raise ValueError(f"x = {x_m:.1f} m is past E (x = {ex:.1f} m)")
        to_e = Line("main_to_e", (x_m, self.main_lane_y_m), 0.0, ex - x_m)
        return Route(
            "diversion",
            (to_e, self.segments[Lane.IN_LINK], self.segments[Lane.IN_LANE], self.loiter_from_i),
        )

    @property
    def incoming_path_m(self) -> float:
        """E -> I: pi R_T / 2 + d_L + R_L (as long as the outgoing path)."""
        return self.segments[Lane.IN_LINK].length_m + self.segments[Lane.IN_LANE].length_m

    # -- main-lane coordinates -------------------------------------------------
    def upstream_of_q_m(self, x_m: float) -> float:
        """Distance upstream of Q of a main-lane point: d = x_Q - x."""
        return self.Q[0] - x_m

    def main_lane_x_m(self, upstream_of_q_m: float) -> float:
        return self.Q[0] - upstream_of_q_m

    # -- projections -----------------------------------------------------------
    def project(self, lane: Lane, x_m: float, y_m: float) -> Projection:
        return self.segments[lane].project(x_m, y_m)

    def nearest_lane(self, x_m: float, y_m: float) -> tuple[Lane, Projection]:
        """The segment whose path is nearest the point (within its extent)."""
        best: tuple[Lane, Projection] | None = None
        best_dist = math.inf
        for lane, seg in self.segments.items():
            proj = seg.project(x_m, y_m)
            s = min(max(proj.along_m, 0.0), seg.length_m)
            px, py = seg.point(s)
            dist = math.hypot(x_m - px, y_m - py)
            if dist < best_dist:
                best, best_dist = (lane, proj), dist
        assert best is not None
        return best
