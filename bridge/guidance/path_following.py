"""Path following with course setpoints and a lateral-acceleration limit (pure).

The autopilot (ArduPlane's GUIDED_CHANGE_HEADING, or the simulator's) turns towards a
commanded course with its lateral acceleration capped at the command's limit p3. So:

- On a line: course = line course - atan(e / L), with e the cross-track error (left
  positive) and a look-ahead L proportional to speed; a moderate limit.
- On an arc: a course well into the turn (60 degrees ahead of the tangent, to the
  arc's end), with the limit set to the arc's feed-forward V^2/R
  corrected by the radial error and rate, so the autopilot turns at exactly the
  acceleration that flies the arc.
- On both, integral action on the cross-track error (its integral kept by the caller,
  per vehicle and segment): what an autopilot's bias or a sideslipping airframe leaves
  in steady state is trimmed out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

from bridge.corridor.geometry import Arc, Line, Segment
from units import G_M_S2, wrap_pi


@dataclass(frozen=True)
class FollowerGains:
    lookahead_s: float = 3.0
    """Line look-ahead as time at the current speed."""
    min_lookahead_m: float = 30.0
    line_accel_m_s2: float = 4.0
    """Lateral-acceleration limit sent on lines."""
    arc_lead_rad: float = math.radians(60.0)
    arc_approach_m: float = 30.0
    """Further than this off an arc: the approach vector field, not the arc law."""
    arc_approach_lookahead_s: float = 3.0
    """The approach field's look-ahead, as time at the current speed (short: an
    autopilot with a slow course loop circles outside a field that is too gentle)."""
    arc_lead_per_m: float = math.radians(4.0)
    """Lead added per metre outside an arc (taken off inside), at most 30 deg."""
    radial_k1_s2: float = 0.04
    radial_k2_s: float = 0.4
    radial_ki_s3: float = 0.002
    """Integral action on an arc: lateral acceleration per metre-second of the
    integrated radial error (well under the k1 k2 stability bound, 0.016, at an achieved
    lateral-acceleration ratio of 0.6: it trims what the ratio's identification leaves)."""
    radial_int_max_m_s2: float = 1.0
    """The most the arc's integral adds or takes off its lateral acceleration."""
    line_ki_1_s: float = 0.05
    """Integral action on a line: cross-track metres added per metre-second of the
    integrated error (the line law's own rate is 1 / ``lookahead_s``)."""
    line_int_max_m: float = 10.0
    """The most the line's integral adds to its cross-track error."""
    accel_max_m_s2: float = G_M_S2 * math.tan(math.radians(45.0))

    @cached_property
    def cross_int_cap_m_s(self) -> float:
        """The furthest the integrated cross-track error (m s) goes: no further than
        either law can use (anti-windup); 0 with both integral gains off. Worked out
        once per set of gains (it is read every frame for every vehicle)."""
        return max(
            self.radial_int_max_m_s2 / self.radial_ki_s3 if self.radial_ki_s3 > 0.0 else 0.0,
            self.line_int_max_m / self.line_ki_1_s if self.line_ki_1_s > 0.0 else 0.0,
        )


@dataclass(slots=True)
class CourseCommand:
    course_rad: float
    """Corridor course (0 = +x, counter-clockwise)."""
    lat_accel_m_s2: float
    cross_track_m: float
    along_m: float


_LEAD_SPAN = math.radians(30.0)

MAX_ARC_LEAD_RAD = FollowerGains().arc_lead_rad + _LEAD_SPAN
"""The largest course lead the arc law asks for (outside the circle): an autopilot whose
turn rate is its course error over a time constant turns no faster than this over it,
which bounds the arcs it can hold (``bridge.scenario``'s airframe check)."""


def follow(
    seg: Segment,
    x_m: float,
    y_m: float,
    course_rad: float,
    speed_m_s: float,
    gains: FollowerGains = FollowerGains(),
    ff_speed_m_s: float | None = None,
    cross_int_m_s: float = 0.0,
) -> CourseCommand:
    """``ff_speed_m_s``: the speed an arc's feed-forward V^2/R is computed with (the
    speed the vehicle will have over the command's frame, when it is accelerating);
    the measured speed when None. ``cross_int_m_s``: the integral over time of the
    cross-track error on this segment (the caller keeps it), for integral action."""
    if isinstance(seg, Arc):
        return follow_arc(seg, x_m, y_m, course_rad, speed_m_s, gains, ff_speed_m_s, cross_int_m_s)
    if isinstance(seg, Line):
        return follow_line(seg, x_m, y_m, speed_m_s, gains, cross_int_m_s)
    raise TypeError(f"cannot follow {type(seg).__name__}")


def follow_line(
    seg: Line,
    x_m: float,
    y_m: float,
    speed_m_s: float,
    gains: FollowerGains = FollowerGains(),
    cross_int_m_s: float = 0.0,
) -> CourseCommand:
    proj = seg.project(x_m, y_m)
    look = max(gains.min_lookahead_m, gains.lookahead_s * speed_m_s)
    trim = min(max(gains.line_ki_1_s * cross_int_m_s, -gains.line_int_max_m), gains.line_int_max_m)
    course = wrap_pi(seg.course - math.atan2(proj.cross_m + trim, look))
    return CourseCommand(course, gains.line_accel_m_s2, proj.cross_m, proj.along_m)


def follow_arc(
    seg: Arc,
    x_m: float,
    y_m: float,
    course_rad: float,
    speed_m_s: float,
    gains: FollowerGains = FollowerGains(),
    ff_speed_m_s: float | None = None,
    cross_int_m_s: float = 0.0,
) -> CourseCommand:
    proj = seg.project(x_m, y_m)
    s = proj.along_m
    d = seg.direction
    tangent = seg.course_rad(min(max(s, 0.0), seg.length_m))
    # The lead holds to the arc's end (past its exit course): the autopilot's turn rate
    # falls with its course error, so a lead cut to the angle left would fly the end of
    # a tight, fast arc wide; the limit p3 keeps the turn at the arc's own rate, and the
    # next segment's law takes over at the exit.
    r = math.hypot(x_m - seg.center[0], y_m - seg.center[1])
    outward = r - seg.radius
    # The speed towards the circle (positive when closing on it, from either side).
    closing = (
        -math.copysign(1.0, outward)
        * speed_m_s
        * math.cos(course_rad - math.atan2(y_m - seg.center[1], x_m - seg.center[0]))
    )
    if abs(outward) > gains.arc_approach_m and closing > 0.25 * speed_m_s:
        # Far off the circle and closing on it (a vehicle joining it): a vector field
        # onto it, the course turning towards the tangent as the error shrinks, so that
        # it arrives along the circle rather than across it (a lead held from far away
        # carries a vehicle tens of metres inside before it has turned). Not closing,
        # the arc law turns it in (a field alone can hold an autopilot with a slow
        # course loop on a wider circle).
        look = max(gains.min_lookahead_m, gains.arc_approach_lookahead_s * speed_m_s)
        course = wrap_pi(tangent + d * math.atan2(outward, look))
        if d * wrap_pi(course - course_rad) < -0.5 * math.pi:
            course = wrap_pi(course_rad + d * 0.5 * math.pi)  # the arc's way round
        return CourseCommand(course, gains.line_accel_m_s2 * 2.0, proj.cross_m, s)
    # Outside the arc, a longer lead: an autopilot whose course loop does not saturate
    # at the lead (its turn rate proportional to the course error, as ArduPlane's
    # heading controller) turns harder the larger the error.
    lead = gains.arc_lead_rad + min(max(gains.arc_lead_per_m * outward, -_LEAD_SPAN), _LEAD_SPAN)
    course = wrap_pi(tangent + d * lead)
    turn = wrap_pi(course - course_rad)
    if d * turn < -0.5 * math.pi:
        # Flying the arc the wrong way round: the autopilot turns the short way, which
        # would hold it on the circle backwards. Ask for a right angle towards the arc's
        # own turning direction until it faces the right way.
        course = wrap_pi(course_rad + d * 0.5 * math.pi)
    delta = wrap_pi(course_rad - tangent)
    radial_rate = -d * speed_m_s * math.sin(delta)
    v_ff = speed_m_s if ff_speed_m_s is None else ff_speed_m_s
    v2r = v_ff * v_ff / seg.radius
    # The integral of the outward error (cross-track error is d (R - r)).
    trim = -d * gains.radial_ki_s3 * cross_int_m_s
    trim = min(max(trim, -gains.radial_int_max_m_s2), gains.radial_int_max_m_s2)
    a = v2r + gains.radial_k1_s2 * outward + gains.radial_k2_s * radial_rate + trim
    a = min(max(a, 0.3 * v2r), gains.accel_max_m_s2)
    return CourseCommand(course, a, proj.cross_m, s)


def slot_keeping_speed(
    along_error_m: float,
    slot_speed_m_s: float,
    v_min: float,
    v_max: float,
    gain_1_s: float = 0.15,
    brake_m_s2: float = math.inf,
) -> float:
    """Loiter speed that closes the along-track error to the slot (ahead: slow down):
    ``gain_1_s`` times the error, but never faster than the vehicle can shed braking at
    ``brake_m_s2`` by the time it is there (a vehicle slow to change speed would
    overshoot its slot and swing about it)."""
    rel = gain_1_s * abs(along_error_m)
    if brake_m_s2 < math.inf:
        rel = min(rel, math.sqrt(2.0 * brake_m_s2 * abs(along_error_m)))
    return min(max(slot_speed_m_s - math.copysign(rel, along_error_m), v_min), v_max)
