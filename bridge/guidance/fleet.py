"""The fleet-guidance step (pure): every vehicle's estimate and the time in, every
vehicle's setpoint, the decisions and the events out.

It joins external vehicles to their lanes, follows every lane (course setpoints with a
look-ahead on lines and feed-forward on arcs), keeps loiter UAVs in their slots by
speed, takes the reinsertion decision when a requested UAV's slot reaches D, flies the
outgoing branch (re-solving the speed every step from the remaining path and the time
left to the planned merge) and makes room on the main lane (Algorithm 2, every step).
No sockets, no pymavlink, no clock: the station loop calls ``step`` once a frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum
from itertools import chain, repeat
from typing import Any, cast

import numpy as np

from bridge.corridor.design import CorridorDesign
from bridge.corridor.geometry import Arc, Line, Segment
from bridge.corridor.lanes import Corridor, Lane
from bridge.corridor.slots import LoiterSlots
from bridge.guidance.diversion import DivertDecision, plan_diversion
from bridge.guidance.fleet_plan import (
    Diverter,
    Leaver,
    MainVehicle,
    PlanState,
    RunningRoom,
)
from bridge.guidance.insertion import Kind
from bridge.guidance.limits import PLAN_HEADROOM_M_S, command_limits
from bridge.guidance.main_lane import main_pass
from bridge.guidance.making_room import RoomPlan, making_room_speeds
from bridge.guidance.path_following import (
    CourseCommand,
    FollowerGains,
    follow,
    slot_keeping_speed,
)
from bridge.guidance.planner import Decision, PlannerConfig, plan_in_fleet
from bridge.guidance.prediction import RouteVehicle, with_merge_transition
from bridge.guidance.spacing import guard_pass, guard_pass_py
from units import wrap_pi

JOIN_ALONG_TOL_M = 10.0
JOIN_CROSS_TOL_M = 10.0
"""A join ends within these of its slot or of its point in the traffic (for 2 s)."""
IN_SLOT_ALONG_M = 4.0
IN_SLOT_CROSS_M = 2.5
IN_SLOT_SPEED_M_S = 1.5
IN_SLOT_COURSE_DEG = 5.0
IN_SLOT_HOLD_S = 3.0
"""A loiter UAV is in its slot once it has been within these of the slot (along,
across), of the slot speed (its speed low-passed, ``SLOT_SPEED_SMOOTH_S``) and of the
circle's course for ``IN_SLOT_HOLD_S`` on end: inside the loiter bar (5 m along, 3 m
across) with a margin, and no longer closing on the slot or the circle fast. Its slot
keeping is measured (``LoiterTracking``) from then, and an external vehicle is planned
from D only ``EXTERNAL_DECIDE_SETTLE_S`` after it. Measured against
ArduPlane SITL at 3x with the measure and the plan counted from the join (10 m): a
plane that joined 7.4 m behind its slot was still 6.5 m off it 10 s later, when it was
planned from D."""
JOIN_SETTLE_S = 2.0
JOIN_WRAP_HYSTERESIS = 0.05
"""Joining a slot: the half-lap wrap of its error is moved by this share of a lap."""
JOIN_ALIGNED_RAD = math.radians(60.0)
"""A joining vehicle on the circle counts as flying it when its course is within this of
the circle's (counter-clockwise) tangent."""
JOIN_RING_SETTLED_M = 10.0
JOIN_RING_SETTLED_RAD = math.radians(20.0)
"""``slot: auto`` is chosen again once a vehicle flies the holding ring within these."""
JOIN_RING_CLEAR_M = 10.0
"""A joining vehicle that would come onto the loiter circle away from its slot waits on
a holding ring d_s + this outside the circle, at V_s (its angular rate there is lower
than the slots', so its slot comes up from behind), and leaves the ring timed to arrive
at its slot."""
JOIN_RING_LEAD_PER_M = 1.2
"""On its way in from the ring its slot gains on it by about this many metres per metre
of the ring's offset (measured on the simulator's ArduPlane profile): it leaves the
ring when its slot is that far behind it."""
JOIN_SLOT_NEAR_M = 30.0
"""``slot: auto``: the slot is chosen again once, when the vehicle first comes this
close to the loiter circle (its angle round the circle changes on the way in)."""
JOIN_SLOT_SWITCH_S = 3.0
"""... and changed then only for a slot it reaches this much sooner."""
SLOT_BRAKE_SHARE = 0.8
"""Slot keeping closes on the slot no faster than braking at this share of the
vehicle's identified speed-change rate could stop it there."""
SLOT_INT_GAIN = 0.01
"""Slot keeping's integral gain, (m/s) per metre-second of slot error."""
SLOT_INT_BAND_M = 10.0
SLOT_GAIN_1_S = 0.15
"""Slot keeping: (m/s) of speed command per metre of slot error."""
SLOT_GAIN_EXTERNAL_1_S = 0.2
SLOT_DAMPING = 0.4
"""Slot keeping of an external vehicle: (m/s) of speed command taken off per m/s it
gains on its slot, with a stiffer error gain. An autopilot's airspeed loop lags
(ArduPlane SITL: a first-order response, about 3.3 s to 63 %), and the error law alone
would then swing the vehicle past its slot (to 6.7 m after a join at 2.9 m/s over V_s);
with these two the loop is about critically damped for that lag. The damping is full
within ``SLOT_DAMPING_BAND_M`` / 2 of the slot and none beyond the band (where the
vehicle closes on its slot as fast as it may)."""
SLOT_DAMPING_BAND_M = 30.0
SLOT_SPEED_SMOOTH_S = 1.5
"""The damping acts on the vehicle's speed low-passed over this long: on the raw speed,
it fed the autopilot's own speed loop back on itself (a 2 s, 3.5 m/s limit cycle in
ArduPlane SITL at 3x)."""
SLOT_INT_MAX = 2.0
JOIN_AIM_UPSTREAM_M = 150.0
DECIDE_ALONG_TOL_M = 15.0
DECIDE_ACROSS_TOL_M = 5.0
"""A leaver is planned only when it is this close to its slot at D (along the circle
its plan starts where it is; across, the branch would not start on its line)."""
DIVERT_RETRY_S = 2.0
"""A scripted diversion with no clear plan is tried again this much later."""
EXTERNAL_DECIDE_SETTLE_S = 10.0
"""An external vehicle is planned from D only after this long in its slot
(``IN_SLOT_*``): straight after its join its speed is still off the slot's (ArduPlane
SITL, 3x, two planes: a plan 4 s after a join was flown 5 m behind, then caught up
0.4 s early, 47.5 m from a main-lane UAV)."""
PLAN_GAIN_1_S = 0.5
PLAN_CORRECTION_M_S = 2.0
PLAN_CORRECTION_ACCEL_M_S2 = 3.0
"""Plans made for a slower speed change than this (``guidance.accel_m_s2``) correct by
that much less: a leaver that speeds up to catch its plan must shed the extra after its
merge at the same slow rate, and closes on the UAV ahead by far more than the lateness
it made up (ArduPlane airframe, campaign draw 169: 2.9 m caught up on the transit link
at 1.4 m/s over the plan, 38 m from the UAV ahead at d_s 45.5)."""
JOIN_GUARD_HORIZON_S = 12.0
JOIN_GUARD_STEP_S = 0.5
JOIN_GUARD_BUFFER_M = 10.0
JOIN_GUARD_RELEASE_M = 5.0
"""The join guard: a joining vehicle predicted (each vehicle turning to its course
command of the frame, or on its present arc without one, its speed changing toward its
command at its identified rate) to come within d_s + ``BUFFER`` of another vehicle in
the next ``HORIZON`` gives way, by speed and by course (``JOIN_GUARD_COURSES_DEG``),
until its own command is predicted clear by ``RELEASE`` more. Of two joining vehicles
the one with the higher system id gives way."""
JOIN_GUARD_COURSES_DEG = (-135.0, -90.0, -45.0, 0.0, 45.0, 90.0, 135.0)
"""The courses a joining vehicle may give way on, off its present course. Speed alone is
not enough: an airframe that changes speed at 0.6 m/s2 (ArduPlane's) moves 43 m at most
in 12 s that way, and two joining planes on the calibrated airframe came 3.6 m apart
with the guard at V_min (seeded two-plane joins, in process)."""
JOIN_GUARD_LAG_S = 0.5
"""A vehicle told a new course holds its present arc this long (bank and link lag) ..."""
JOIN_GUARD_COURSE_TAU_S = 2.0
"""... then turns at its course error over this (ArduPlane's course loop, as
``LAT_RATIO_COURSE_TAU_S``), within its identified lateral acceleration at its bank
limit."""
GUARD_FLOOR_M = 0.25
"""The spacing guard holds main-lane pairs at d_s plus this, at least."""
GUARD_DECEL_SHARE = 0.7
GUARD_GAIN_1_S = 0.5
"""Under the floor: the follower flies this much per metre slower than its leader."""
GUARD_LATENCY_S = 0.1
"""What a cap takes to reach a vehicle beyond the frame: one command retry."""
GUARD_SLACK_M_S = 0.5
"""A follower this much under its cap is capped too: it may be speeding up to it."""
GUARD_LATE_M = 1.0
"""A leaver on its link this far behind its plan is followed by the guard."""
GUARD_LATE_AHEAD_S = 1.0
"""... or this far behind it, at its present speed deficit, this long after its fix."""
PLAN_SPEED_DT_S = 0.1
"""The step over which a leaver's planned speed is taken from its plan's path length (a
finite difference of ``s_at_s``; not the frame, which may be longer)."""
GUARD_COMPILED_MIN = 12
"""Main lanes of this many vehicles and more take the compiled pass of the guard;
shorter ones the same pass in Python (making its arrays would cost more)."""
MAIN_COMPILED_MIN = 24
"""Main lanes of this many vehicles on their lane take their laws in one compiled pass
(``bridge.guidance.main_lane``); shorter ones the methods, vehicle by vehicle."""
TRIM_GAIN_1_S = 0.1
TRIM_STEADY_S = 3.0
TRIM_MAX_M_S = 2.0
TRIM_BAND_M_S = 1.5
"""The trim integrates only while the speed is this close to the command (a bias);
further off, the autopilot is changing speed at its limit, as ``_longitudinal_accel``
takes it, and integrating that lag winds the trim up."""
ACCEL_GAIN = 0.1
TOP_SPEED_RATE_M_S2 = 0.1
"""Told to go faster but speeding up slower than this: at its top speed ..."""
TOP_SPEED_HOLD_S = 3.0
"""... once it has been told to go faster (by more than 1.5 m/s) this long on end. An
autopilot lags its speed commands: told to go faster while it is still slowing down for
the command before, it is sampled slowing, not at its top speed (a joining plane given
way at V_min then released was taken to top out at 23.45 m/s, under the slot speed, and
waited a whole lap to meet its slot instead of catching it up)."""
EXTERNAL_ACCEL_SHARE = 0.7
"""An external vehicle is planned with this share of its identified speed-change rate."""
EXTERNAL_UNKNOWN_ACCEL_M_S2 = 0.8
"""An external vehicle's speed-change rate until its telemetry has shown it (about an
ArduPlane's)."""
EXTERNAL_HEADROOM_M_S = 2.0
"""An external vehicle's plans cruise this much further under its top speed (on top
of ``PLAN_HEADROOM_M_S``)."""
EXTERNAL_FLOOR_HEADROOM_M_S = 2.0
"""An external vehicle's plans cruise at least this far above the lowest speed command,
so that plan keeping can slow it (an autopilot holding a low airspeed with a bias, as
ArduPlane SITL does, otherwise runs ahead of a plan at V_min and merges early)."""
COMMAND_LATENCY_MAX_S = 1.0
"""The most of the fleet's command latency (``FleetGuidance.command_latency_s``) a plan's
spacing allows for (the commanders confirm a changed setpoint within a second)."""
EXTERNAL_TIMING_S = 0.5
"""An external vehicle keeps to its plan's timing less closely than the simulator's
(ArduPlane SITL merges within about 0.6 s of plan): it merges with V_m times this more
room from the main-lane vehicles on both sides (``PlannerConfig.merge_margin_m``)."""
EXTERNAL_LINK_TURN_SHARE = 0.7
"""An external vehicle's plans fly its transit link at no more than this share of the
lateral acceleration it achieves at its bank limit."""
EXTERNAL_LOITER_RADIAL_K2_S = 0.8
"""An external vehicle's radial-rate gain on the loiter circle (``FollowerGains``'
``radial_k2_s``, 0.4 for the simulated ones). ArduPlane SITL's bank follows its command
with a lag that the simulator's airframe does not have: at 0.4 a plane that joined
5-9 m off the circle swung through it every 18 s, each swing 0.7-0.8 of the last, and
was still 3.8 m off it 9 s after the join (the loiter bar is 3 m). At 0.8, three
joins 0.3-9.3 m off overshot by at most 0.45 of their offset and held the circle
within 2.0 m once in their slots (3x speedup). From the join on: while joining, the
gain of the simulated vehicles keeps the approach quick (at 0.8 the simulator's
ArduPlane profile took just over the 60 s bar to join)."""
LAT_RATIO_GAIN = 0.05
LAT_RATIO_MIN = 0.4
LAT_RATIO_MIN_ERROR_DEG = 25.0
LAT_RATIO_DEADBAND = 0.95
"""A vehicle's lateral-acceleration ratio is identified from frames spent at its limit
(course error over 25 degrees), smoothed over about 20 of them; under 0.95 its commands
are scaled up by it."""
LAT_RATIO_COURSE_TAU_S = 2.0
"""... at its limit only if its course loop would have turned it faster: an autopilot
turns at its course error over a time constant (the simulator's airframe 1 s, the
calibrated ArduPlane 2 s: the slower is assumed), so a frame in which the vehicle
turned at its course error over this or faster is its course loop's turn, not its
limit's, and no sample. On a tight loiter circle the course loop needs most of the arc
law's lead to turn as fast as the circle does, the limit the law asks for does not
bind, and such frames read as a sideslip that is not there (a 13 m circle at 14 m/s,
from edge spec draw 161: the ratio came to 0.64 on the simulator's airframe, and the
inflated limits then flew a 100 m transit link 7 m inside, merging a second late)."""
CROSS_INT_BAND_M = 10.0
"""Cross-track integral action only this close to the segment followed (further off,
the proportional laws bring the vehicle in without winding the integral up)."""
MERGE_CROSS_TOL_M = 5.0
MERGE_HEADING_TOL_DEG = 15.0
"""A merge is on the main lane: this close to it across and to its course."""
OFF_PLAN_M = 5.0
"""A leaver this far along the route from its plan's position is reported
(``off_plan``), and again when back within half of it (``on_plan``)."""
PLAN_KEEP_S = 10.0
"""A leaver's speed is held to its plan from D until this long after its change to V_m
on the main lane (then it flies V_m like any main-lane vehicle)."""


SETTLED_SPEED_M_S = 0.02
SETTLED_SLOT_M = 3.0
"""``FleetGuidance.settled``: a main-lane UAV this close to V_m (telemetry's speed
resolution is 0.01 m/s; all are commanded the same wire speed, so what is left of a
pair's closing is this times the speed loop's time constant, centimetres), a loiter UAV
this close to its slot."""


class Phase(StrEnum):
    JOIN = "join"
    """An external vehicle being guided onto its lane (and into its slot)."""
    MAIN = "main"
    LOITER = "loiter"
    OUTGOING = "outgoing"
    INCOMING = "incoming"
    """Diverted from the main lane into a loiter slot: to E, then E -> C -> I."""


# The members as plain module constants: the per-vehicle hot path compares phases every
# frame, and an enum member lookup through the class costs microseconds on Python 3.11.
JOIN, MAIN, LOITER, OUTGOING = Phase.JOIN, Phase.MAIN, Phase.LOITER, Phase.OUTGOING
INCOMING = Phase.INCOMING


@dataclass(frozen=True)
class Event:
    t_s: float
    vehicle: int
    event: str
    detail: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "t_s": round(self.t_s, 3),
            "vehicle": self.vehicle,
            "event": self.event,
            **self.detail,
        }

    def __str__(self) -> str:
        extra = " ".join(f"{k}={v}" for k, v in self.detail.items())
        return f"vehicle {self.vehicle}: {self.event} {extra}".rstrip()


@dataclass(slots=True)
class Estimate:
    """What the guidance knows of a vehicle this step (from its last fix).

    A value, never changed once made (but for the cache of its last ``at``); not a
    frozen dataclass only because it is made
    for every vehicle every frame, and a frozen one costs five times as much to build
    (so too ``Setpoint``, the edge's ``Fix`` and ``Ack``, ``CourseCommand`` and
    ``Projection``)."""

    t_s: float
    """Time of the fix."""
    x_m: float
    y_m: float
    speed_m_s: float
    course_rad: float
    lost: bool = False
    commandable: bool = True
    """False while the vehicle cannot take setpoints (not in GUIDED, not yet checked)."""
    turn_rate_rad_s: float = 0.0
    """Counter-clockwise, from the last fixes: a fix that arrives late is carried along
    the arc the vehicle is turning on, not the tangent."""
    _at_t_s: float = field(default=math.nan, init=False, repr=False, compare=False)
    _at_xy: tuple[float, float] = field(default=(0.0, 0.0), init=False, repr=False, compare=False)
    """The last ``at``, kept: a step asks each vehicle's estimate for the frame's time
    three times (its command, the spacing guard, the separation estimate)."""

    def at(self, t_s: float) -> tuple[float, float]:
        if t_s == self._at_t_s:
            return self._at_xy
        dt = t_s - self.t_s
        v, c, w = self.speed_m_s, self.course_rad, self.turn_rate_rad_s
        if abs(w * dt) < 1e-6:
            xy = (self.x_m + v * math.cos(c) * dt, self.y_m + v * math.sin(c) * dt)
        else:
            xy = (
                self.x_m + v / w * (math.sin(c + w * dt) - math.sin(c)),
                self.y_m - v / w * (math.cos(c + w * dt) - math.cos(c)),
            )
        self._at_t_s, self._at_xy = t_s, xy
        return xy

    def advanced(self, t_s: float) -> Estimate:
        """The estimate carried to ``t_s``: position and course."""
        if t_s == self.t_s:
            return self
        x, y = self.at(t_s)
        w = self.turn_rate_rad_s
        course = self.course_rad if w == 0.0 else wrap_pi(self.course_rad + w * (t_s - self.t_s))
        return Estimate(t_s, x, y, self.speed_m_s, course, self.lost, self.commandable, w)


def _off_tangent_rad(course_rad: float, x_m: float, y_m: float) -> float:
    """How far a course is from the counter-clockwise tangent of a circle about the
    loiter centre through (x, y): the loiter circle's, or its holding ring's, way round."""
    return abs(wrap_pi(course_rad - math.atan2(y_m, x_m) - 0.5 * math.pi))


@dataclass(slots=True)
class Setpoint:
    course_rad: float
    """Corridor course."""
    lat_accel_m_s2: float
    speed_m_s: float
    accel_m_s2: float = 0.0
    """The acceleration to reach the speed with (0: the vehicle's limit)."""


_GUARD_FLOAT_COLUMNS = (True, True, True, False, True, True, False, True, True, False)
"""Which of the spacing guard's columns hold floats (the others flags)."""

_NO_SETPOINT = Setpoint(math.nan, math.nan, math.nan, math.nan)
"""A vehicle's last setpoint when it has had none, as ``main_pass`` reads it (NaN)."""


@dataclass
class VehiclePlan:
    """The guidance's own state of one vehicle."""

    sysid: int
    phase: Phase
    lane: str
    """The lane it belongs to: 'main' or 'loiter'."""
    external: bool = False
    autopilot: bool = False
    """It flies a real autopilot's airframe (external, or simulated on a calibrated one:
    ``Scenario.airframe``): planned with its identified capabilities and margins
    (``_planner_for``), its slot held with the gentler gains and damping, its decision
    once it has held its slot, its main-lane commands trimmed for an airspeed bias."""
    slot: int | None = None
    slot_auto: bool = False
    """Joining into the free slot it reaches soonest (chosen by the guidance)."""
    slot_ring_checked: bool = False
    """``slot_auto``: chosen again on reaching the holding ring."""
    slot_near: bool = False
    """``slot_auto``: it has come within ``JOIN_SLOT_NEAR_M`` of the circle (or of its
    holding ring)."""
    join_ring: bool = False
    """Joining: on (or bound for) the holding ring, waiting for its slot."""
    join_descending: bool = False
    """Joining: left the ring for the circle (it does not go back)."""
    x0_m: float | None = None
    """Main lane: its along-track position at t = 0 (the join target moves at V_m)."""
    request_t_s: float | None = None
    """Leave at its slot's first pass of D at or after this time."""
    request_after_s: float | None = None
    """External vehicle: the request counts from the end of its join."""
    divert_t_s: float | None = None
    """A scripted diversion: tried from then on (every ``DIVERT_RETRY_S``)."""
    divert_reason: str = ""
    decision: Decision | None = None
    incoming: Diverter | None = None
    """Diverted: its committed plan from the main lane into its slot."""
    committed: Leaver | None = None
    """Its committed plan from D (the decision's profile, then on to V_m), as the fleet
    plan predicts it: arc length along the outgoing route ``committed.s_at(t - t_D)``."""
    keep_until_t_s: float = -math.inf
    """Until then its speed is held to the plan (past the merge too)."""
    off_plan: bool = False
    """More than ``OFF_PLAN_M`` from its plan's position (reported once per episode)."""
    last_pass_decided_t_s: float | None = None
    out_segment: int = 0
    out_s_m: float = 0.0
    out_s_t_s: float = 0.0
    join_started_t_s: float | None = None
    settled_since_t_s: float | None = None
    speed_trim_m_s: float = 0.0
    """An external vehicle's main-lane speed trim (its airspeed-hold bias)."""
    trim_for_m_s: float | None = None
    trim_since_t_s: float = 0.0
    merge_pending: bool = False
    """Past Q but not yet on the main lane within the merge tolerances."""
    join_slot_error_m: float | None = None
    """Joining a slot: its along-track error, kept continuous across the wrap."""
    slot_int_m_s: float = 0.0
    """Slot keeping's integral term (added to the slot speed)."""
    speed_smooth_m_s: float | None = None
    """Its speed, low-passed over ``SLOT_SPEED_SMOOTH_S`` (slot keeping's damping)."""
    loiter_since_t_s: float | None = None
    """In its slot (``IN_SLOT_*``) since."""
    in_slot_near_t_s: float | None = None
    """Within ``IN_SLOT_*`` on end since (not yet ``IN_SLOT_HOLD_S``)."""
    tracking: LoiterTracking | None = None


@dataclass
class LoiterTracking:
    """How well a vehicle keeps its slot on the loiter circle, from when it is in its
    slot (``IN_SLOT_*``) until it leaves: cross-track error (off the circle) and slot
    error (along the circle), the largest and the RMS, from its estimates."""

    frames: int = 0
    cross_max_m: float = 0.0
    slot_max_m: float = 0.0
    cross_sq: float = 0.0
    slot_sq: float = 0.0
    since_t_s: float | None = None
    cross_max_t_s: float | None = None
    slot_max_t_s: float | None = None
    """When the largest errors were (scenario time)."""

    def add(self, t_s: float, cross_m: float, slot_m: float) -> None:
        if self.since_t_s is None:
            self.since_t_s = t_s
        self.frames += 1
        if abs(cross_m) > self.cross_max_m:
            self.cross_max_m, self.cross_max_t_s = abs(cross_m), t_s
        if abs(slot_m) > self.slot_max_m:
            self.slot_max_m, self.slot_max_t_s = abs(slot_m), t_s
        self.cross_sq += cross_m * cross_m
        self.slot_sq += slot_m * slot_m

    def to_json(self, frame_s: float) -> dict[str, float | None]:
        n = max(self.frames, 1)

        def at(t: float | None) -> float | None:
            return None if t is None else round(t, 1)

        return {
            "seconds": round(self.frames * frame_s, 1),
            "from_t_s": at(self.since_t_s),
            "cross_track_max_m": round(self.cross_max_m, 2),
            "cross_track_max_t_s": at(self.cross_max_t_s),
            "cross_track_rms_m": round(math.sqrt(self.cross_sq / n), 2),
            "slot_error_max_m": round(self.slot_max_m, 2),
            "slot_error_max_t_s": at(self.slot_max_t_s),
            "slot_error_rms_m": round(math.sqrt(self.slot_sq / n), 2),
        }


@dataclass
class StepResult:
    setpoints: dict[int, Setpoint]
    events: list[Event]
    decisions: list[Decision]


def _band(v: float, v_min: float, v_m: float, v_max: float) -> str:
    """Which of Algorithm 2's commands a speed is (``braking`` between them)."""
    for name, ref in (("V_max", v_max), ("V_min", v_min), ("V_m", v_m)):
        if abs(v - ref) < 0.05:
            return name
    return "braking"


class FleetGuidance:
    """The whole fleet's guidance; ``step`` once per frame."""

    def __init__(
        self,
        corridor: Corridor,
        slots: LoiterSlots,
        planner: PlannerConfig,
        gains: FollowerGains,
        plans: list[VehiclePlan],
        frame_s: float = 0.1,
    ) -> None:
        self.corridor = corridor
        self.design: CorridorDesign = corridor.design
        self.slots = slots
        self.planner = planner
        self.held = False
        """The operator's hold: no new reinsertion decisions (plans already committed fly
        on; requests wait for the first pass of D after the hold ends)."""
        self.command_latency_s = 0.0
        """How late a changed setpoint lands on this fleet's links: the median of the
        vehicles' peak change-to-ACK times (the edge's ``Commander.ack_peak_s``, which
        the station sets each frame); 0 on a clean lockstep link."""
        self.gains = gains
        self._external_loiter_gains = replace(gains, radial_k2_s=EXTERNAL_LOITER_RADIAL_K2_S)
        self.frame_s = frame_s
        self.plans: dict[int, VehiclePlan] = {p.sysid: p for p in plans}
        self.v_lo, self.v_hi = command_limits(self.design.params)
        self._plan_correction_m_s = PLAN_CORRECTION_M_S * min(
            planner.accel_m_s2 / PLAN_CORRECTION_ACCEL_M_S2, 1.0
        )
        """The most plan keeping adds to or takes off a plan's speed (``_keep_to_plan``)."""
        self.rooms: list[tuple[RoomPlan, float]] = []
        self.last_main_cmd: dict[int, float] = {}
        self._events: list[Event] = []
        self._carried: list[Event] = []
        """Events from between steps (an operator's diversion), reported with the next."""
        self._decisions: list[Decision] = []
        self._prev_t_s: float | None = None
        self._guarded: set[int] = set()
        self._join_guarded: dict[int, tuple[float, float]] = {}
        """Joining vehicles giving way: the speed and the course each holds."""
        self._lat_ratio: dict[int, float] = {}
        self._accel: dict[int, float] = {}
        self._top_speed: dict[int, float] = {}
        self._last_speed: dict[int, tuple[float, float]] = {}
        self._faster_since: dict[int, float] = {}
        """Since when (its fix's time) each vehicle told to go faster has been so on end
        (``TOP_SPEED_HOLD_S``)."""
        self._last_setpoint: dict[int, Setpoint] = {}
        self._cross_int: dict[int, tuple[Segment, float]] = {}
        """Each vehicle's integrated cross-track error (m s) on the segment it follows."""
        main_line = corridor.segments[Lane.MAIN]
        if not isinstance(main_line, Line):
            raise TypeError(f"the main lane must be a line, not {type(main_line).__name__}")
        self._main_line = (
            main_line,
            *main_line.start,
            math.cos(main_line.course),
            math.sin(main_line.course),
            main_line.course,
            gains.min_lookahead_m,
            gains.lookahead_s,
            gains.line_ki_1_s,
            gains.line_int_max_m,
            gains.cross_int_cap_m_s,
            gains.line_accel_m_s2,
        )
        """What ``_follow_main`` reads of the main lane and the gains, read once."""
        self._main_pass_line = np.array([*self._main_line[1:], frame_s, CROSS_INT_BAND_M])
        self._main_pass_rates = np.array(
            [
                self.planner.accel_m_s2,
                ACCEL_GAIN,
                TOP_SPEED_RATE_M_S2,
                LAT_RATIO_GAIN,
                LAT_RATIO_MIN,
                math.radians(LAT_RATIO_MIN_ERROR_DEG),
                LAT_RATIO_DEADBAND,
                LAT_RATIO_COURSE_TAU_S,
                gains.accel_max_m_s2,
                TOP_SPEED_HOLD_S,
            ]
        )
        """The same, with the frame and the rates, as ``main_lane.main_pass`` reads them."""
        self.ring = self._ring()
        """The holding ring of joining vehicles (``_ring``), fixed by the corridor."""

    def _event(self, t_s: float, vehicle: int, event: str, **detail: Any) -> None:
        self._events.append(Event(t_s, vehicle, event, detail))

    # -- the step --------------------------------------------------------------------
    def step(self, t_s: float, fleet: dict[int, Estimate]) -> StepResult:
        """Setpoints for every commandable, not-lost vehicle with an estimate."""
        self._events, self._decisions = self._carried, []
        self._carried = []
        prev, self._prev_t_s = self._prev_t_s, t_s
        for sid in fleet:
            plan = self.plans[sid]
            if plan.phase is LOITER and not self.held:
                if prev is not None and t_s - prev > 1.5 * self.frame_s:
                    self._missed_pass(plan, prev, t_s)
                self._maybe_decide(plan, t_s, fleet)
        for sid in fleet:
            plan = self.plans[sid]
            if plan.divert_t_s is not None and plan.divert_t_s <= t_s + 1e-9 and not self.held:
                self._scripted_divert(plan, t_s, fleet)
        main_speeds = self._main_lane_speeds(t_s, fleet)
        setpoints: dict[int, Setpoint] = {}
        v_m = self.design.params.main_lane_speed_m_s
        plans = self.plans
        batch = None
        if len(fleet) >= MAIN_COMPILED_MIN:
            batch = self._main_batch(t_s, fleet, main_speeds)
        for sid, raw in fleet.items():
            if raw.lost or not raw.commandable:
                continue
            if batch is not None and sid in batch:
                setpoints[sid] = batch[sid]
                continue
            plan = plans[sid]
            est = raw.advanced(t_s)
            x, y = est.x_m, est.y_m
            accel = 0.0
            if plan.phase is JOIN:
                cmd, speed = self._join(plan, est, t_s, x, y)
                course, lat = cmd.course_rad, cmd.lat_accel_m_s2
            elif plan.phase is MAIN:
                if plan.merge_pending:
                    self._merge_check(plan, est, t_s, y)
                course, lat = self._follow_main(sid, x, y, est.speed_m_s)
                speed = main_speeds.get(sid, v_m)
            else:
                if plan.phase is LOITER:
                    cmd, speed = self._loiter(plan, est, t_s, x, y)
                elif plan.phase is INCOMING:
                    cmd, speed = self._incoming(plan, est, t_s, x, y)
                else:
                    cmd, speed, accel = self._outgoing(plan, est, t_s, x, y)
                course, lat = cmd.course_rad, cmd.lat_accel_m_s2
            self._longitudinal_accel(sid, raw)
            ratio = self._lateral_ratio(sid, est)
            if ratio < LAT_RATIO_DEADBAND:
                # The airframe turns with only part of the lateral acceleration asked
                # for (it sideslips): ask for that much more, within its bank limit.
                lat = min(lat / ratio, self.gains.accel_max_m_s2)
            setpoints[sid] = Setpoint(course, lat, speed, accel)
        self._join_guard(t_s, fleet, setpoints)
        self._last_setpoint.update(setpoints)
        return StepResult(setpoints, self._events, self._decisions)

    def _main_batch(
        self, t_s: float, fleet: dict[int, Estimate], main_speeds: dict[int, float]
    ) -> dict[int, Setpoint] | None:
        """The setpoints of the main-lane vehicles on their lane (commandable, heard,
        their merge checked), ``_follow_main``, ``_longitudinal_accel`` and
        ``_lateral_ratio`` for all of them in one compiled pass (``main_lane``), their
        state written back as the methods write it; None for fewer than
        ``MAIN_COMPILED_MIN`` of them (the methods are cheaper)."""
        plans = self.plans
        ids = [
            sid
            for sid, raw in fleet.items()
            if not raw.lost
            and raw.commandable
            and (plan := plans[sid]).phase is MAIN
            and not plan.merge_pending
        ]
        n = len(ids)
        if n < MAIN_COMPILED_MIN:
            return None
        nan = math.nan
        # Gathered into columns by comprehensions (attributes, calls) and C-level maps
        # (a dict's get with a default, its update): a Python loop a vehicle each.
        ests = [fleet[sid] for sid in ids]
        est = np.empty((n, 4))
        est[:, 0] = np.array([e.t_s for e in ests], np.float64)
        est[:, 1] = np.array([e.speed_m_s for e in ests], np.float64)
        est[:, 2] = np.array([e.course_rad for e in ests], np.float64)
        est[:, 3] = np.array([e.turn_rate_rad_s for e in ests], np.float64)
        at_now = chain.from_iterable([e.at(t_s) for e in ests])
        pos = np.fromiter(at_now, np.float64, 2 * n).reshape(n, 2)
        told = list(map(self._last_setpoint.get, ids, repeat(_NO_SETPOINT)))
        prev = np.empty((n, 3))
        prev[:, 0] = np.array([sp.course_rad for sp in told], np.float64)
        prev[:, 1] = np.array([sp.lat_accel_m_s2 for sp in told], np.float64)
        prev[:, 2] = np.array([sp.speed_m_s for sp in told], np.float64)
        samples = self._last_speed
        last = np.fromiter(
            chain.from_iterable(map(samples.get, ids, repeat((nan, nan)))), np.float64, 2 * n
        ).reshape(n, 2)
        line = self._main_line[0]
        held = self._cross_int
        integral = np.array(
            [h[1] if (h := held.get(sid)) is not None and h[0] is line else 0.0 for sid in ids],
            np.float64,
        )
        ratios = self._lat_ratio
        ratio = np.fromiter(map(ratios.get, ids, repeat(1.0)), np.float64, n)
        plan_accel = self.planner.accel_m_s2
        accels = self._accel
        accel = np.fromiter(map(accels.get, ids, repeat(plan_accel)), np.float64, n)
        faster = self._faster_since
        since = np.fromiter(map(faster.get, ids, repeat(nan)), np.float64, n)
        course, lat = np.empty(n), np.empty(n)
        flags = np.empty(n, dtype=np.int64)
        main_pass(
            t_s, est, pos, prev, last, integral, ratio, accel, since, self._main_pass_line,
            self._main_pass_rates, course, lat, flags,
        )  # fmt: skip
        held.update(zip(ids, zip(repeat(line), integral.tolist(), strict=False), strict=True))
        sampled = flags & 1
        fix_t, fix_v = est[:, 0].tolist(), est[:, 1].tolist()  # the fixes' own floats
        if sampled.all():
            samples.update(zip(ids, zip(fix_t, fix_v, strict=True), strict=True))
        else:
            samples.update((ids[k], (fix_t[k], fix_v[k])) for k in np.flatnonzero(sampled).tolist())
        for k in np.flatnonzero(flags & 30).tolist():
            sid, flag = ids[k], int(flags[k])
            if flag & 16:
                since_s = float(since[k])
                if math.isnan(since_s):
                    del faster[sid]
                else:
                    faster[sid] = since_s
            if flag & 2:
                ratios[sid] = float(ratio[k])
            if flag & 4:
                accels[sid] = float(accel[k])
            if flag & 8:
                top = self._top_speed.get(sid)
                speed = ests[k].speed_m_s
                if top is None or speed > top:
                    self._top_speed[sid] = speed
        v_m = self.design.params.main_lane_speed_m_s
        speeds = list(map(main_speeds.get, ids, repeat(v_m)))
        made = map(Setpoint, course.tolist(), lat.tolist(), speeds, repeat(0.0))
        return dict(zip(ids, made, strict=True))

    def _path(
        self,
        sid: int,
        est: Estimate,
        t_s: float,
        speed_cmd: float,
        course_cmd: float | None = None,
    ) -> list[tuple[float, float]]:
        """Where a vehicle will be every ``JOIN_GUARD_STEP_S`` over the join guard's
        horizon, changing speed toward ``speed_cmd`` at its identified rate: on its
        present arc (turn rate held) with no ``course_cmd``; else on it for
        ``JOIN_GUARD_LAG_S``, then turning to ``course_cmd`` (``JOIN_GUARD_COURSE_TAU_S``,
        within its identified lateral acceleration at its bank limit)."""
        now = est.advanced(t_s)
        x, y, c, v = now.x_m, now.y_m, now.course_rad, now.speed_m_s
        w = now.turn_rate_rad_s
        dv_max = self._accel.get(sid, self.planner.accel_m_s2) * JOIN_GUARD_STEP_S
        a_lat = self.gains.accel_max_m_s2 * self._lat_ratio.get(sid, 1.0)
        step = JOIN_GUARD_STEP_S
        out = [(x, y)]
        for k in range(round(JOIN_GUARD_HORIZON_S / step)):
            if course_cmd is not None and k * step >= JOIN_GUARD_LAG_S - 1e-9:
                w_max = a_lat / max(v, 1.0)
                w = min(max(wrap_pi(course_cmd - c) / JOIN_GUARD_COURSE_TAU_S, -w_max), w_max)
            v_new = v + min(max(speed_cmd - v, -dv_max), dv_max)
            ds = 0.5 * (v + v_new) * step
            mid = c + 0.5 * w * step
            x, y = x + ds * math.cos(mid), y + ds * math.sin(mid)
            c += w * step
            v = v_new
            out.append((x, y))
        return out

    def _closest(
        self,
        sid: int,
        est: Estimate,
        t_s: float,
        speed_cmd: float,
        others: list[tuple[int, list[tuple[float, float]]]],
        course_cmd: float | None = None,
    ) -> tuple[float, int]:
        """The closest predicted approach of ``sid`` at ``speed_cmd`` (and
        ``course_cmd``, ``_path``) to ``others`` (their predicted paths), and to
        which."""
        mine = self._path(sid, est, t_s, speed_cmd, course_cmd)
        best, who = math.inf, -1
        for oid, path in others:
            m = min(math.hypot(a[0] - b[0], a[1] - b[1]) for a, b in zip(mine, path, strict=True))
            if m < best:
                best, who = m, oid
        return best, who

    def _join_guard(
        self, t_s: float, fleet: dict[int, Estimate], setpoints: dict[int, Setpoint]
    ) -> None:
        """Joining vehicles give way, by speed and by course, to predicted conflicts
        (``JOIN_GUARD_*``): a join comes from anywhere, across other vehicles' lanes and
        joins, with nothing else to keep it clear of them. In system-id order, so a
        vehicle's way given is the premise of the ones after it."""
        joining = sorted(sid for sid in setpoints if self.plans[sid].phase is JOIN)
        if not joining:
            self._join_guarded.clear()
            return
        d_s = self.design.params.safety_distance_m
        clear = d_s + JOIN_GUARD_BUFFER_M
        reach = 2.0 * self.v_hi * JOIN_GUARD_HORIZON_S + clear
        guarded: dict[int, tuple[float, float]] = {}
        for sid in joining:
            me, sp = fleet[sid], setpoints[sid]
            mx, my = me.at(t_s)
            others = []
            for oid, other in fleet.items():
                if oid == sid or other.lost:
                    continue
                if self.plans[oid].phase is JOIN and oid > sid:
                    continue  # the higher id gives way: this pair is its to resolve
                ox, oy = other.at(t_s)
                if math.hypot(ox - mx, oy - my) > reach:
                    continue
                told = setpoints.get(oid)
                if told is None:
                    path = self._path(oid, other, t_s, other.speed_m_s)
                else:
                    path = self._path(oid, other, t_s, told.speed_m_s, told.course_rad)
                others.append((oid, path))
            if not others:
                continue
            own, who = self._closest(sid, me, t_s, sp.speed_m_s, others, sp.course_rad)
            held = self._join_guarded.get(sid)
            if own >= clear + (JOIN_GUARD_RELEASE_M if held is not None else 0.0):
                continue
            speed, course, best_m = self._give_way(sid, me, t_s, sp, others, clear, held)
            if best_m <= own:
                continue  # nothing does better than its own command
            guarded[sid] = (speed, course)
            # Turned off at its bank limit (the step's limits are at most that).
            setpoints[sid] = Setpoint(course, self.gains.accel_max_m_s2, speed, 0.0)
            if held != (speed, course):
                self._event(
                    t_s,
                    sid,
                    "join_give_way",
                    to=who,
                    predicted_m=round(own, 1),
                    speed_m_s=round(speed, 2),
                    course_change_deg=round(math.degrees(wrap_pi(course - sp.course_rad)), 1),
                    clears_m=round(best_m, 1),
                )
        self._join_guarded = guarded

    def _give_way(
        self,
        sid: int,
        me: Estimate,
        t_s: float,
        sp: Setpoint,
        others: list[tuple[int, list[tuple[float, float]]]],
        clear: float,
        held: tuple[float, float] | None,
    ) -> tuple[float, float, float]:
        """The join guard's choice for ``sid``: (speed, course, predicted closest
        approach). Among its command's course and ``JOIN_GUARD_COURSES_DEG`` off its
        present course, at its command's speed, V_min and its top speed, the one that
        keeps furthest from ``others`` (all that clear it by ``JOIN_GUARD_RELEASE_M`` are
        as good), the least change from its command among equals. The way it gave last
        frame (its course held, not taken again off its present course, and its speed)
        is kept unless another clears by ``JOIN_GUARD_RELEASE_M`` more, so it does not
        swap sides or turn on and on."""
        course_now = me.advanced(t_s).course_rad
        courses = [sp.course_rad] + [
            wrap_pi(course_now + math.radians(d)) for d in JOIN_GUARD_COURSES_DEG
        ]
        speeds = [sp.speed_m_s, self.v_lo, self.top_speed_m_s(sid)]
        if held is not None:
            courses.append(held[1])  # the course it gave way on, held (not turned on)
            speeds.append(held[0])  # and its speed (the command's of that frame)
        enough = clear + JOIN_GUARD_RELEASE_M
        best: tuple[float, float, float, float, float] | None = None
        for course in courses:
            turn = abs(wrap_pi(course - sp.course_rad))
            for speed in speeds:
                m = self._closest(sid, me, t_s, speed, others, course)[0]
                same = held is not None and held == (speed, course)
                cost = -1.0 if same else turn + 0.01 * abs(speed - sp.speed_m_s)
                # The way it gave is kept unless another clears by the release more.
                key = (min(m + (JOIN_GUARD_RELEASE_M if same else 0.0), enough), -cost)
                if best is None or key > (best[0], best[1]):
                    best = (key[0], key[1], speed, course, m)
        assert best is not None
        return best[2], best[3], best[4]

    def settled(self, t_s: float, fleet: dict[int, Estimate]) -> bool:
        """Nothing left to change: every vehicle heard, commandable and on its lane (none
        joining, leaving, diverting or merging), no request or diversion waiting, no
        room being made, every main-lane UAV commanded V_m and flying it within
        ``SETTLED_SPEED_M_S``, every loiter UAV within ``SETTLED_SLOT_M`` of its slot.
        From then on the main lane's spacings are constant, the slots' too, and the
        loiter circle keeps its designed distance from the main lane: the separation
        can no longer fall (what a campaign's early stop relies on)."""
        if self.rooms or self._guarded or len(fleet) < len(self.plans):
            return False
        p = self.design.params
        v_m = p.main_lane_speed_m_s
        for sid, est in fleet.items():
            plan = self.plans[sid]
            if est.lost or not est.commandable or plan.divert_t_s is not None:
                return False
            if plan.phase is MAIN:
                if plan.merge_pending or t_s < plan.keep_until_t_s:
                    return False
                if self.last_main_cmd.get(sid, v_m) != v_m:
                    return False
                if abs(est.speed_m_s - v_m) > SETTLED_SPEED_M_S:
                    return False
            elif plan.phase is LOITER:
                if plan.request_t_s is not None or plan.request_after_s is not None:
                    return False
                if plan.slot is None:
                    return False
                x, y = est.at(t_s)
                if abs(self.slots.along_track_error_m(plan.slot, t_s, x, y)) > SETTLED_SLOT_M:
                    return False
            else:
                return False
        return True

    def _lateral_ratio(self, sid: int, est: Estimate) -> float:
        """Each vehicle's achieved over commanded lateral acceleration, identified from
        its telemetry: a sample each frame in which the last command held it at its
        limit (a course error over ``LAT_RATIO_MIN_ERROR_DEG``, and over
        ``LAT_RATIO_COURSE_TAU_S`` times its turn rate), smoothed."""
        ratio = self._lat_ratio.get(sid, 1.0)
        prev = self._last_setpoint.get(sid)
        if prev is not None and prev.lat_accel_m_s2 > 2.0 and est.speed_m_s > 5.0:
            error = abs(wrap_pi(prev.course_rad - est.course_rad))
            loop = LAT_RATIO_COURSE_TAU_S * abs(est.turn_rate_rad_s)
            if error <= max(math.radians(LAT_RATIO_MIN_ERROR_DEG), loop):
                return ratio
            sample = abs(est.speed_m_s * est.turn_rate_rad_s) / prev.lat_accel_m_s2
            sample = min(max(sample, LAT_RATIO_MIN), 1.2)
            ratio += LAT_RATIO_GAIN * (sample - ratio)
            self._lat_ratio[sid] = ratio
        return ratio

    def _follow(
        self,
        sid: int,
        path: Lane | Segment,
        x: float,
        y: float,
        est: Estimate,
        gains: FollowerGains | None = None,
        ff_speed_m_s: float | None = None,
    ) -> CourseCommand:
        """Follow a lane (or a segment of a route) with integral action: the vehicle's
        cross-track error is integrated while it is within ``CROSS_INT_BAND_M`` of the
        same segment, and starts again from zero on the next."""
        seg = self.corridor.segments[path] if isinstance(path, Lane) else path
        held = self._cross_int.get(sid)
        integral = held[1] if held is not None and held[0] is seg else 0.0
        g = gains or self.gains
        cmd = follow(
            seg, x, y, est.course_rad, est.speed_m_s, g, ff_speed_m_s, cross_int_m_s=integral
        )
        if abs(cmd.cross_track_m) < CROSS_INT_BAND_M:
            integral += cmd.cross_track_m * self.frame_s
            cap = g.cross_int_cap_m_s
            integral = min(max(integral, -cap), cap)
        self._cross_int[sid] = (seg, integral)
        return cmd

    def _follow_main(self, sid: int, x: float, y: float, speed_m_s: float) -> tuple[float, float]:
        """``_follow`` on the main lane, worked out inline (every main-lane vehicle, every
        frame): the same arithmetic as ``follow_line`` with its integral, without the
        projection and command values. Returns (course, lateral acceleration limit)."""
        line, x0, y0, c, s, line_course, look_min, look_s, ki, int_max, cap, accel = self._main_line
        held = self._cross_int.get(sid)
        integral = held[1] if held is not None and held[0] is line else 0.0
        dx = x - x0
        dy = y - y0
        cross = -dx * s + dy * c
        look = max(look_min, look_s * speed_m_s)
        trim = min(max(ki * integral, -int_max), int_max)
        course = wrap_pi(line_course - math.atan2(cross + trim, look))
        if abs(cross) < CROSS_INT_BAND_M:
            integral += cross * self.frame_s
            integral = min(max(integral, -cap), cap)
        self._cross_int[sid] = (line, integral)
        return course, accel

    # -- join ------------------------------------------------------------------------
    def _join(
        self, plan: VehiclePlan, est: Estimate, t_s: float, x: float, y: float
    ) -> tuple[CourseCommand, float]:
        """Guide an external vehicle onto its lane: into its loiter slot, or onto the main
        lane at its assigned along-track position (x_m at t = 0, moving at V_m)."""
        if plan.join_started_t_s is None:
            plan.join_started_t_s = t_s
            self._event(t_s, plan.sysid, "join_started", lane=plan.lane)
        if plan.lane == "loiter":
            if plan.slot_auto:
                self._choose_slot(plan, t_s, x, y, est.course_rad)
            cmd, speed = self._loiter(plan, est, t_s, x, y)
            assert plan.slot is not None
            along = self.slots.along_track_error_m(plan.slot, t_s, x, y)
        else:
            cmd, speed, along = self._join_main(plan, est, t_s, x, y)
        settled = abs(cmd.cross_track_m) < JOIN_CROSS_TOL_M and abs(along) < JOIN_ALONG_TOL_M
        if not settled:
            plan.settled_since_t_s = None
        elif plan.settled_since_t_s is None:
            plan.settled_since_t_s = t_s
        elif t_s - plan.settled_since_t_s >= JOIN_SETTLE_S:
            plan.phase = LOITER if plan.lane == "loiter" else MAIN
            self._event(
                t_s,
                plan.sysid,
                "joined",
                lane=plan.lane,
                took_s=round(t_s - plan.join_started_t_s, 2),
                along_error_m=round(along, 2),
                cross_track_m=round(cmd.cross_track_m, 2),
            )
            if plan.request_after_s is not None:
                plan.request_t_s = t_s + plan.request_after_s
        return cmd, speed

    def _slot_close_s(self, sid: int, err_m: float, via_ring: bool = False) -> float:
        """About how long a vehicle ``err_m`` ahead (+) of a slot takes to reach it:
        slowing to V_min, or the other way round the circle at its top speed; by the
        holding ring, until its slot has come up to the ring's lead behind it."""
        p = self.design.params
        lap = 2.0 * math.pi * self.design.loiter_radius_m
        ahead = err_m % lap
        ring = self.ring
        if via_ring and ring is not None:
            # Off the circle a joining vehicle goes by the ring: its slot must come up to
            # the ring's lead behind it (the come-in window is half the ring's window).
            radius, lead, window = ring
            rate = p.slot_speed_m_s * (1.0 - self.design.loiter_radius_m / radius)
            return ((ahead - lead + 0.25 * window) % lap) / rate
        up = max(self.top_speed_m_s(sid) - p.slot_speed_m_s, 0.5)
        down = max(p.slot_speed_m_s - self.v_lo, 0.5)
        return min(ahead / down, (lap - ahead) / up)

    def _ring(self) -> tuple[float, float, float] | None:
        """The holding ring: (radius, lead, the slot error within which a vehicle comes
        straight onto the circle), or None where there is no room for one (slots
        closer than d_s + 12 m apart, or a ring that would come within d_s of the main
        lane)."""
        p = self.design.params
        r = self.design.loiter_radius_m
        offset = p.safety_distance_m + JOIN_RING_CLEAR_M
        window = 2.0 * math.pi * r / self.slots.count - p.safety_distance_m - 12.0
        clear = abs(self.corridor.main_lane_y_m) - (r + offset)
        if window < 10.0 or clear < p.safety_distance_m + JOIN_RING_CLEAR_M:
            return None
        return r + offset, JOIN_RING_LEAD_PER_M * offset, window

    def _join_ring(
        self, plan: VehiclePlan, est: Estimate, t_s: float, x: float, y: float, err: float
    ) -> tuple[CourseCommand, float] | None:
        """A joining vehicle that would come onto the circle more than the ring's window
        from its slot (into the other slots' traffic) goes to the holding ring instead,
        flies it at V_s until its slot is the ring's lead behind it, then comes in (and
        closes the rest by speed on the circle). None: fly the circle's join."""
        ring = self.ring
        if ring is None or plan.join_descending:
            return None
        radius, lead, window = ring
        r = self.design.loiter_radius_m
        dist = math.hypot(x, y)
        radial = dist - r
        lap = 2.0 * math.pi * r
        ahead = err % lap
        if not plan.join_ring:
            # On the circle near its slot and flying the circle's way round: straight in.
            # Flying the other way (or across), it would turn round on the circle and
            # chase a slot that has moved on: the ring instead (it turns round out there).
            aligned = _off_tangent_rad(est.course_rad, x, y) < JOIN_ALIGNED_RAD
            on_circle = abs(radial) < JOIN_SLOT_NEAR_M and aligned
            if on_circle and abs(err) <= window:
                plan.join_descending = True
                return None
            plan.join_ring = True
            self._event(t_s, plan.sysid, "join_holding", slot_error_m=round(err, 1))
        on_ring = abs(dist - radius) < JOIN_SLOT_NEAR_M
        # Come in with its slot the lead behind it, give or take half the window (any
        # earlier, and it would come onto the circle too far behind its slot: wait for
        # the slot to come round again).
        if on_ring and lead - 0.5 * window <= ahead <= lead:
            plan.join_ring = False
            plan.join_descending = True
            plan.join_slot_error_m = ahead
            self._event(t_s, plan.sysid, "join_coming_in", slot_error_m=round(ahead, 1))
            return None
        hold = Arc("holding", (0.0, 0.0), radius, 0.0, 2.0 * math.pi)
        cmd = follow(hold, x, y, est.course_rad, est.speed_m_s, self.gains)
        # Its cross-track error is to the loiter circle (it is not settled while holding).
        return replace(cmd, cross_track_m=radial), self.design.params.slot_speed_m_s

    def _choose_slot(
        self, plan: VehiclePlan, t_s: float, x: float, y: float, course_rad: float
    ) -> None:
        """``slot: auto``: the free slot the vehicle reaches soonest, chosen when it
        starts joining, once more when it first comes near the circle, and once more
        when it first reaches the holding ring (from inside the circle, where its angle
        round the circle says little of where it comes onto the ring, the first
        choices may miss their come-in window by a whole lap of the ring)."""
        r = math.hypot(x, y)
        on_ring = self.ring is not None and abs(r - self.ring[0]) < JOIN_SLOT_NEAR_M
        near = abs(r - self.design.loiter_radius_m) < JOIN_SLOT_NEAR_M or on_ring
        # Chosen again once it flies the ring, the ring's way round: not while it turns
        # onto it (an autopilot that turns wide overshoots the ring by tens of metres,
        # and a come-in window passes meanwhile).
        heading = _off_tangent_rad(course_rad, x, y)
        settled = (
            self.ring is not None
            and abs(r - self.ring[0]) < JOIN_RING_SETTLED_M
            and heading < JOIN_RING_SETTLED_RAD
        )
        ring_check = settled and plan.join_ring and not plan.slot_ring_checked
        if plan.slot is not None and (plan.slot_near or not near) and not ring_check:
            return
        if plan.join_descending:
            return  # coming in timed to its slot: keep it
        plan.slot_near = near
        plan.slot_ring_checked = plan.slot_ring_checked or ring_check
        via_ring = abs(r - self.design.loiter_radius_m) >= JOIN_SLOT_NEAR_M
        taken = {
            q.slot
            for q in self.plans.values()
            if q is not plan and q.lane == "loiter" and q.phase in (JOIN, LOITER, INCOMING)
        }
        cost = {
            k: self._slot_close_s(
                plan.sysid, self.slots.along_track_error_m(k, t_s, x, y), via_ring
            )
            for k in range(self.slots.count)
            if k not in taken
        }
        if not cost:
            return  # the scenario check keeps loiter vehicles within the slots
        best = min(cost, key=lambda k: (cost[k], k))
        current = cost.get(plan.slot) if plan.slot is not None else None
        if current is not None and current - cost[best] <= JOIN_SLOT_SWITCH_S:
            return
        plan.slot = best
        plan.join_slot_error_m = None
        plan.slot_int_m_s = 0.0
        self._event(
            t_s, plan.sysid, "slot_chosen", slot=best, reach_s=round(cost[best], 1), near=near
        )

    def _join_main(
        self, plan: VehiclePlan, est: Estimate, t_s: float, x: float, y: float
    ) -> tuple[CourseCommand, float, float]:
        """Rendezvous with the vehicle's own point of the main lane (x_m + V_m t), which
        sits in the traffic's gap: far from it, fly at a point 150 m upstream of it (so
        the lane is met there, heading along it); near it, follow the lane and close the
        along-track error by speed. (course, speed, along-track error)."""
        p = self.design.params
        assert plan.x0_m is not None
        target_x = plan.x0_m + p.main_lane_speed_m_s * t_s
        along = x - target_x
        y_m = self.corridor.main_lane_y_m
        near = abs(along) < JOIN_AIM_UPSTREAM_M and abs(y - y_m) < 60.0
        if near:
            cmd = self._follow(plan.sysid, Lane.MAIN, x, y, est)
            speed = p.main_lane_speed_m_s - 0.15 * along
        else:
            aim_x, aim_y = target_x - JOIN_AIM_UPSTREAM_M, y_m
            course = math.atan2(aim_y - y, aim_x - x)
            cmd = CourseCommand(
                course, self.gains.line_accel_m_s2 * 2.0, cross_track_m=y - y_m, along_m=along
            )
            behind = along < 0.0  # the point is ahead: catch up
            speed = self.v_hi if behind else p.main_lane_speed_m_s
        return cmd, min(max(speed, self.v_lo), self.v_hi), along

    # -- loiter and the decision -----------------------------------------------------
    def _loiter(
        self, plan: VehiclePlan, est: Estimate, t_s: float, x: float, y: float
    ) -> tuple[CourseCommand, float]:
        p = self.design.params
        # Joined (not while joining: the approach stays as quick as it was).
        held = plan.autopilot and plan.phase is LOITER
        gains = self._external_loiter_gains if held else self.gains
        cmd = self._follow(plan.sysid, Lane.LOITER, x, y, est, gains)
        assert plan.slot is not None
        err = self.slots.along_track_error_m(plan.slot, t_s, x, y)
        if plan.phase is JOIN:
            # Joining from anywhere: the slot error is a wrapped angle, and half a lap
            # away its sign flips from one frame to the next (the speed would flip from
            # one limit to the other). Keep it continuous while the vehicle closes on
            # its slot.
            lap = 2.0 * math.pi * self.design.loiter_radius_m
            prev = plan.join_slot_error_m
            if prev is not None:
                err += lap * round((prev - err) / lap)
            # But never the long way round: a slot behind by more than the vehicle can
            # close sooner by slowing (its top speed over V_s against V_s over V_min)
            # counts as ahead, with a hysteresis of 5 % of a lap.
            up = max(self.top_speed_m_s(plan.sysid) - p.slot_speed_m_s, 0.5)
            down = max(p.slot_speed_m_s - self.v_lo, 0.5)
            behind_max = lap * up / (up + down) + JOIN_WRAP_HYSTERESIS * lap
            if err < -behind_max:
                err += lap
            elif err > lap + JOIN_WRAP_HYSTERESIS * 2.0 * lap - behind_max:
                err -= lap
            plan.join_slot_error_m = err
            ringed = self._join_ring(plan, est, t_s, x, y, err)
            if ringed is not None:
                return ringed
        # No faster than the circle can be held (90 % of the lateral-acceleration limit).
        v_turn = math.sqrt(0.9 * self.gains.accel_max_m_s2 * self.design.loiter_radius_m)
        brake = SLOT_BRAKE_SHARE * self._accel.get(plan.sysid, self.planner.accel_m_s2)
        # Integral action near the slot: an autopilot that holds its airspeed with a
        # bias (ArduPlane SITL about +0.5 m/s) would otherwise sit bias / gain off it.
        if abs(err) < SLOT_INT_BAND_M:
            plan.slot_int_m_s -= SLOT_INT_GAIN * err * self.frame_s
            plan.slot_int_m_s = min(max(plan.slot_int_m_s, -SLOT_INT_MAX), SLOT_INT_MAX)
        top = min(self.v_hi, v_turn)
        speed = slot_keeping_speed(
            err,
            p.slot_speed_m_s + plan.slot_int_m_s,
            self.v_lo,
            top,
            gain_1_s=SLOT_GAIN_EXTERNAL_1_S if plan.autopilot else SLOT_GAIN_1_S,
            brake_m_s2=brake,
        )
        if plan.autopilot:
            share = min(max(2.0 * (1.0 - abs(err) / SLOT_DAMPING_BAND_M), 0.0), 1.0)
            smooth = plan.speed_smooth_m_s
            smooth = est.speed_m_s if smooth is None else smooth
            smooth += (est.speed_m_s - smooth) * min(self.frame_s / SLOT_SPEED_SMOOTH_S, 1.0)
            plan.speed_smooth_m_s = smooth
            gain = smooth - p.slot_speed_m_s  # how fast it closes on the slot
            speed = min(max(speed - share * SLOT_DAMPING * gain, self.v_lo), top)
        if plan.phase is LOITER:
            self._slot_kept(plan, est, t_s, cmd.cross_track_m, err)
        return cmd, speed

    def _slot_kept(
        self, plan: VehiclePlan, est: Estimate, t_s: float, cross_m: float, err_m: float
    ) -> None:
        """In its slot once within ``IN_SLOT_*`` for ``IN_SLOT_HOLD_S``; its slot
        keeping is measured from then."""
        if plan.loiter_since_t_s is None:
            flown = est.speed_m_s if plan.speed_smooth_m_s is None else plan.speed_smooth_m_s
            near = (
                abs(cross_m) < IN_SLOT_CROSS_M
                and abs(err_m) < IN_SLOT_ALONG_M
                and abs(flown - self.design.params.slot_speed_m_s) < IN_SLOT_SPEED_M_S
                and _off_tangent_rad(est.course_rad, est.x_m, est.y_m)
                < math.radians(IN_SLOT_COURSE_DEG)
            )
            if not near:
                plan.in_slot_near_t_s = None
                return
            if plan.in_slot_near_t_s is None:
                plan.in_slot_near_t_s = t_s
            if t_s - plan.in_slot_near_t_s >= IN_SLOT_HOLD_S - 1e-9:
                plan.loiter_since_t_s = t_s
                if plan.autopilot:
                    self._event(
                        t_s,
                        plan.sysid,
                        "in_slot",
                        along_error_m=round(err_m, 2),
                        cross_track_m=round(cross_m, 2),
                    )
        if plan.loiter_since_t_s is not None:
            if plan.tracking is None:
                plan.tracking = LoiterTracking()
            plan.tracking.add(t_s, cross_m, err_m)

    def _planner_for(self, plan: VehiclePlan) -> PlannerConfig:
        """A vehicle on a real autopilot's airframe (``VehiclePlan.autopilot``: an external
        one, or one simulated on a calibrated airframe) is planned with its own
        capabilities, identified from its telemetry, and with margins for what
        identification misses: its
        speed-change rate when below the planner's, times ``EXTERNAL_ACCEL_SHARE``
        (ArduPlane's airspeed loop is first order and slow to start, not a ramp), and
        ``EXTERNAL_HEADROOM_M_S`` under its top speed (identified, else V_max), so that
        it can always catch up with its plan, ``EXTERNAL_FLOOR_HEADROOM_M_S`` above the
        lowest command so that it can always be slowed to its plan, no faster on its
        transit link than it turns comfortably, and merging ``EXTERNAL_TIMING_S`` of
        main-lane travel further from the main-lane vehicles. A rate not identified yet
        is taken as ``EXTERNAL_UNKNOWN_ACCEL_M_S2``. A profile it cannot fly is not
        chosen."""
        cfg = self._planner_for_links()
        if not plan.autopilot:
            return cfg
        accel = self._accel.get(plan.sysid, EXTERNAL_UNKNOWN_ACCEL_M_S2)
        a = max(EXTERNAL_ACCEL_SHARE * accel, 0.2)
        if a < cfg.accel_m_s2:
            cfg = replace(cfg, accel_m_s2=a, approach_accel_m_s2=min(a, cfg.approach_accel_m_s2))
        top = self.top_speed_m_s(plan.sysid) - EXTERNAL_HEADROOM_M_S
        # And no faster than it turns the transit link comfortably: its identified
        # lateral-acceleration ratio times its bank limit, ``EXTERNAL_LINK_TURN_SHARE``
        # of it (a link flown at the limit is flown wide).
        turn = EXTERNAL_LINK_TURN_SHARE * self.gains.accel_max_m_s2
        ratio = min(self._lat_ratio.get(plan.sysid, 1.0), 1.0)
        v_link = math.sqrt(turn * ratio * self.design.params.transit_link_radius_m)
        top = min(top, v_link + PLAN_HEADROOM_M_S)
        margin = EXTERNAL_TIMING_S * self.design.params.main_lane_speed_m_s
        bottom = self.v_lo + EXTERNAL_FLOOR_HEADROOM_M_S
        return replace(cfg, top_speed_m_s=top, bottom_speed_m_s=bottom, merge_margin_m=margin)

    def _planner_for_links(self) -> PlannerConfig:
        """The planner, its spacing buffer widened for the fleet's links: a speed change
        that lands ``command_latency_s`` late, on a pair closing at up to the command
        range's speed difference, closes that much further than planned (faults draw
        126 of seed 1220, 30 % loss and 200 ms jitter each way: two leavers merging
        1 s apart closed at 11 m/s, each one's speed change late, 2.3 m under d_s
        against a 2 m buffer). On a clean link the planner is as configured."""
        latency = min(self.command_latency_s, COMMAND_LATENCY_MAX_S)
        if latency <= 0.0:
            return self.planner
        extra = latency * (self.v_hi - self.v_lo)
        return replace(self.planner, buffer_m=self.planner.buffer_m + extra)

    def _missed_pass(self, plan: VehiclePlan, prev_t_s: float, t_s: float) -> None:
        """A step came more than a frame after the last one: a requested pass of D
        between them had no decision (a free-running loop that fell behind)."""
        if plan.request_t_s is None or plan.slot is None:
            return
        half = self.frame_s / 2.0
        t_pass = self.slots.next_pass_of_d(plan.slot, prev_t_s + half)
        if t_pass >= t_s - half or t_pass < plan.request_t_s - 1e-9:
            return
        plan.last_pass_decided_t_s = t_pass
        self._event(
            t_s,
            plan.sysid,
            "decision_window_missed",
            pass_t_s=round(t_pass, 2),
            gap_s=round(t_s - prev_t_s, 3),
        )

    def _maybe_decide(self, plan: VehiclePlan, t_s: float, fleet: dict[int, Estimate]) -> None:
        if plan.request_t_s is None or plan.slot is None:
            return
        half = self.frame_s / 2.0
        t_pass = self.slots.next_pass_of_d(plan.slot, t_s - half)
        if t_pass > t_s + half or t_pass < plan.request_t_s - 1e-9:
            return
        if (
            plan.last_pass_decided_t_s is not None
            and abs(t_pass - plan.last_pass_decided_t_s) < 1e-6
        ):
            return
        plan.last_pass_decided_t_s = t_pass
        unknown = [sid for sid in self.plans if sid not in fleet or fleet[sid].lost]
        if unknown:
            shown = ", ".join(str(sid) for sid in unknown[:5]) + (
                " ..." if len(unknown) > 5 else ""
            )
            self._defer(
                plan,
                t_pass,
                f"no current estimate of {len(unknown)} vehicle(s) ({shown}): a plan that "
                f"leaves one out is not verified against it",
            )
            return
        joining = [sid for sid, q in self.plans.items() if q.phase is JOIN]
        if joining:
            shown = ", ".join(str(sid) for sid in joining[:5])
            self._defer(
                plan,
                t_pass,
                f"vehicle(s) {shown} still joining their lanes: a plan is not verified "
                f"against a vehicle that is not on its lane yet",
            )
            return
        since = plan.loiter_since_t_s
        if plan.autopilot and (since is None or t_pass - since < EXTERNAL_DECIDE_SETTLE_S):
            where = (
                "not yet in its slot"
                if since is None
                else f"in its slot for {t_pass - since:.1f} s"
            )
            self._defer(
                plan,
                t_pass,
                f"{where}: a vehicle on a real autopilot's airframe is planned once it has "
                f"held its slot (within {IN_SLOT_ALONG_M:g} m along, {IN_SLOT_CROSS_M:g} m "
                f"across and {IN_SLOT_SPEED_M_S:g} m/s of the slot speed) for "
                f"{EXTERNAL_DECIDE_SETTLE_S:g} s, so that its plan starts true",
            )
            return
        est = fleet[plan.sysid]
        x, y = est.at(t_pass)
        along = self.slots.along_track_error_m(plan.slot, t_pass, x, y)
        across = math.hypot(x, y) - self.design.loiter_radius_m
        if abs(along) > DECIDE_ALONG_TOL_M or abs(across) > DECIDE_ACROSS_TOL_M:
            self._defer(
                plan,
                t_pass,
                f"off its slot at D by {along:+.1f} m along and {across:+.1f} m across "
                f"(more than {DECIDE_ALONG_TOL_M:g} m along or {DECIDE_ACROSS_TOL_M:g} m "
                f"across): a plan from there would not be true",
            )
            return
        planner = self._planner_for(plan)
        decision = plan_in_fleet(
            self.corridor,
            self._plan_state(plan, fleet, t_pass),
            plan.sysid,
            fleet[plan.sysid].speed_m_s,
            planner,
            outgoing_s_m=along,
        )
        self._decisions.append(decision)
        if decision.kind is Kind.DEFER:
            self._event(t_pass, plan.sysid, "deferred", reason=decision.reason)
            return
        plan.decision = decision
        assert decision.profile is not None
        assert decision.merge_t_s is not None
        flown = with_merge_transition(
            decision.profile, self.design.params.main_lane_speed_m_s, planner.accel_m_s2
        )
        plan.committed = Leaver(
            plan.sysid, flown, decision.t_s, decision.merge_t_s, decision.start_s_m
        )
        plan.keep_until_t_s = t_pass + flown.duration_s + PLAN_KEEP_S
        plan.phase = OUTGOING
        plan.out_segment, plan.out_s_m, plan.out_s_t_s = 0, 0.0, t_pass
        plan.request_t_s = None
        self._event(t_pass, plan.sysid, "left_loiter", kind=decision.kind.value)
        if decision.room is not None and decision.merge_t_s is not None:
            self.rooms.append((decision.room, decision.merge_t_s))

    def _defer(self, plan: VehiclePlan, t_pass: float, reason: str) -> None:
        """No plan at this pass of D; the next pass is the next chance."""
        self._decisions.append(
            Decision(
                plan.sysid,
                t_pass,
                Kind.DEFER,
                reason=reason,
                next_attempt_s=t_pass + self.design.lap_time_s,
            )
        )
        self._event(t_pass, plan.sysid, "deferred", reason=reason)

    def _plan_state(self, out: VehiclePlan, fleet: dict[int, Estimate], t_pass: float) -> PlanState:
        """The fleet plan at ``t_pass`` without ``out``: the main lane with its last
        commands and the running rooms, the leavers on their committed profiles, the
        loiter UAVs in their slots."""
        p = self.design.params
        v_m = p.main_lane_speed_m_s
        main: list[MainVehicle] = []
        leavers: list[Leaver] = []
        diverters: list[Diverter] = []
        others: list[RouteVehicle] = []
        loiter = self.corridor.loiter_route()
        for sid, est in fleet.items():
            plan = self.plans[sid]
            if plan is out or est.lost:
                continue
            x, y = est.at(t_pass)
            if plan.phase is MAIN:
                cmd = self.last_main_cmd.get(sid, v_m)
                main.append(MainVehicle(sid, self.corridor.upstream_of_q_m(x), est.speed_m_s, cmd))
            elif plan.phase is JOIN:
                continue  # not on a lane yet; nothing to predict it by
            elif plan.phase is OUTGOING and plan.committed is not None:
                leavers.append(plan.committed)
            elif plan.phase is INCOMING and plan.incoming is not None:
                diverters.append(plan.incoming)
            else:
                s = (math.atan2(y, x) % (2 * math.pi)) * self.design.loiter_radius_m
                others.append(RouteVehicle(sid, loiter, s, p.slot_speed_m_s))
        rooms = tuple(RunningRoom(room, until) for room, until in self.rooms if until > t_pass)
        return PlanState(
            t_pass, tuple(main), tuple(leavers), tuple(others), rooms, tuple(diverters)
        )

    # -- outgoing branch ---------------------------------------------------------------
    def _outgoing(
        self, plan: VehiclePlan, est: Estimate, t_s: float, x: float, y: float
    ) -> tuple[CourseCommand, float, float]:
        """(course, speed, acceleration for the speed change)."""
        route = self.corridor.outgoing_route()
        offsets = route.offsets_m
        seg = route.segments[plan.out_segment]
        s = offsets[plan.out_segment] + seg.project(x, y).along_m
        marks = (self.corridor.outgoing_lane_m, self.corridor.outgoing_path_m)
        names = ("entered_transit_link", "merged")
        for mark, name in zip(marks, names, strict=True):
            if plan.out_s_m < mark <= s:
                frac = (mark - plan.out_s_m) / max(s - plan.out_s_m, 1e-9)
                t_cross = plan.out_s_t_s + frac * (t_s - plan.out_s_t_s)
                if name == "merged":
                    plan.merge_pending = True
                    self._merge_check(plan, est, t_cross, y)
                else:
                    self._event(t_cross, plan.sysid, name)
        plan.out_s_m, plan.out_s_t_s = s, t_s
        while plan.out_segment < len(route.segments) - 1 and s >= offsets[plan.out_segment + 1]:
            plan.out_segment += 1
        if s >= self.corridor.outgoing_path_m:
            plan.phase = MAIN
            return (
                self._follow(plan.sysid, Lane.MAIN, x, y, est),
                self._keep_to_plan(plan, t_s, s),
                0.0,
            )
        speed = self._keep_to_plan(plan, t_s, s)
        seg = route.segments[plan.out_segment]
        return self._follow_on_plan(plan.sysid, seg, x, y, est, speed), speed, 0.0

    def _follow_on_plan(
        self, sid: int, seg: Segment, x: float, y: float, est: Estimate, speed: float
    ) -> CourseCommand:
        """Follow ``seg`` while plan keeping commands ``speed``: on an arc while the speed
        changes, the feed-forward V^2/R is for the speed the vehicle will have halfway
        through the frame, not the one it had."""
        step = 0.5 * self.planner.accel_m_s2 * self.frame_s
        v_ff = min(max(speed, est.speed_m_s - step), est.speed_m_s + step)
        return self._follow(sid, seg, x, y, est, ff_speed_m_s=v_ff)

    def _merge_check(self, plan: VehiclePlan, est: Estimate, t_s: float, y_m: float) -> None:
        """A leaver past Q has merged once it is on the main lane: within
        ``MERGE_CROSS_TOL_M`` of it and ``MERGE_HEADING_TOL_DEG`` of its course. The
        event carries its cross-track and heading errors at that moment."""
        cross = y_m - self.corridor.main_lane_y_m
        heading = math.degrees(wrap_pi(est.course_rad))
        if abs(cross) > MERGE_CROSS_TOL_M or abs(heading) > MERGE_HEADING_TOL_DEG:
            return
        plan.merge_pending = False
        detail: dict[str, Any] = {}
        if plan.decision is not None and plan.decision.merge_t_s:
            detail["planned_t_s"] = round(plan.decision.merge_t_s, 3)
        detail["cross_track_m"] = round(cross, 2)
        detail["heading_error_deg"] = round(heading, 1)
        self._event(t_s, plan.sysid, "merged", **detail)

    def _keep_to_plan(self, plan: VehiclePlan, t_s: float, s_m: float) -> float:
        """Plan keeping: the plan's speed half a frame ahead (the command holds for the
        frame), plus ``PLAN_GAIN_1_S`` times the along-track error to the plan's
        position, at most ``PLAN_CORRECTION_M_S``, within the limits (a leaver's plan,
        or a diverter's)."""
        c: Leaver | Diverter | None = plan.incoming if plan.phase is INCOMING else plan.committed
        assert c is not None
        tau = t_s - c.start_t_s
        s_plan = c.s_at_s(tau)
        v_plan = float(c.profile.speed_at(np.array(tau + self.frame_s / 2.0)))
        error = s_plan - s_m
        if abs(error) > OFF_PLAN_M and not plan.off_plan:
            plan.off_plan = True
            self._event(t_s, plan.sysid, "off_plan", behind_m=round(error, 2))
        elif plan.off_plan and abs(error) < 0.5 * OFF_PLAN_M:
            plan.off_plan = False
            self._event(t_s, plan.sysid, "on_plan", behind_m=round(error, 2))
        cap = self._plan_correction_m_s
        fix = min(max(PLAN_GAIN_1_S * error, -cap), cap)
        return min(max(v_plan + fix, self.v_lo), self.v_hi)

    # -- incoming diversion -----------------------------------------------------------
    def free_slots(self) -> list[int]:
        """Slots no loiter vehicle holds (in it, joining it, or diverted into it)."""
        held = {
            q.slot
            for q in self.plans.values()
            if q.lane == "loiter" and q.phase in (JOIN, LOITER, INCOMING) and q.slot is not None
        }
        return [k for k in range(self.slots.count) if k not in held]

    def divert(self, sid: int, t_s: float, fleet: dict[int, Estimate]) -> DivertDecision:
        """Divert main-lane vehicle ``sid`` into a free slot now (between steps, from
        the fleet's last estimates): committed when a plan is clear, else the reason.
        The decision is reported as an event with the next step."""
        plan = self.plans[sid]
        p = self.design.params

        def refuse(reason: str) -> DivertDecision:
            d = DivertDecision(sid, t_s, False, reason)
            self._carried.append(Event(t_s, sid, "divert_refused", {"reason": reason}))
            return d

        if plan.phase is not MAIN:
            return refuse(
                f"vehicle {sid} is not flying the main lane (phase {plan.phase.value}): only "
                f"a main-lane UAV can be diverted into the loiter"
            )
        est = fleet.get(sid)
        if est is None or est.lost or not est.commandable:
            return refuse(f"no current estimate of vehicle {sid} (not heard, or link lost)")
        unknown = [k for k in self.plans if k not in fleet or fleet[k].lost]
        if unknown:
            return refuse(
                f"no current estimate of vehicle(s) {', '.join(map(str, unknown[:5]))}: a "
                f"plan that leaves one out is not verified against it"
            )
        joining = [k for k, q in self.plans.items() if q.phase is JOIN]
        if joining:
            return refuse(
                f"vehicle(s) {', '.join(map(str, joining[:5]))} still joining their lanes: "
                f"a plan is not verified against a vehicle that is not on its lane yet"
            )
        for room, until in self.rooms:
            if until > t_s and sid in (*room.ahead_ids, *room.behind_ids):
                return refuse(
                    f"vehicle {sid} is making room for a reinsertion until t = {until:.1f} s "
                    f"(its speed is Algorithm 2's): ask again after"
                )
        x, _ = est.at(t_s)
        me = MainVehicle(
            sid,
            self.corridor.upstream_of_q_m(x),
            est.speed_m_s,
            self.last_main_cmd.get(sid, p.main_lane_speed_m_s),
        )
        state = self._plan_state(plan, fleet, t_s)
        state = replace(state, main=(*state.main, me))
        planner = self._planner_for(plan)
        decision = plan_diversion(
            self.corridor,
            self.slots,
            state,
            me,
            self.free_slots(),
            v_lo_m_s=self.v_lo,
            v_hi_m_s=min(self.v_hi, self.top_speed_m_s(sid)) - PLAN_HEADROOM_M_S,
            accel_m_s2=planner.accel_m_s2,
            buffer_m=planner.buffer_m,
            dt_s=planner.dt_s,
        )
        if not decision.accepted or decision.diverter is None:
            self._carried.append(Event(t_s, sid, "divert_refused", {"reason": decision.reason}))
            return decision
        d = decision.diverter
        plan.phase = INCOMING
        plan.lane = "loiter"
        plan.slot = d.slot
        plan.incoming = d
        plan.out_segment, plan.out_s_m, plan.out_s_t_s = 0, 0.0, t_s
        plan.off_plan = False
        plan.keep_until_t_s = -math.inf
        detail: dict[str, Any] = {
            "slot": d.slot,
            "leave_main_t_s": round(decision.leave_main_t_s or 0.0, 2),
            "enter_loiter_t_s": round(d.arrive_t_s, 2),
            "cruise_m_s": round(decision.cruise_m_s or 0.0, 2),
        }
        if decision.predicted is not None:
            detail["predicted_min_separation"] = decision.predicted.to_json()
        self._carried.append(Event(t_s, sid, "diverted", detail))
        return decision

    def _scripted_divert(self, plan: VehiclePlan, t_s: float, fleet: dict[int, Estimate]) -> None:
        """A scenario's diversion: planned now, or tried again in ``DIVERT_RETRY_S``
        until the vehicle is too close to E (then given up, with the reason)."""
        if plan.phase is not MAIN:
            plan.divert_t_s = None
            return
        d = self.divert(plan.sysid, t_s, fleet)
        if d.accepted or d.reason != plan.divert_reason:
            self._events.extend(self._carried)  # within a step: reported with it
        plan.divert_reason = d.reason  # a retry refused for the same reason is not repeated
        self._carried = []
        if d.accepted or d.too_late:
            plan.divert_t_s = None
        else:
            plan.divert_t_s = t_s + DIVERT_RETRY_S

    def _incoming(
        self, plan: VehiclePlan, est: Estimate, t_s: float, x: float, y: float
    ) -> tuple[CourseCommand, float]:
        """A diverted vehicle: along the main lane to E, E -> C -> I on its plan, then
        into its slot on the loiter circle."""
        d = plan.incoming
        assert d is not None and plan.slot is not None
        route = d.route
        offsets = route.offsets_m
        seg = route.segments[plan.out_segment]
        s = offsets[plan.out_segment] + seg.project(x, y).along_m
        if plan.out_s_m < d.leave_main_m <= s:
            self._event(t_s, plan.sysid, "left_main_lane")
        plan.out_s_m, plan.out_s_t_s = s, t_s
        while plan.out_segment < 2 and s >= offsets[plan.out_segment + 1]:
            plan.out_segment += 1
        if s >= d.entry_m:
            err = self.slots.along_track_error_m(plan.slot, t_s, x, y)
            self._event(
                t_s,
                plan.sysid,
                "entered_loiter",
                slot=plan.slot,
                planned_t_s=round(d.arrive_t_s, 3),
                along_error_m=round(err, 2),
                cross_track_m=round(math.hypot(x, y) - self.design.loiter_radius_m, 2),
            )
            plan.phase = LOITER
            plan.incoming = None
            plan.loiter_since_t_s = plan.in_slot_near_t_s = None
            plan.slot_int_m_s = 0.0
            plan.tracking = None
            return self._loiter(plan, est, t_s, x, y)
        speed = self._keep_to_plan(plan, t_s, s)
        seg = route.segments[plan.out_segment]
        return self._follow_on_plan(plan.sysid, seg, x, y, est, speed), speed

    # -- making room -------------------------------------------------------------------
    def _merging(self, t_s: float, fleet: dict[int, Estimate]) -> dict[int, tuple[Estimate, float]]:
        """Leavers on their transit link more than ``GUARD_LATE_M`` behind their plans,
        each as the main-lane vehicle it will be: at its path length still to fly short
        of Q, at its speed, with its last speed command. The main-lane UAVs behind its
        merge point follow it under the guard before it is there (a late leaver slows
        them, rather than merging short). A leaver on its plan is left out: its plan
        was verified in 2-D against them, and its 1-D image on a curved link is closer
        than it is."""
        out: dict[int, tuple[Estimate, float]] = {}
        link_m, path_m = self.corridor.outgoing_lane_m, self.corridor.outgoing_path_m
        q_x, lane_y = self.corridor.Q[0], self.corridor.main_lane_y_m
        for sid, est in fleet.items():
            plan = self.plans[sid]
            c = plan.committed
            if plan.phase is not OUTGOING or plan.out_s_m < link_m or est.lost or c is None:
                continue
            tau_s = plan.out_s_t_s - c.start_t_s
            late_m = c.s_at_s(tau_s) - plan.out_s_m
            if late_m < GUARD_LATE_M:
                # Slower than its plan (a speed-up it lags, its commands late or lost),
                # it falls further behind: as late as it will be at that deficit by the
                # time a cap could take hold (faults draw 19: seen 0.5 s sooner).
                dt = PLAN_SPEED_DT_S
                plan_m_s = (c.s_at_s(tau_s + dt) - c.s_at_s(tau_s)) / dt
                ahead_s = t_s - plan.out_s_t_s + GUARD_LATE_AHEAD_S
                late_m += max(plan_m_s - est.speed_m_s, 0.0) * ahead_s
            if late_m < GUARD_LATE_M:
                continue
            x = q_x - (path_m - plan.out_s_m) + est.speed_m_s * (t_s - plan.out_s_t_s)
            told = self._last_setpoint.get(sid)
            aim = told.speed_m_s if told is not None else est.speed_m_s
            out[sid] = (Estimate(t_s, x, lane_y, est.speed_m_s, 0.0), aim)
        return out

    def _spacing_guard(
        self,
        t_s: float,
        fleet: dict[int, Estimate],
        main: list[int],
        out: dict[int, float],
        merging: dict[int, tuple[Estimate, float]] | None = None,
        room_led: frozenset[int] = frozenset(),
    ) -> set[int]:
        """The safety net under every plan: no main-lane UAV closes on the one ahead
        faster than it could stop closing before ``GUARD_FLOOR_M`` above d_s (braking at
        ``GUARD_DECEL_SHARE`` of its identified acceleration). Inactive while plans hold;
        it acts when a vehicle is off its plan (commands late or lost, a slow leader).

        It is worked front to back, so a leader's cap this frame is its follower's
        premise, and it allows for delay: the leader is taken to have slowed since its
        last fix toward its commanded speed at the planner's rate (the fastest it can
        slow), and the follower to hold its speed for ``GUARD_LATENCY_S`` plus its fix's
        age before a cap takes hold; a leader above V_m may come back to V_m at any
        time, so the follower must be able to follow it down. A leader under the guard
        is taken down to its own leader's end speed, not to its cap of this frame (a
        train slows as one: each follower knows how far its leader will go).

        A leader in ``room_led`` (slowing under Algorithm 2 behind an insertion, on the
        room's commands) keeps its distance to the vehicle behind it itself: it comes
        back to V_m as that room runs out, and the plan that started the room was
        verified with it doing so. Its follower is not capped for it unless the gap is
        already under the floor (the room-making has failed). Capping it anyway
        would be a second law on the same gap: the leader counts on its follower
        getting back to V_m, the guard holds the follower back for the leader, and the
        two slow each other down, off every plan, into the traffic behind (traffic
        draw 1502). The guarded vehicles' commands are capped in ``out``."""
        ests = {sid: fleet[sid] for sid in main}
        cmds = dict(out)
        for sid, (est, aim) in (merging or {}).items():
            ests[sid], cmds[sid] = est, aim
        x = {sid: est.at(t_s)[0] for sid, est in ests.items()}
        ahead = sorted(ests, key=lambda sid: -x[sid])
        guarded: set[int] = set()
        rows = len(ahead)
        if rows >= 2:
            lane = [ests[sid] for sid in ahead]
            # (A dict's get with a default is quicker mapped than in a comprehension.)
            told = list(map(self._last_setpoint.get, ahead, repeat(_NO_SETPOINT)))
            columns = (
                [x[sid] for sid in ahead],
                [est.t_s for est in lane],
                [est.speed_m_s for est in lane],
                [est.lost for est in lane],
                [cmds[sid] for sid in ahead],
                list(map(out.get, ahead, repeat(math.nan))),
                [sid in out for sid in ahead],
                [sp.speed_m_s for sp in told],  # NaN: no setpoint yet
                list(map(self._accel.get, ahead, repeat(1e9))),
                [sid in room_led for sid in ahead],
            )
            scalars = (
                t_s,
                self.design.params.safety_distance_m + GUARD_FLOOR_M,
                self.design.params.main_lane_speed_m_s,
                self.planner.accel_m_s2,
                GUARD_LATENCY_S + self.frame_s,
                GUARD_DECEL_SHARE,
                GUARD_GAIN_1_S,
                GUARD_SLACK_M_S,
                self.v_lo,
                2.0,
            )
            out_m_s: Any = columns[5]
            is_guarded: Any = [False] * rows
            gap_m: Any = [0.0] * rows
            if rows < GUARD_COMPILED_MIN:
                guard_pass_py(*columns, *scalars, [math.nan] * rows, is_guarded, gap_m)
            else:  # the same pass compiled, on arrays (``bridge.guidance.spacing``)
                # (Each made with its dtype given: np.array finds it out element by
                # element, 2-4 times as long; the flags through bytes, as fast again.)
                arrays = [
                    np.array(c, np.float64)
                    if k
                    else np.frombuffer(bytearray(cast(list[bool], c)), np.bool_)
                    for c, k in zip(columns, _GUARD_FLOAT_COLUMNS, strict=True)
                ]
                out_m_s = arrays[5]
                is_guarded = np.zeros(rows, dtype=np.bool_)
                gap_m = np.zeros(rows)
                guard_pass(*arrays, *scalars, np.full(rows, math.nan), is_guarded, gap_m)
            for k in [k for k in range(rows) if is_guarded[k]]:
                sid = ahead[k]
                out[sid] = float(out_m_s[k])
                guarded.add(sid)
                if sid not in self._guarded:
                    leader = ahead[k - 1]
                    self._event(
                        t_s, sid, "spacing_guard", ahead=leader, gap_m=round(float(gap_m[k]), 2)
                    )
        self._guarded = guarded
        return guarded

    def _trimmed(self, plan: VehiclePlan, est: Estimate, t_s: float, cmd: float) -> float:
        """An autopilot holds its airspeed with a bias (ArduPlane SITL flies about
        0.5 m/s over a 25 m/s command): on the main lane, where nothing else closes the
        loop, an external vehicle's command is trimmed by the integral of its speed
        error, once the command has held ``TRIM_STEADY_S`` with the speed within
        ``TRIM_BAND_M_S`` of it (at most ``TRIM_MAX_M_S``). Integrating the lag of a speed
        change instead wound the trim up to its limit: a plane that had lagged 13 s
        behind a V_max command was then told V_m + 2 m/s, over the guard's cap for it
        (ArduPlane airframe campaign draw 15, 1.7 m under d_s)."""
        if plan.trim_for_m_s != cmd or abs(cmd - est.speed_m_s) > TRIM_BAND_M_S:
            plan.trim_for_m_s, plan.trim_since_t_s = cmd, t_s
        elif t_s - plan.trim_since_t_s >= TRIM_STEADY_S:
            plan.speed_trim_m_s += TRIM_GAIN_1_S * (cmd - est.speed_m_s) * self.frame_s
            plan.speed_trim_m_s = min(max(plan.speed_trim_m_s, -TRIM_MAX_M_S), TRIM_MAX_M_S)
        return min(max(cmd + plan.speed_trim_m_s, self.v_lo), self.v_hi)

    def _longitudinal_accel(self, sid: int, est: Estimate) -> float:
        """Each vehicle's speed-change rate, identified from its fixes while its speed
        is well off its command (the autopilot then changes it at its limit). A vehicle
        told to go faster that no longer speeds up is at its top speed (full throttle
        below AIRSPEED_MAX: ArduPlane SITL's default airframe tops out at 32.7 m/s):
        that is identified instead, and is no sample of its acceleration."""
        accel = self._accel.get(sid, self.planner.accel_m_s2)
        last = self._last_speed.get(sid)
        if last is not None and est.t_s == last[0]:
            return accel  # no new fix
        self._last_speed[sid] = (est.t_s, est.speed_m_s)
        prev = self._last_setpoint.get(sid)
        if last is None or prev is None or not 0.0 < est.t_s - last[0] <= 0.5:
            return accel
        short = prev.speed_m_s - est.speed_m_s
        since = self._faster_since.get(sid)
        if short <= 1.5:
            if since is not None:
                del self._faster_since[sid]
        elif since is None:
            since = self._faster_since[sid] = est.t_s
        if abs(short) > 1.5:
            rate = (est.speed_m_s - last[1]) / (est.t_s - last[0])
            if short > 0.0 and rate < TOP_SPEED_RATE_M_S2:
                assert since is not None
                if est.t_s - since >= TOP_SPEED_HOLD_S:
                    top = self._top_speed.get(sid)
                    if top is None or est.speed_m_s > top:
                        self._top_speed[sid] = est.speed_m_s
                return accel
            accel += ACCEL_GAIN * (min(abs(rate), self.planner.accel_m_s2) - accel)
            self._accel[sid] = accel
        return accel

    def top_speed_m_s(self, sid: int) -> float:
        """The fastest a vehicle flies: its identified top speed, else the command
        limit."""
        top = self._top_speed.get(sid)
        return self.v_hi if top is None else min(top, self.v_hi)

    def _main_lane_speeds(self, t_s: float, fleet: dict[int, Estimate]) -> dict[int, float]:
        p = self.design.params
        v_m = p.main_lane_speed_m_s
        main = [sid for sid in fleet if self.plans[sid].phase is MAIN]
        out = {sid: v_m for sid in main}
        self.rooms = [(room, until) for room, until in self.rooms if t_s < until]
        if main and self.rooms:
            ids = np.array(main, dtype=np.int64)
            d = np.array([self.corridor.upstream_of_q_m(fleet[sid].at(t_s)[0]) for sid in main])
            speeds = np.array([fleet[sid].speed_m_s for sid in main])
            prev = np.array([self.last_main_cmd.get(sid, v_m) for sid in main])
            for room, _ in self.rooms:
                cmds = making_room_speeds(room, t_s, ids, d, speeds, prev)
                for k, sid in enumerate(main):
                    if sid in room.ahead_ids or sid in room.behind_ids:
                        out[sid] = float(cmds[k])
        length, q_x = self.corridor.outgoing_path_m, self.corridor.Q[0]
        kept = set()
        for sid in main:
            plan = self.plans[sid]
            if t_s < plan.keep_until_t_s and plan.committed is not None:
                kept.add(sid)
                out[sid] = self._keep_to_plan(plan, t_s, length + fleet[sid].at(t_s)[0] - q_x)
        # A real autopilot's airframe is left out: it flies the room's commands late (its
        # speed lags them), and its follower, as slow to change speed, cannot wait for
        # the floor (ArduPlane airframe, campaign draw 10: the follower back at V_m
        # behind a leader still at V_min, capped at the floor and 1 m under d_s).
        room_led = frozenset(
            sid
            for room, _ in self.rooms
            for sid in room.behind_ids
            if sid in out and sid not in kept and not self.plans[sid].autopilot
        )
        guarded = self._spacing_guard(t_s, fleet, main, out, self._merging(t_s, fleet), room_led)
        # The speeds above are what each vehicle is to fly, the guard's caps among
        # them: an external vehicle's command is trimmed for its autopilot's bias last
        # (trimmed before the guard, a plane flying 0.5 m/s over its cap settled 1-2 m
        # under the guard's floor, 1.1 m under d_s in a two-plane ArduPlane SITL run).
        # (One pass: each vehicle's trim is its own; the guard above capped only
        # main-lane vehicles, so ``out`` holds ``main``, in its order.)
        plans = self.plans
        for sid in main:
            plan = plans[sid]
            if plan.autopilot and sid not in kept:
                out[sid] = self._trimmed(plan, fleet[sid], t_s, out[sid])
            if sid in kept or sid in guarded:
                continue
            v = out[sid]
            before = self.last_main_cmd.get(sid, v_m)
            if v == before:
                continue
            band = _band(v, self.v_lo, v_m, self.v_hi)
            if band != _band(before, self.v_lo, v_m, self.v_hi):
                self._event(t_s, sid, "speed_command", speed_m_s=round(v, 2), to=band)
            self.last_main_cmd[sid] = v
        return out
