"""The ground station: the thin loop around the edge and the fleet-guidance step.

    transports -> frame reader -> Decoder (typed values) -> vehicle link state
    -> FleetGuidance.step -> Commander (43000/43002 on change and keep-alive) -> transports

Per vehicle it keeps what the link says (discovery, mode, parameters, last heard, lost)
apart from what the guidance plans. It checks an ArduPlane's AIRSPEED_MIN/MAX against
the corridor, asks an external vehicle for GUIDED as it joins, reports one that leaves
GUIDED, declares a vehicle lost after ``LOST_AFTER_S`` of silence, and keeps the
separation estimate. Guidance runs in frames of scenario time: in lockstep one per
TIMESYNC marker from the simulator (answered once the frame's commands are out),
otherwise whenever the pacer's scenario time reaches the next frame. The clock is
injected; the vehicles' messages come either from MAVLink links (``run``) or straight
from a caller (``deliver``, for an in-process loop).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import sys
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from itertools import chain
from typing import Any, Protocol, TextIO

import numpy as np

from bridge.clock import Clock, Pacer, WallClock
from bridge.edge import (
    ACK_MSG_ID,
    CMD_HEADING,
    CMD_SET_MESSAGE_INTERVAL,
    FIX_MSG_ID,
    FIX_ROWS,
    MODE_GUIDED,
    UNREAD_STREAMS,
    Ack,
    Commander,
    Decoder,
    Fix,
    FrameMarker,
    Heartbeat,
    Inbound,
    ParamValue,
    Refusal,
    StatusText,
    frame_answer,
    gcs_heartbeat,
    message_interval,
    param_request,
    release_heading,
    set_mode_guided,
)
from bridge.guidance import main_lane, spacing
from bridge.guidance.fleet import Estimate, Event, FleetGuidance, Phase, VehiclePlan
from bridge.guidance.path_following import FollowerGains
from bridge.guidance.planner import Decision, warm_up
from bridge.links import Link, LinkError
from bridge.scenario import Scenario
from bridge.separation import MinSeparation, SeparationMonitor
from mavcodec import Frame, Rows, scan
from mavcodec.signing import SigningKey
from sim.profiles import ARDUPLANE_PROFILE
from transport import LOCKSTEP_SPIN_S, Poller, Transport
from transport.faults import FaultSpec, FaultyTransport, with_faults
from units import G_M_S2, wrap_pi

LOST_AFTER_S = 3.0
RELEASE_WAIT_S = 3.0
RELEASE_RETRY_S = 0.5
MARKER_LEAD_FRAMES = 1.5
"""A TIMESYNC frame marker more than this many frames past the last one is refused."""
CLOCK_CREEP = 2e-3
"""Free-running: how fast (s per s) a vehicle's clock offset estimate may rise without a
sample that shows it (clock drift); a quicker sample resets it at once."""
CLOCK_RESET_S = 5.0
"""A vehicle clock that jumps back by more than this (a reboot) restarts its offset."""
FIX_AHEAD_S = 1.0
"""Lockstep: a fix stamped more than this past the last frame is refused."""
DRAIN_ROUNDS = 8
"""Reads of every link per lockstep frame before the frame is stepped regardless (a
flood cannot stall the loop; what is left is read in the next frame)."""
FIX_PAYLOAD_BYTES = FIX_ROWS.itemsize
"""A GLOBAL_POSITION_INT payload at full length."""
FIX_BATCH_MIN = 8
"""The shortest run of position fixes converted in one batch (``Decoder.fix_payloads``):
below it the batch's numpy set-up costs more than it saves (one vehicle a port, as in
the paper's cases, brings its fixes one at a time; a Case 1 frame's seven on one port
were read 6 us faster one at a time than in a batch, in the lockstep loop); the values
are the same either way."""
PARAM_NAMES = ("AIRSPEED_MIN", "AIRSPEED_MAX", "ROLL_LIMIT_DEG")
STALL_ABORT_S = 120.0
"""Lockstep: wall seconds without a frame marker after which the station gives up (a
simulator stuck, or cut off from the station: every datagram to it lost). Its first
frame's compile takes seconds; a marker is asked for again every 0.5 s."""
STALL_WARN_S = 5.0
"""Lockstep: wall seconds without a frame marker before the station says what it is
waiting for (then every ``STALL_WARN_S`` more); a simulator waiting for its ground
station says so on its side too."""


class ServiceAbort(RuntimeError):
    """Something the run cannot go on with (a vehicle's limits do not fit the corridor)."""


class Uplink(Protocol):
    """Where a vehicle's outgoing messages go (a MAVLink link, or a simulator in-process)."""

    def send(self, sysid: int, msg: Any) -> None: ...


@dataclass
class LinkState:
    """What the link says of one vehicle."""

    sysid: int
    external: bool
    profile: str
    """'sim', 'arduplane' or 'auto' (from its first HEARTBEAT)."""
    discovered: bool = False
    mode: int | None = None
    last_heard_t_s: float | None = None
    lost: bool = False
    lost_t_s: float = 0.0
    fix: Fix | None = None
    clock_offset_s: float | None = None
    """Free-running: scenario time minus the vehicle's clock, the smallest seen."""
    clock_offset_t_s: float = 0.0
    turn_rate_rad_s: float = 0.0
    """From the last two fixes (counter-clockwise)."""
    future_fixes: int = 0
    """Fixes stamped ahead of the station's clock (corrupt or forged): dropped."""
    stale_fixes: int = 0
    """Fixes older than the last one (reordered or duplicated on the way): dropped."""
    params: dict[str, float] = field(default_factory=dict)
    params_checked: bool = False
    param_request_t_s: float = -math.inf
    """On the station's clock."""
    mode_request_t_s: float = -math.inf
    paused: bool = False


@dataclass
class Report:
    """Everything the station records for the results: one value, written once."""

    events: list[Event] = field(default_factory=list)
    decisions: list[Decision] = field(default_factory=list)
    refusals: list[Refusal] = field(default_factory=list)
    separation_estimate: SeparationMonitor = field(default_factory=SeparationMonitor)
    history: list[tuple[float, int, float, float, float]] = field(default_factory=list)
    """External vehicles' estimated states (no truth for them): t, id, x, y, speed."""
    commands_sent: int = 0
    markers_refused: int = 0
    """TIMESYNC frame markers refused: not from the simulator's first vehicle, not
    monotonic, or more than a frame ahead."""

    @property
    def min_separation_estimate(self) -> MinSeparation | None:
        return self.separation_estimate.minimum


class Station:
    def __init__(
        self,
        scenario: Scenario,
        uplink: Uplink,
        *,
        frame_s: float = 0.1,
        lockstep: bool = True,
        speedup: float = 1.0,
        clock: Clock | None = None,
        log: TextIO | None = None,
        trim_telemetry: bool = False,
    ) -> None:
        """``trim_telemetry``: ask each simulated vehicle, once discovered, to stop the
        streams the station does not read (SET_MESSAGE_INTERVAL -1, ``UNREAD_STREAMS``),
        for a run where nobody else listens; external vehicles are never touched."""
        self.sc = scenario
        self.uplink = uplink
        self.trim_telemetry = trim_telemetry
        self.frame_s = frame_s
        self.lockstep = lockstep
        self.speedup = speedup
        self.clock = clock or WallClock()
        self.pacer = Pacer(self.clock, frame_s, speedup)
        self.log = log or sys.stderr
        self.design = scenario.design
        self.decoder = Decoder(scenario.anchor)
        self.decoder.load_kernels()
        SeparationMonitor.load_kernels()
        spacing.load_kernels()
        main_lane.load_kernels()
        self.report = Report()
        self.keep_history = True
        """Record the external vehicles' estimated tracks (``Report.history``); a service
        that runs for days does not."""
        self.fleet: dict[int, Estimate] = {}
        """The last step's estimates (from each vehicle's last fix)."""
        self.t = 0.0
        self.steps = 0
        self.marker: int | None = None
        self.release_pending: set[int] | None = None
        """External vehicles sent the heading-hold release and not yet acknowledging it
        (None before the end)."""
        self.marker_repeat: int | None = None
        """The marker the simulator sent again (our answer lost, or late): answered
        again with its own value, once that frame has been stepped."""
        self.last_marker_ns: int | None = None
        self.marker_vehicle = scenario.simulated[0].id if scenario.simulated else None
        self._marker_refusals: set[str] = set()
        requests = {r.vehicle: r.reinsert_after_s for r in scenario.requests}
        diversions = {d.vehicle: d.divert_after_s for d in scenario.diversions}
        plans: list[VehiclePlan] = []
        self.links: dict[int, LinkState] = {}
        self.commanders: dict[int, Commander] = {}
        self._external_ids: list[int] = []
        """The external vehicles, in the links' order (their tracks are kept)."""
        for spec in scenario.vehicles:
            sid = spec.id
            profile = "sim" if spec.profile == "auto" and not spec.external else spec.profile
            self.links[sid] = LinkState(
                sid,
                spec.external,
                profile,
                # The built-in simulator starts every vehicle in GUIDED.
                mode=None if spec.external else MODE_GUIDED,
            )
            self.commanders[sid] = Commander(
                sid,
                scenario.anchor,
                self._sender(sid),
                self._refused,
                (scenario.design.params.speed_min_m_s, scenario.design.params.speed_max_m_s),
            )
            if spec.external:
                self._external_ids.append(sid)
            lane_phase = Phase.MAIN if spec.lane == "main" else Phase.LOITER
            plans.append(
                VehiclePlan(
                    sysid=sid,
                    phase=Phase.JOIN if spec.joins else lane_phase,
                    lane=spec.lane,
                    external=spec.external,
                    autopilot=spec.external or scenario.airframe != "sim",
                    slot=spec.slot,
                    slot_auto=spec.slot_auto,
                    x0_m=spec.x_m,
                    request_t_s=None if spec.joins else requests.get(sid),
                    request_after_s=requests.get(sid),
                    divert_t_s=diversions.get(sid),
                )
            )
        gains = FollowerGains(
            accel_max_m_s2=G_M_S2 * math.tan(math.radians(scenario.bank_limit_deg))
        )
        self.guidance = FleetGuidance(
            scenario.corridor, scenario.slots, scenario.planner, gains, plans, frame_s
        )

    def _sender(self, sid: int) -> Callable[[Any], None]:
        def send(msg: Any) -> None:
            self.uplink.send(sid, msg)

        return send

    # -- log and records ---------------------------------------------------------------
    def say(self, text: str) -> None:
        print(f"[gcs t={self.t:8.2f}s] {text}", file=self.log, flush=True)

    def _refused(self, r: Refusal) -> None:
        self.report.refusals.append(r)
        self._event(
            Event(r.t_s, r.vehicle, "command_refused", {"command": r.command, "result": r.result})
        )

    def _event(self, event: Event) -> None:
        self.report.events.append(event)
        self.say(str(event))

    @property
    def phases(self) -> dict[int, Phase]:
        return {sid: p.phase for sid, p in self.guidance.plans.items()}

    def loiter_tracking(self) -> dict[int, dict[str, float | None]]:
        """Each vehicle's slot keeping on the loiter circle (``LoiterTracking``)."""
        return {
            sid: p.tracking.to_json(self.frame_s)
            for sid, p in sorted(self.guidance.plans.items())
            if p.tracking is not None
        }

    # -- inbound ---------------------------------------------------------------------
    def deliver_fixes(self, sysids: list[int], fixes: list[Fix | None]) -> None:
        """A run of position fixes (``deliver`` of each, in order; None: a fix the edge
        refused). One loop for a frame's run and for a fix alone: at 251 vehicles it is
        the station's busiest. A fix from the future (a corrupt or forged stamp: taking
        it would make every true fix after it look stale) is counted and dropped, in
        lockstep past ``FIX_AHEAD_S`` ahead of the step, free-running when its clock
        cannot be mapped (``_restamp``); so is one no newer than the last."""
        links = self.links
        lockstep = self.lockstep
        ahead_s = self.t + FIX_AHEAD_S if lockstep else math.inf
        for sid, fix in zip(sysids, fixes, strict=True):
            ls = links.get(sid)
            if fix is None or ls is None:
                continue
            if not lockstep:  # in lockstep the fix is in scenario time already
                fix = self._restamp(ls, fix)
                if fix is None:
                    ls.future_fixes += 1
                    continue
            t_s = fix.t_s
            if t_s > ahead_s:
                ls.future_fixes += 1
                continue
            prev = ls.fix
            if prev is None:
                ls.turn_rate_rad_s = 0.0
            else:
                dt = t_s - prev.t_s
                if dt <= 0.0:
                    ls.stale_fixes += 1
                    continue
                ls.turn_rate_rad_s = (
                    wrap_pi(fix.course_rad - prev.course_rad) / dt if dt <= 1.0 else 0.0
                )
            ls.fix = fix
            ls.last_heard_t_s = t_s

    def deliver(self, sysid: int, value: Inbound) -> None:
        """One typed message from vehicle ``sysid``."""
        if isinstance(value, FrameMarker):
            self._marker(sysid, value.t_ns)
            return
        ls = self.links.get(sysid)
        if ls is None:
            return
        if isinstance(value, Fix):
            self.deliver_fixes([sysid], [value])
        elif isinstance(value, Heartbeat):
            if value.is_gcs:
                return
            self._heartbeat(ls, value)
        elif isinstance(value, Ack):
            self.ack(sysid, value)
            return
        elif isinstance(value, ParamValue):
            ls.params[value.name] = value.value
        elif isinstance(value, StatusText):
            self.say(f"vehicle {sysid}: {value.text}")
        if ls.fix is not None:
            ls.last_heard_t_s = max(ls.last_heard_t_s or 0.0, ls.fix.t_s)

    def ack(self, sysid: int, ack: Ack) -> None:
        """``deliver`` of a COMMAND_ACK (an ACK carries no fix, so it changes no link's
        ``last_heard_t_s``)."""
        if sysid not in self.links:
            return
        pending = self.release_pending
        if pending is not None and sysid in pending and ack.command == CMD_HEADING:
            pending.discard(sysid)
            self.say(f"vehicle {sysid}: heading hold released (result {ack.result})")
            return
        if ack.command == CMD_SET_MESSAGE_INTERVAL:
            if not ack.accepted:
                self.say(f"vehicle {sysid}: SET_MESSAGE_INTERVAL refused ({ack.result})")
        else:
            self.commanders[sysid].on_ack(self.t, ack)

    def _restamp(self, ls: LinkState, fix: Fix) -> Fix | None:
        """A free-running fix in scenario time: the vehicle's clock plus its offset, the
        smallest (arrival - vehicle time) seen (delay only ever adds to it), allowed to
        creep up by ``CLOCK_CREEP`` for drift; never later than its arrival. A vehicle
        clock that jumps back restarts the offset (a reboot); one that jumps ahead by
        more than ``CLOCK_RESET_S`` is a corrupt stamp: None."""
        now = self.pacer.scenario_time_s()
        sample = now - fix.t_s
        off = ls.clock_offset_s
        if off is not None:
            off += CLOCK_CREEP * (now - ls.clock_offset_t_s)
            if sample < off - CLOCK_RESET_S:
                return None
        if off is None or sample < off or sample > off + CLOCK_RESET_S:
            off = sample
        ls.clock_offset_s, ls.clock_offset_t_s = off, now
        return dataclasses.replace(fix, t_s=min(fix.t_s + off, now))

    def _marker(self, sysid: int, t_ns: int) -> None:
        """Take a lockstep frame marker only from the simulator's first vehicle, in
        order, and at most ``MARKER_LEAD_FRAMES`` frames past the last one."""
        if not self.lockstep:
            return
        frame_ns = round(self.frame_s * 1e9)
        last = self.last_marker_ns
        why = None
        if sysid != self.marker_vehicle:
            why = f"from vehicle {sysid}, not the simulator's first vehicle"
        elif last is not None and t_ns == last:
            self.marker_repeat = t_ns  # the simulator asks again: answer, do not re-step
            return
        elif last is None and not 0 <= t_ns <= frame_ns:
            why = "the first marker is not at the start"
        elif last is not None and t_ns < last:
            why = "older than the last one"
        elif last is not None and t_ns > last + MARKER_LEAD_FRAMES * frame_ns:
            why = "more than a frame ahead"
        if why is not None:
            self.report.markers_refused += 1
            if why not in self._marker_refusals:
                self._marker_refusals.add(why)
                self.say(f"TIMESYNC frame marker ts1={t_ns} refused: {why} (said once)")
            return
        self.last_marker_ns = t_ns
        self.marker = t_ns

    def _heartbeat(self, ls: LinkState, hb: Heartbeat) -> None:
        if not ls.discovered:
            ls.discovered = True
            self.say(f"vehicle {ls.sysid} discovered")
            if self.trim_telemetry and not ls.external:
                for msg_id in UNREAD_STREAMS:
                    self.uplink.send(ls.sysid, message_interval(ls.sysid, msg_id, -1.0))
            if ls.profile == "auto":
                if not hb.is_arduplane:
                    raise ServiceAbort(
                        f"vehicle {ls.sysid} is not an ArduPlane (HEARTBEAT autopilot "
                        f"{hb.autopilot}, type {hb.vehicle_type}); only the arduplane and "
                        f"sim profiles are supported"
                    )
                ls.profile = "arduplane"
                self.say(f"vehicle {ls.sysid}: ArduPilot fixed wing: ArduPlane profile")
        ls.mode = hb.custom_mode

    # -- the frame -------------------------------------------------------------------
    def step(self, t: float) -> None:
        """One guidance frame at scenario time ``t``: its commands (``command``), then
        its records (``record``)."""
        self.command(t)
        self.record(t)

    def command(self, t: float) -> None:
        """One guidance frame's estimates, decisions and commands at scenario time
        ``t``; ``record`` books it (a lockstep loop does that after its answer, while
        the simulator runs the next frame)."""
        self.t = t
        self.steps += 1
        fleet: dict[int, Estimate] = {}
        for sid, ls in self.links.items():
            fix = ls.fix
            if fix is None:
                continue
            heard = ls.last_heard_t_s
            if heard is not None and t - heard > LOST_AFTER_S and not ls.lost:
                ls.lost = True
                ls.lost_t_s = t
                silent = round(t - heard, 2)
                self._event(Event(t, sid, "link_lost", {"silent_s": silent}))
            elif ls.lost and heard is not None and t - heard <= LOST_AFTER_S:
                # Valid telemetry is back: command it afresh from this frame on.
                ls.lost = False
                self._event(Event(t, sid, "link_recovered", {"lost_s": round(t - ls.lost_t_s, 2)}))
                self.commanders[sid].forget()
            # (GUIDED, not paused and checked, the common case, without the call.)
            commandable = not ls.lost and (
                (
                    ls.mode == MODE_GUIDED
                    and not ls.paused
                    and (ls.params_checked or ls.profile != "arduplane")
                )
                or self._commandable(ls, t)
            )
            fleet[sid] = Estimate(
                fix.t_s,
                fix.x_m,
                fix.y_m,
                fix.speed_m_s,
                fix.course_rad,
                ls.lost,
                commandable,
                ls.turn_rate_rad_s,
            )
        self.fleet = fleet
        self.guidance.command_latency_s = self._command_latency_s(fleet)
        result = self.guidance.step(t, fleet)
        for decision in result.decisions:
            self.report.decisions.append(decision)
        for event in result.events:
            self._event(event)
        commanders = self.commanders
        for sid, sp in result.setpoints.items():
            commander = commanders[sid]
            commander.fly(t, sp)
            commander.retry(t)
        for sid, est in fleet.items():
            if est.lost:
                # The uplink may still work when the downlink does not: keep the last
                # setpoints alive so the vehicle flies on and no setpoint failsafe trips.
                self.commanders[sid].keep_alive(t)

    def _command_latency_s(self, fleet: dict[int, Estimate]) -> float:
        """The median of the commandable vehicles' peak change-to-ACK times
        (``FleetGuidance.command_latency_s``)."""
        commanders = self.commanders
        peaks = [
            commanders[sid].ack_peak_s
            for sid, est in fleet.items()
            if est.commandable and not est.lost
        ]
        peaks.sort()
        return peaks[len(peaks) // 2] if peaks else 0.0

    def record(self, t: float) -> None:
        """Book the frame ``command`` stepped at ``t``: the estimated separation and the
        external vehicles' tracks."""
        fleet = self.fleet
        # Silent vehicles stay in the estimate, dead-reckoned from their last fix.
        if len(fleet) >= 2:
            at = chain.from_iterable([est.at(t) for est in fleet.values()])
            pts = np.fromiter(at, np.float64, 2 * len(fleet)).reshape(-1, 2)
            self.report.separation_estimate.update(t, list(fleet), pts[:, 0], pts[:, 1])
        if self.keep_history:
            for sid in self._external_ids:
                track = fleet.get(sid)
                if track is not None and not track.lost:
                    x, y = track.at(t)
                    self.report.history.append((t, sid, x, y, track.speed_m_s))

    def _commandable(self, ls: LinkState, t: float) -> bool:
        """Only GUIDED accepts 43000/43002. An external vehicle is put in GUIDED once, as
        it joins; a vehicle that leaves GUIDED later is reported and left alone."""
        plan = self.guidance.plans[ls.sysid]
        if ls.mode == MODE_GUIDED:
            if ls.paused:
                ls.paused = False
                self._event(Event(t, ls.sysid, "guided_again"))
            return not (ls.profile == "arduplane" and not ls.params_checked)
        if ls.mode is None:
            return False
        if plan.phase is Phase.JOIN and plan.join_started_t_s is None:
            if t - ls.mode_request_t_s >= 2.0:
                ls.mode_request_t_s = t
                self.uplink.send(ls.sysid, set_mode_guided(ls.sysid))
                self.say(f"vehicle {ls.sysid}: in mode {ls.mode}, asking for GUIDED")
            return False
        if not ls.paused:
            ls.paused = True
            self._event(Event(t, ls.sysid, "left_guided", {"mode": int(ls.mode)}))
        return False

    def check_params(self) -> None:
        """ArduPlane profile: read AIRSPEED_MIN/MAX and check the corridor fits them."""
        now = self.clock.monotonic_s()
        p = self.design.params
        for ls in self.links.values():
            if ls.profile != "arduplane" or ls.params_checked or not ls.discovered:
                continue
            missing = [n for n in PARAM_NAMES if n not in ls.params]
            if missing:
                if now - ls.param_request_t_s >= 1.0:
                    ls.param_request_t_s = now
                    for name in missing:
                        self.uplink.send(ls.sysid, param_request(ls.sysid, name))
                continue
            ls.params_checked = True
            lo, hi = ls.params["AIRSPEED_MIN"], ls.params["AIRSPEED_MAX"]
            if p.speed_min_m_s < lo - 1e-6 or p.speed_max_m_s > hi + 1e-6:
                raise ServiceAbort(
                    f"vehicle {ls.sysid}: the corridor's speeds [{p.speed_min_m_s:g}, "
                    f"{p.speed_max_m_s:g}] m/s do not fit its AIRSPEED_MIN..AIRSPEED_MAX = "
                    f"{lo:g}..{hi:g} m/s; set AIRSPEED_MIN <= {p.speed_min_m_s:g} and "
                    f"AIRSPEED_MAX >= {p.speed_max_m_s:g} on the vehicle"
                )
            roll = ls.params["ROLL_LIMIT_DEG"]
            # A vehicle's own airframe, not the simulated one: in coordinated turns at
            # least (refused under it), and as ArduPlane SITL's default plane turns,
            # with 0.73 of its bank's lateral acceleration (warned under it: a real
            # aircraft may sideslip less, and the guidance asks for more within the limit).
            need = self.sc.bank_needed_at_deg(1.0)
            if roll + 1e-6 < need:
                raise ServiceAbort(
                    f"vehicle {ls.sysid}: the corridor's lanes need {need:.1f} deg of bank (the "
                    f"{p.transit_link_radius_m:g} m transit links at {p.speed_max_m_s:g} m/s, "
                    f"the loiter circle at the slot speed + 2 m/s); its ROLL_LIMIT_DEG is "
                    f"{roll:g}; set ROLL_LIMIT_DEG >= {math.ceil(need)} on the vehicle"
                )
            sideslip = ARDUPLANE_PROFILE["SIM_LAT_RATIO"]
            need_slipping = self.sc.bank_needed_at_deg(sideslip)
            if roll + 1e-6 < need_slipping:
                self.say(
                    f"vehicle {ls.sysid}: warning: ROLL_LIMIT_DEG {roll:g} holds the lanes "
                    f"({need:.1f} deg) only in coordinated turns; ArduPlane SITL's default "
                    f"plane turns with {sideslip:g} of its bank's lateral acceleration (it "
                    f"sideslips) and would need {need_slipping:.1f} deg: set ROLL_LIMIT_DEG "
                    f">= {math.ceil(need_slipping)} if this one does, or it flies the transit "
                    f"links and the loiter circle wide"
                )
                self._event(
                    Event(
                        self.t,
                        ls.sysid,
                        "bank_limit_short",
                        {
                            "roll_limit_deg": roll,
                            "coordinated_deg": round(need, 1),
                            "sideslipping_deg": round(need_slipping, 1),
                        },
                    )
                )
            self.say(
                f"vehicle {ls.sysid}: AIRSPEED_MIN..MAX {lo:g}..{hi:g} m/s and ROLL_LIMIT_DEG "
                f"{roll:g} fit the corridor"
            )

    def commands_sent(self) -> int:
        return sum(c.sent for c in self.commanders.values())

    def release_external(self) -> set[int]:
        """An ArduPlane holds the last 43002 course until released: release the external
        vehicles still unacknowledged (all, the first time) so they go back to circling
        in GUIDED instead of flying off. The vehicles it was sent to."""
        if self.release_pending is None:
            self.release_pending = {
                ls.sysid
                for ls in self.links.values()
                if ls.external and ls.mode == MODE_GUIDED and not ls.lost
            }
        for sid in sorted(self.release_pending):
            self.uplink.send(sid, release_heading(sid))
        return set(self.release_pending)


@dataclass
class SettledWatch:
    """An early stop: ``update`` after each step says when the station's guidance has
    been settled (``FleetGuidance.settled``) for ``hold_s``; ``stopped`` then holds
    (scenario time, why). Nothing before ``from_t_s`` counts (a scripted command still
    to come)."""

    hold_s: float
    from_t_s: float = 0.0
    since_t_s: float | None = None
    stopped: tuple[float, str] | None = None

    def update(self, station: Station) -> bool:
        t = station.t
        if t < self.from_t_s - 1e-9 or not station.guidance.settled(t, station.fleet):
            self.since_t_s = None
        elif self.since_t_s is None:
            self.since_t_s = t
        elif t - self.since_t_s >= self.hold_s - 1e-9:
            self.stopped = (t, f"settled for {self.hold_s:g} s")
            return True
        return False


class MavlinkUplink:
    """The station's MAVLink links: one ``Link`` (codec and reader) per transport, any
    number of vehicles on each; a vehicle's messages count only on its own link."""

    def __init__(
        self,
        transports: dict[int, Transport],
        clock: Clock,
        signing: dict[int, SigningKey] | None = None,
    ) -> None:
        """``signing``: a vehicle's key signs its link (vehicles on one link share it)."""
        self.by_vehicle: dict[int, Link] = {}
        self.links: list[Link] = []
        seen: dict[int, Link] = {}
        keys = signing or {}
        for sid, transport in transports.items():
            link = seen.get(id(transport))
            if link is None:
                key = keys.get(sid)
                link = seen[id(transport)] = Link(transport, signing=key, unix_s=clock.unix_s)
                self.links.append(link)
            elif keys.get(sid) != (link.signer.key if link.signer else None):
                raise ValueError(
                    f"vehicle {sid} shares a link with others but not their signing key"
                )
            self.by_vehicle[sid] = link
        self._link_of = {id(link.transport): link for link in self.links}
        carried: dict[int, set[int]] = {}
        for sid, link in self.by_vehicle.items():
            carried.setdefault(id(link), set()).add(sid)
        self.vehicles_of = {key: frozenset(sids) for key, sids in carried.items()}
        """The system ids each link carries, by ``id(link)``."""
        self.clock = clock
        self.poller = Poller(clock)
        for link in self.links:
            self.poller.add(link.transport)
        self._marker_poller: Poller | None = None
        self._marker_transport: Transport | None = None

    def send(self, sysid: int, msg: Any) -> None:
        link = self.by_vehicle.get(sysid)
        if link is not None:
            link.send(msg)

    def broadcast(self, msg: Any) -> None:
        for link in self.links:
            link.send(msg)

    def flush_faults(self) -> None:
        """Send what every link's fault layer holds that is due by now
        (``FaultyTransport.flush``)."""
        for link in self.links:
            if isinstance(link.transport, FaultyTransport):
                link.transport.flush()

    @contextlib.contextmanager
    def held(self, last: Link | None = None) -> Iterator[None]:
        """What is sent inside leaves at the end, each link's packets in as few
        datagrams as they fit (``Link.hold``): one or two a link a frame, not one a
        command (a fleet on one link: about 55 commands a frame at 251 vehicles).
        ``last`` is released after every other link: the lockstep marker's link, whose
        answer lets the simulator run the next frame only once every command is out."""
        for link in self.links:
            link.hold()
        try:
            yield
        finally:
            for link in self.links:
                if link is not last:
                    link.release()
            if last is not None:
                last.release()

    def receive(
        self,
        deadline_s: float,
        on_error: Callable[[str], None],
        rows_of: int | tuple[int, ...] | None = None,
    ) -> list[tuple[Link, Frame | Rows]]:
        """What has arrived by ``deadline_s``, link by link: checked frames, and with
        ``rows_of`` a datagram's runs of that message (or of the first of those
        messages it has enough of) as ``Rows`` (``Link.receive_items``)."""
        out: list[tuple[Link, Frame | Rows]] = []
        for transport in self.poller.wait(deadline_s):
            link = self._link_of[id(transport)]
            try:
                msgs = link.receive_frames() if rows_of is None else link.receive_items(rows_of)
            except LinkError as exc:
                # A TCP vehicle hung up: stop reading it; its silence is reported as a
                # lost link by the guidance step.
                self.poller.remove(transport)
                on_error(str(exc))
                continue
            out.extend((link, m) for m in msgs)
        return out

    def wait_on(self, link: Link, deadline_s: float) -> None:
        """Wait until ``link`` has data (or ``deadline_s``), spinning first
        (``LOCKSTEP_SPIN_S``, adaptive): the lockstep marker's link, which the
        simulator sends on after every other datagram of its frame. A link no longer
        read (a TCP vehicle that hung up): every link, as ``receive`` waits."""
        if not self.poller.watches(link.transport):
            self.poller.wait(deadline_s)
            return
        if self._marker_transport is not link.transport:
            if self._marker_poller is not None:
                self._marker_poller.close()
            self._marker_poller = Poller(self.clock, spin_s=LOCKSTEP_SPIN_S)
            self._marker_poller.add(link.transport)
            self._marker_transport = link.transport
        assert self._marker_poller is not None
        self._marker_poller.wait(deadline_s)

    def close(self) -> None:
        self.poller.close()
        if self._marker_poller is not None:
            self._marker_poller.close()
        for link in self.links:
            link.close()


class MavlinkStation:
    """The station over MAVLink transports, in lockstep or free-running."""

    def __init__(
        self,
        scenario: Scenario,
        transports: dict[int, Transport],
        *,
        frame_s: float = 0.1,
        lockstep: bool = True,
        speedup: float = 1.0,
        clock: Clock | None = None,
        log: TextIO | None = None,
        trim_telemetry: bool = False,
        warm: bool = True,
        faults: FaultSpec | None = None,
        signing: dict[int, SigningKey] | None = None,
        forward: Sequence[Transport] = (),
        spin: bool = True,
    ) -> None:
        """``faults``: a seeded fault layer on every link (``transport.faults``), timed
        in scenario seconds. ``forward``: every checked frame from a vehicle is sent on
        to these too, as it arrived (``--out``: QGroundControl or MAVProxy beside the
        station; one way, nothing they send is read). ``spin``: in lockstep, once the
        frame marker's link is known, wait on it alone, spinning first (``wait_on``);
        False: sleep on every link at once."""
        missing = sorted(set(transports) - {v.id for v in scenario.vehicles})
        if missing:
            raise ValueError(f"connection for vehicle(s) {missing}, which the scenario lacks")
        self.clock = clock or WallClock()
        self.faults = faults
        transports = with_faults(transports, faults, self._scenario_now_s, lockstep=lockstep)
        self.net = MavlinkUplink(transports, self.clock, signing)
        scan.load_kernels()  # a fleet's datagram of fixes is scanned compiled
        self.forward = tuple(forward)
        if not lockstep and warm:
            # Free-running, a first decision must not stall the loop for the seconds a
            # cold numba compile takes: the kernels are ready before the first frame.
            warm_up()
        self.flight_started_s: float | None = None
        self.flight_ended_s = 0.0
        self.station = Station(
            scenario,
            self.net,
            frame_s=frame_s,
            lockstep=lockstep,
            speedup=speedup,
            clock=self.clock,
            log=log,
            trim_telemetry=trim_telemetry,
        )
        self._hb_t = -math.inf
        self.step_lock: contextlib.AbstractContextManager[Any] = contextlib.nullcontext()
        """Held around each guidance step (the operator service's lock: its commands and
        its view of the fleet never see a step half done)."""
        self.on_step: Callable[[], None] | None = None
        """Called after each step, under ``step_lock``."""
        self.spin = spin
        self._marker_link: Link | None = None
        self._stall_since_s: float | None = None
        """Lockstep: wall time since which ``run`` has had no frame marker."""
        self._stall_warn_at_s = 0.0
        """When it next says so."""
        self._foreign_seen: set[int] = set()

    def _scenario_now_s(self) -> float:
        st = self.station
        return st.t if st.lockstep or st.steps == 0 else st.pacer.scenario_time_s()

    def fault_counts(self) -> dict[str, int]:
        """What the fault layer did (datagrams dropped and blacked out, each way) and
        what it cost the commands: retries, and changed setpoints confirmed
        (``bridge.edge.CONFIRM_ACK_S``)."""
        out = {"up_dropped": 0, "down_dropped": 0, "up_blacked_out": 0, "down_blacked_out": 0}
        for link in self.net.links:
            t = link.transport
            if isinstance(t, FaultyTransport):
                for side in ("up", "down"):
                    out[f"{side}_dropped"] += t.dropped[side]
                    out[f"{side}_blacked_out"] += t.blacked_out[side]
        commanders = self.station.commanders.values()
        out["command_retries"] = sum(c.retries for c in commanders)
        out["setpoint_confirms"] = sum(c.confirms for c in commanders)
        return out

    def heartbeat(self) -> None:
        now = self.clock.monotonic_s()
        if now - self._hb_t >= 1.0:
            self._hb_t = now
            self.net.broadcast(gcs_heartbeat())

    def poll(self, deadline_s: float) -> None:
        """Read and deliver what arrives until ``deadline_s``. Every message but the
        position fixes is delivered as it comes; the fixes read (a frame's telemetry of
        many vehicles) after them, in the order they came, converted in one batch when
        there are enough to gain by it (``FIX_BATCH_MIN``). That gives the state that
        taking each message in its turn would: nothing else the station takes from a
        vehicle (a HEARTBEAT, an ACK, a parameter, a marker) reads or changes what its
        fixes do, nor they what it does (``tests/test_station_poll.py``), and the
        station steps only after the read."""
        st = self.station
        by_vehicle, vehicles_of = self.net.by_vehicle, self.net.vehicles_of
        decode = st.decoder.decode_frame
        deliver = st.deliver
        # The fixes kept for one batch: their vehicles and their payloads, in order.
        fix_sids: list[int] = []
        fix_payloads: list[bytes] = []
        # Without frames to forward, a datagram's runs of fixes, and of ACKs, are read
        # as rows.
        rows_of = None if self.forward else (FIX_MSG_ID, ACK_MSG_ID)
        for link, item in self.net.receive(deadline_s, st.say, rows_of):
            if type(item) is Rows:
                sids = item.sysids
                if item.msg_id == ACK_MSG_ID:
                    carried = vehicles_of[id(link)].issuperset(sids)
                    for sid, ack in zip(sids, Decoder.acks(item.payloads, len(sids)), strict=True):
                        if carried or by_vehicle.get(sid) is link:  # else dropped, as a frame
                            deliver(sid, ack)
                    continue
                if vehicles_of[id(link)].issuperset(sids):
                    fix_sids.extend(sids)
                    fix_payloads.append(item.payloads)
                    continue
                size = len(item.payloads) // len(sids)
                for k, sid in enumerate(sids):  # a sender the link does not carry:
                    if by_vehicle.get(sid) is link:  # its fixes dropped, as its frames
                        fix_sids.append(sid)
                        fix_payloads.append(item.payloads[k * size : (k + 1) * size])
                continue
            assert isinstance(item, Frame)
            frame = item
            sid = frame.sysid
            if by_vehicle.get(sid) is not link:
                continue
            for out in self.forward:
                out.send(frame.raw)
            if frame.msg_id == FIX_MSG_ID:
                fix_sids.append(sid)
                fix_payloads.append(frame.payload)
                continue
            value = decode(frame, link.reader)
            if value is None:
                continue
            if isinstance(value, FrameMarker):
                self._marker_link = link
            deliver(sid, value)
        if fix_sids:
            self._deliver_fixes(fix_sids, fix_payloads)

    def _deliver_fixes(self, sysids: list[int], payloads: list[bytes]) -> None:
        """The fixes in ``payloads`` (full-length GLOBAL_POSITION_INT payloads, one or
        more rows each, ``sysids`` their vehicles in order), in order."""
        decoder = self.station.decoder
        if len(sysids) >= FIX_BATCH_MIN:
            fixes = decoder.fix_payloads(b"".join(payloads))
        else:  # one at a time (a run of rows cut short by other messages among them)
            size = FIX_PAYLOAD_BYTES
            fixes = [
                decoder.fix_payload(p[k : k + size])
                for p in payloads
                for k in range(0, len(p), size)
            ]
        self.station.deliver_fixes(sysids, fixes)

    def drain(self) -> None:
        """Read what has arrived, at most ``DRAIN_ROUNDS`` reads of each link."""
        self.poll(-1.0)
        for _ in range(DRAIN_ROUNDS - 1):
            if not any(t.pending for t in self.net.poller.transports):
                return
            self.poll(-1.0)

    def run(self, until_s: float, alive: Callable[[], bool]) -> None:
        """Fly until scenario time ``until_s`` or until ``alive()`` turns False."""
        st = self.station
        if st.steps == 0:  # scenario time starts with the first run
            st.pacer = Pacer(self.clock, st.frame_s, st.speedup)
        next_step = st.t + st.frame_s if st.steps else 0.0
        while alive() and st.t < until_s - 1e-9:
            self.heartbeat()
            st.check_params()
            self.check_peers()
            now = self.clock.monotonic_s()
            if st.lockstep:
                link = self._marker_link
                if self.spin and link is not None:
                    # One wake-up a frame, spun for: the marker comes last.
                    self.net.wait_on(link, now + 0.05)
                    self.poll(-1.0)
                else:
                    self.poll(now + 0.05)
                repeat, st.marker_repeat = st.marker_repeat, None
                # Answer a repeated marker with its own value, and only for a frame
                # already stepped: the same read may have brought the next frame's
                # marker, and answering that before its step would let the simulator
                # run on without the frame's commands (a station stalled for 3 s at
                # Case 1's first decision flew other bits than one that was not).
                if repeat is not None and repeat != st.marker and self._marker_link is not None:
                    self._marker_link.send(frame_answer(repeat))
                if st.marker is None:
                    self._stalled(now)
                    continue
                ts, st.marker = st.marker, None
                self.step_frame(ts)
                self._stall_since_s = None
            else:
                self.poll(min(now + 0.05, st.pacer.deadline_for(next_step)))
                t = st.pacer.scenario_time_s()
                if t >= next_step:
                    self._flown(self.clock.monotonic_s())
                    with self.step_lock, self.net.held():
                        st.step(t)
                        if self.on_step is not None:
                            self.on_step()
                    next_step += st.frame_s
                    if next_step < t:  # fell behind: do not try to catch up
                        next_step = t + st.frame_s

    def _stalled(self, now_s: float) -> None:
        """Lockstep, no frame marker yet: after ``STALL_WARN_S`` of wall time without
        one (and every ``STALL_WARN_S`` after), say so, and what the station has heard."""
        if self._stall_since_s is None:
            self._stall_since_s, self._stall_warn_at_s = now_s, now_s + STALL_WARN_S
            return
        if now_s < self._stall_warn_at_s:
            return
        waited = now_s - self._stall_since_s
        self._stall_warn_at_s += STALL_WARN_S
        st = self.station
        unheard = sorted(sid for sid, ls in st.links.items() if not ls.discovered)
        if unheard:
            shown = ", ".join(str(sid) for sid in unheard[:8]) + (
                " ..." if len(unheard) > 8 else ""
            )
            heard = f"no heartbeat yet from vehicle(s) {shown}"
        else:
            heard = "every vehicle heard"
        when = f"after frame t = {st.t:.2f} s" if st.steps else "before the first frame"
        said = f"lockstep: no frame marker from the simulator for {waited:.1f} s {when} ({heard})"
        if waited >= STALL_ABORT_S:
            raise ServiceAbort(f"{said}; stopping (a run that cannot go on must not hang)")
        st.say(f"{said}; waiting")

    @property
    def marker_reads_frame(self) -> bool:
        """Whether the read that brought a frame's marker has read the whole frame:
        one link without a fault layer, whose datagrams arrive in the order they were
        sent, the marker last. (Datagrams to several sockets may be delivered out of
        their order on a loaded host, and a fault layer lets delayed ones through on
        the wall's time: then the frame's rest is read again before the step.)"""
        return self.faults is None and len(self.net.links) == 1

    def step_frame(self, marker_ns: int) -> None:
        """Lockstep: the frame whose marker ``marker_ns`` the last read brought. Read
        what is left of it (unless that read took it all: ``marker_reads_frame``), step
        (the commands go out as they are made) and answer."""
        st = self.station
        if not self.marker_reads_frame:
            self.drain()
        self._flown(self.clock.monotonic_s())
        # Under the step lock, held: nothing else sends on the links meanwhile (an
        # operator's command waits for the lock). The answer goes after every command:
        # without a fault layer in the datagram of its link's commands (one datagram
        # a frame, not two); with one in a datagram of its own: the lockstep clock,
        # which a fault layer passes untouched, never rides with commands it delays
        # (a delay on a clock that waits for the answer would stall the run).
        marker_link = self._marker_link
        with self.step_lock:
            t = marker_ns / 1e9
            with self.net.held(last=marker_link):
                st.command(t)
                if self.on_step is not None:
                    self.on_step()
                if self.faults is None and marker_link is not None:
                    marker_link.send(frame_answer(marker_ns))
            if self.faults is not None:
                # What a fault layer has delayed until this frame goes out before the
                # answer: the simulator has it at the frame's first tick.
                self.net.flush_faults()
                if marker_link is not None:
                    marker_link.send(frame_answer(marker_ns))
            st.record(t)  # while the simulator runs the next frame

    def check_peers(self) -> None:
        """Datagrams from an address other than a link's vehicle are dropped by the
        transport; the first on each link is an event (``foreign_datagrams``)."""
        for link in self.net.links:
            inner = getattr(link.transport, "inner", link.transport)
            n = int(getattr(inner, "foreign_datagrams", 0))
            if n and id(link) not in self._foreign_seen:
                self._foreign_seen.add(id(link))
                sid = next(s for s, lk in self.net.by_vehicle.items() if lk is link)
                st = self.station
                st._event(Event(st.t, sid, "foreign_datagrams", {"link": link.connection}))

    def _flown(self, now_s: float) -> None:
        if self.flight_started_s is None:
            self.flight_started_s = now_s
        self.flight_ended_s = now_s

    @property
    def flight_wall_s(self) -> float:
        """Wall time from the first guidance step to the last (startup and discovery
        excluded): what the loop itself costs."""
        if self.flight_started_s is None:
            return 0.0
        return self.flight_ended_s - self.flight_started_s

    def close(self) -> None:
        """Release the external vehicles, each until it acknowledges (retried every
        ``RELEASE_RETRY_S``, at most ``RELEASE_WAIT_S``), then close the links: ArduPlane
        SITL reads nothing from a client once it has gone, so the release must have
        arrived first. A vehicle that never acknowledges is reported."""
        st = self.station
        with contextlib.suppress(OSError):
            pending = st.release_external()
            deadline = self.clock.monotonic_s() + RELEASE_WAIT_S
            while pending and self.clock.monotonic_s() < deadline:
                retry_at = min(self.clock.monotonic_s() + RELEASE_RETRY_S, deadline)
                while st.release_pending and self.clock.monotonic_s() < retry_at:
                    self.poll(retry_at)
                pending = st.release_external() if st.release_pending else set()
            for sid in sorted(st.release_pending or ()):
                st._event(Event(st.t, sid, "release_unacknowledged"))
        self.net.close()
        for out in self.forward:
            with contextlib.suppress(OSError):
                out.close()
