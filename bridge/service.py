"""The ground-station service: the I/O shell around the pure corridor and guidance core.

It links to every vehicle, follows each one's lane from its telemetry, keeps loiter
UAVs in their slots, decides reinsertions when a requested UAV's slot reaches D, makes
room on the main lane (Algorithm 2, re-evaluated every step), re-solves the outgoing
speed every step, and sends only what ArduPlane accepts in GUIDED: 43000 (speed,
p1 = 0) and 43002 (course, p3 = lateral-acceleration limit), resent on change and at a
keep-alive rate, with every COMMAND_ACK checked.

Guidance runs in frames of scenario time: in lockstep, one per TIMESYNC frame marker
from the simulator (answered after the frame's commands are out); otherwise whenever
the vehicles' telemetry time has advanced a frame.
"""

from __future__ import annotations

import contextlib
import math
import selectors
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, TextIO

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.clock import Pacer, wall_monotonic_s
from bridge.corridor.lanes import Lane
from bridge.guidance.insertion import Kind
from bridge.guidance.making_room import RoomPlan, making_room_speeds
from bridge.guidance.path_following import (
    G_M_S2,
    CourseCommand,
    FollowerGains,
    follow,
    slot_keeping_speed,
)
from bridge.guidance.planner import Decision, plan_reinsertion
from bridge.guidance.prediction import RouteVehicle, Traffic
from bridge.guidance.speed_profile import ProfileKind, required_speed_m_s, solve_profile
from bridge.links import Link, LinkError
from bridge.scenario import Scenario

LOST_AFTER_S = 3.0
KEEPALIVE_S = 1.0


class Phase(StrEnum):
    JOIN = "join"
    """An external vehicle being guided onto its lane (and into its slot)."""
    MAIN = "main"
    LOITER = "loiter"
    OUTGOING = "outgoing"


MODE_GUIDED = 15
JOIN_ALONG_TOL_M = 10.0
JOIN_CROSS_TOL_M = 10.0
JOIN_SETTLE_S = 2.0
PARAM_NAMES = ("AIRSPEED_MIN", "AIRSPEED_MAX")


class ServiceAbort(RuntimeError):
    """Something the run cannot go on with (a vehicle's limits do not fit the corridor)."""


@dataclass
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


@dataclass
class Refusal:
    t_s: float
    vehicle: int
    command: int
    result: int

    def __str__(self) -> str:
        cmd = M.enums["MAV_CMD"].get(self.command)
        res = M.enums["MAV_RESULT"].get(self.result)
        return (
            f"t={self.t_s:.2f}s vehicle {self.vehicle} refused "
            f"{cmd.name if cmd else self.command}: {res.name if res else self.result}"
        )


def _band(v: float, v_min: float, v_m: float, v_max: float) -> str:
    """Which of Algorithm 2's commands a speed is (``braking`` between them)."""
    for name, ref in (("V_max", v_max), ("V_min", v_min), ("V_m", v_m)):
        if abs(v - ref) < 0.05:
            return name
    return "braking"


class Commander:
    """One vehicle's setpoints: sent on change and at a keep-alive rate, ACKs checked."""

    def __init__(self, link: Link, target: int, on_refusal: Callable[[Refusal], None]) -> None:
        self.link = link
        self.target = target
        self.on_refusal = on_refusal
        self.speed: float | None = None
        self.speed_t = -math.inf
        self.course_deg: float | None = None
        self.p3: float | None = None
        self.course_t = -math.inf
        self.unacked: dict[int, float] = {}
        self.sent = 0
        self.acked = 0

    def _send(self, t_s: float, command: int, p1: float, p2: float, p3: float) -> None:
        self.link.send(
            M.MAVLink_command_long_message(self.target, 1, command, 0, p1, p2, p3, 0, 0, 0, 0)
        )
        self.unacked[command] = t_s
        self.sent += 1

    def set_speed(self, t_s: float, speed_m_s: float, accel_m_s2: float = 0.0) -> None:
        v = round(speed_m_s, 2)
        if self.speed is None or abs(v - self.speed) >= 0.05 or t_s - self.speed_t >= KEEPALIVE_S:
            self._send(t_s, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, v, accel_m_s2)
            self.speed, self.speed_t = v, t_s

    def set_course(self, t_s: float, heading_deg: float, lat_accel_m_s2: float) -> None:
        h = round(heading_deg % 360.0, 2) % 360.0
        a = round(lat_accel_m_s2, 2)
        changed = (
            self.course_deg is None
            or self.p3 is None
            or abs((h - self.course_deg + 180.0) % 360.0 - 180.0) >= 0.25
            or abs(a - self.p3) >= 0.05
        )
        if changed or t_s - self.course_t >= KEEPALIVE_S:
            self._send(t_s, M.MAV_CMD_GUIDED_CHANGE_HEADING, 0, h, a)
            self.course_deg, self.p3, self.course_t = h, a, t_s

    def on_ack(self, t_s: float, msg: Any) -> None:
        self.unacked.pop(msg.command, None)
        self.acked += 1
        if msg.result != M.MAV_RESULT_ACCEPTED:
            self.on_refusal(Refusal(t_s, self.target, msg.command, msg.result))


@dataclass
class Track:
    """What the service knows of one vehicle."""

    sysid: int
    link: Link
    commander: Commander
    phase: Phase
    slot: int | None = None
    request_t: float | None = None
    discovered: bool = False
    mode: int | None = None
    last_msg_t: float | None = None
    lost: bool = False
    fix_t: float | None = None
    x: float = 0.0
    y: float = 0.0
    course: float = 0.0
    speed: float = 0.0
    decision: Decision | None = None
    last_pass_decided: float | None = None
    seg: int = 0
    s_out: float = 0.0
    s_out_t: float = 0.0
    accel_cmd: float = 0.0
    external: bool = False
    profile: str = "sim"
    lane: str = "main"
    x0_m: float | None = None
    request_after_s: float | None = None
    join_started_t: float | None = None
    settled_since: float | None = None
    params: dict[str, float] = field(default_factory=dict)
    params_checked: bool = False
    param_request_wall: float = -math.inf
    mode_request_t: float = -math.inf
    paused: bool = False

    def at(self, t_s: float) -> tuple[float, float]:
        """Position extrapolated to ``t_s``."""
        dt = 0.0 if self.fix_t is None else t_s - self.fix_t
        return self.x + self.speed * math.cos(self.course) * dt, (
            self.y + self.speed * math.sin(self.course) * dt
        )


class GroundStation:
    def __init__(
        self,
        scenario: Scenario,
        connections: dict[int, str],
        *,
        frame_s: float = 0.1,
        lockstep: bool = True,
        speedup: float = 1.0,
        log: TextIO | None = None,
    ) -> None:
        self.sc = scenario
        self.frame_s = frame_s
        self.lockstep = lockstep
        self.pacer = Pacer(frame_s, speedup)
        self.log = log or sys.stderr
        self.corridor = scenario.corridor
        self.design = scenario.design
        self.slots = scenario.slots
        self.gains = FollowerGains(
            accel_max_m_s2=G_M_S2 * math.tan(math.radians(scenario.bank_limit_deg))
        )
        self.links: list[Link] = []
        self.tracks: dict[int, Track] = {}
        self.events: list[Event] = []
        self.decisions: list[Decision] = []
        self.refusals: list[Refusal] = []
        self.rooms: list[tuple[RoomPlan, float]] = []
        self.last_main_cmd: dict[int, float] = {}
        self.min_estimate: tuple[float, float, tuple[int, int]] | None = None
        self.history: list[tuple[float, int, float, float, float]] = []
        """External vehicles' estimated states (no truth for them): t, id, x, y, speed."""
        self.t = 0.0
        self.steps = 0
        self._marker: tuple[Link, int] | None = None
        requests = {r.vehicle: r.reinsert_after_s for r in scenario.requests}
        specs = {v.id: v for v in scenario.vehicles}
        for sysid, conn in connections.items():
            link = Link(conn)  # one link (socket, codec) per vehicle
            self.links.append(link)
            spec = specs.get(sysid)
            if spec is None:
                raise ValueError(f"connection for vehicle {sysid}, which the scenario lacks")
            phase = Phase.MAIN if spec.lane == "main" else Phase.LOITER
            profile = spec.profile
            if profile == "auto" and not spec.external:
                profile = "sim"  # the built-in simulator: known
            self.tracks[sysid] = Track(
                sysid=sysid,
                link=link,
                commander=Commander(link, sysid, self._refused),
                phase=Phase.JOIN if spec.external else phase,
                slot=spec.slot,
                request_t=None if spec.external else requests.get(sysid),
                request_after_s=requests.get(sysid),
                external=spec.external,
                profile=profile,
                # The built-in simulator starts every vehicle in GUIDED.
                mode=None if spec.external else MODE_GUIDED,
                lane=spec.lane,
                x0_m=spec.x_m,
            )
        self._selector = selectors.DefaultSelector()
        for link in self.links:
            self._selector.register(link.sock, selectors.EVENT_READ, link)
        self._hb_wall = -math.inf

    # -- messages ---------------------------------------------------------------------
    def _say(self, text: str) -> None:
        print(f"[gcs t={self.t:8.2f}s] {text}", file=self.log, flush=True)

    def _refused(self, r: Refusal) -> None:
        self.refusals.append(r)
        self._say(str(r))

    def _handle(self, link: Link, msg: Any) -> None:
        sid = msg.get_srcSystem()
        tr = self.tracks.get(sid)
        kind = msg.get_type()
        if kind == "TIMESYNC":
            if msg.tc1 == 0 and tr is not None and self.lockstep:
                self._marker = (link, int(msg.ts1))
            return
        if tr is None or tr.link is not link:
            return
        if kind == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS:
                return
            if not tr.discovered:
                tr.discovered = True
                self._say(f"vehicle {sid} discovered on {link.connection}")
                if tr.profile == "auto":
                    if (
                        msg.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
                        and msg.type == M.MAV_TYPE_FIXED_WING
                    ):
                        tr.profile = "arduplane"
                        self._say(f"vehicle {sid}: ArduPilot fixed wing: ArduPlane profile")
                    else:
                        raise ServiceAbort(
                            f"vehicle {sid} is not an ArduPlane (HEARTBEAT autopilot "
                            f"{msg.autopilot}, type {msg.type}); only the arduplane and "
                            f"sim profiles are supported"
                        )
            tr.mode = msg.custom_mode
        elif kind == "PARAM_VALUE":
            tr.params[msg.param_id] = float(msg.param_value)
        elif kind == "GLOBAL_POSITION_INT":
            # Lockstep: the simulator's time. Otherwise vehicles' clocks differ (an
            # ArduPlane's boot time is its own), so stamp fixes on arrival.
            t = msg.time_boot_ms / 1000.0 if self.lockstep else self.pacer.scenario_time_s()
            x, y, _ = self.sc.anchor.geodetic_to_corridor(
                msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0
            )
            tr.x, tr.y = x, y
            tr.speed = math.hypot(msg.vx, msg.vy) / 100.0
            tr.course = math.atan2(msg.vx, msg.vy)  # NED velocity -> east = 0, CCW
            tr.course = self.sc.anchor.heading_to_course_rad(
                (90.0 - math.degrees(tr.course)) % 360.0
            )
            tr.fix_t = t
            tr.last_msg_t = t
        elif kind == "COMMAND_ACK":
            tr.commander.on_ack(self.t, msg)
        elif kind == "STATUSTEXT":
            self._say(f"vehicle {sid}: {msg.text}")
        if tr.fix_t is not None:
            tr.last_msg_t = max(tr.last_msg_t or 0.0, tr.fix_t)

    def poll(self, timeout_s: float) -> None:
        for key, _ in self._selector.select(timeout=max(timeout_s, 0.0)):
            link: Link = key.data
            try:
                received = link.receive()
            except LinkError as exc:
                # A TCP vehicle hung up: stop reading it; its silence is reported as a
                # lost link by the guidance step.
                self._selector.unregister(link.sock)
                self._say(str(exc))
                continue
            for msg, _raw in received:
                self._handle(link, msg)

    def drain(self) -> None:
        while self._selector.select(timeout=0):
            self.poll(0.0)

    def heartbeat(self) -> None:
        now = wall_monotonic_s()
        if now - self._hb_wall < 1.0:
            return
        self._hb_wall = now
        hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        for link in self.links:
            link.send(hb)

    # -- the loop -------------------------------------------------------------------------
    def run(self, until_s: float, alive: Callable[[], bool]) -> None:
        """Fly until scenario time ``until_s`` or until ``alive()`` turns False."""
        if self.steps == 0:  # scenario time starts with the first run
            self.pacer = Pacer(self.frame_s, self.pacer.speedup)
        next_step = self.t + self.frame_s if self.steps else 0.0
        while alive() and self.t < until_s - 1e-9:
            self.heartbeat()
            self._request_params()
            wait = 0.05 if self.lockstep else min(0.05, self.pacer.wait_s(next_step))
            self.poll(wait)
            if self.lockstep:
                if self._marker is None:
                    continue
                link, ts = self._marker
                self._marker = None
                self.drain()
                self.step(ts / 1e9)
                link.send(M.MAVLink_timesync_message(1, ts))
            else:
                now = self.pacer.scenario_time_s()
                if now >= next_step:
                    self.step(now)
                    next_step += self.frame_s
                    if next_step < now:  # fell behind: do not try to catch up
                        next_step = now + self.frame_s

    def close(self) -> None:
        # An ArduPlane holds the last 43002 course until released: release the external
        # vehicles so they go back to circling in GUIDED instead of flying off.
        for tr in self.tracks.values():
            if tr.external and tr.mode == MODE_GUIDED and not tr.lost:
                with contextlib.suppress(OSError):
                    tr.link.send(
                        M.MAVLink_command_long_message(
                            tr.sysid, 1, M.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 2, 0, 0, 0, 0, 0, 0
                        )
                    )
                    self._say(f"vehicle {tr.sysid}: heading hold released")
        self._selector.close()
        for link in self.links:
            link.close()

    # -- guidance ----------------------------------------------------------------------
    def step(self, t: float) -> None:
        self.t = t
        self.steps += 1
        ready = [tr for tr in self.tracks.values() if tr.fix_t is not None]
        for tr in ready:
            if tr.last_msg_t is not None and t - tr.last_msg_t > LOST_AFTER_S and not tr.lost:
                tr.lost = True
                self._event(t, tr.sysid, "link_lost", silent_s=round(t - tr.last_msg_t, 2))
        for tr in ready:
            if tr.phase is Phase.LOITER:
                self._maybe_decide(tr, t)
        main_speeds = self._main_lane_speeds(t)
        for tr in ready:
            if tr.lost or not self._commandable(tr, t):
                continue
            x, y = tr.at(t)
            if tr.phase is Phase.JOIN:
                cmd, speed = self._join(tr, t, x, y)
            elif tr.phase is Phase.MAIN:
                cmd = follow(
                    self.corridor.segments[Lane.MAIN], x, y, tr.course, tr.speed, self.gains
                )
                speed = main_speeds.get(tr.sysid, self.design.params.main_lane_speed_m_s)
            elif tr.phase is Phase.LOITER:
                cmd, speed = self._loiter(tr, t, x, y)
            else:
                cmd, speed = self._outgoing(tr, t, x, y)
            heading = self.sc.anchor.course_to_heading_deg(cmd.course_rad)
            tr.commander.set_course(t, heading, cmd.lat_accel_m_s2)
            tr.commander.set_speed(t, speed, tr.accel_cmd if tr.phase is Phase.OUTGOING else 0.0)
        self._separation_estimate(t, ready)
        for tr in ready:
            if tr.external:
                x, y = tr.at(t)
                self.history.append((t, tr.sysid, x, y, tr.speed))

    def _event(self, t: float, vehicle: int, event: str, **detail: Any) -> None:
        self.events.append(Event(t, vehicle, event, detail))
        extra = " ".join(f"{k}={v}" for k, v in detail.items())
        self._say(f"vehicle {vehicle}: {event} {extra}".rstrip())

    def _request_params(self) -> None:
        """ArduPlane profile: read AIRSPEED_MIN/MAX, and check the corridor fits them."""
        now = wall_monotonic_s()
        for tr in self.tracks.values():
            if tr.profile != "arduplane" or tr.params_checked or not tr.discovered:
                continue
            missing = [n for n in PARAM_NAMES if n not in tr.params]
            if missing and now - tr.param_request_wall >= 1.0:
                tr.param_request_wall = now
                for name in missing:
                    tr.link.send(
                        M.MAVLink_param_request_read_message(tr.sysid, 1, name.encode(), -1)
                    )
            if missing:
                continue
            tr.params_checked = True
            p = self.design.params
            lo, hi = tr.params["AIRSPEED_MIN"], tr.params["AIRSPEED_MAX"]
            if p.speed_min_m_s < lo - 1e-6 or p.speed_max_m_s > hi + 1e-6:
                raise ServiceAbort(
                    f"vehicle {tr.sysid}: the corridor's speeds [{p.speed_min_m_s:g}, "
                    f"{p.speed_max_m_s:g}] m/s do not fit its AIRSPEED_MIN..AIRSPEED_MAX = "
                    f"{lo:g}..{hi:g} m/s; set AIRSPEED_MIN <= {p.speed_min_m_s:g} and "
                    f"AIRSPEED_MAX >= {p.speed_max_m_s:g} on the vehicle"
                )
            self._say(f"vehicle {tr.sysid}: AIRSPEED_MIN..MAX {lo:g}..{hi:g} m/s fit the corridor")

    def _commandable(self, tr: Track, t: float) -> bool:
        """Only GUIDED accepts 43000/43002. An external vehicle is put in GUIDED once, as
        it joins; a vehicle that leaves GUIDED later is reported and left alone."""
        if tr.mode == MODE_GUIDED:
            if tr.paused:
                tr.paused = False
                self._event(t, tr.sysid, "guided_again")
            return not (tr.profile == "arduplane" and not tr.params_checked)
        if tr.mode is None:
            return False
        if tr.phase is Phase.JOIN and tr.join_started_t is None:
            if t - tr.mode_request_t >= 2.0:
                tr.mode_request_t = t
                tr.link.send(
                    M.MAVLink_command_long_message(
                        tr.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, MODE_GUIDED, 0, 0, 0, 0, 0
                    )
                )
                self._say(f"vehicle {tr.sysid}: in mode {tr.mode}, asking for GUIDED")
            return False
        if not tr.paused:
            tr.paused = True
            self._event(t, tr.sysid, "left_guided", mode=int(tr.mode))
        return False

    def _join(self, tr: Track, t: float, x: float, y: float) -> tuple[CourseCommand, float]:
        """Guide an external vehicle onto its lane: into its loiter slot, or onto the main
        lane at its assigned along-track position (x_m at t = 0, moving at V_m)."""
        if tr.join_started_t is None:
            tr.join_started_t = t
            self._event(t, tr.sysid, "join_started", lane=tr.lane)
        if tr.lane == "loiter":
            cmd, speed = self._loiter(tr, t, x, y)
            assert tr.slot is not None
            along = self.slots.along_track_error_m(tr.slot, t, x, y)
        else:
            cmd, speed, along = self._join_main(tr, t, x, y)
        settled = abs(cmd.cross_track_m) < JOIN_CROSS_TOL_M and abs(along) < JOIN_ALONG_TOL_M
        if not settled:
            tr.settled_since = None
        elif tr.settled_since is None:
            tr.settled_since = t
        elif t - tr.settled_since >= JOIN_SETTLE_S:
            tr.phase = Phase.LOITER if tr.lane == "loiter" else Phase.MAIN
            took = t - tr.join_started_t
            self._event(
                t,
                tr.sysid,
                "joined",
                lane=tr.lane,
                took_s=round(took, 2),
                along_error_m=round(along, 2),
                cross_track_m=round(cmd.cross_track_m, 2),
            )
            if tr.request_after_s is not None:
                tr.request_t = t + tr.request_after_s
        return cmd, speed

    def _join_main(
        self, tr: Track, t: float, x: float, y: float
    ) -> tuple[CourseCommand, float, float]:
        """Rendezvous with the vehicle's own point of the main lane (x_m + V_m t), which
        sits in the traffic's gap: far from it, fly at a point 150 m upstream of it (so
        the lane is met there, heading along it); near it, follow the lane and close the
        along-track error by speed. (course, speed, along-track error)."""
        p = self.design.params
        assert tr.x0_m is not None
        target_x = tr.x0_m + p.main_lane_speed_m_s * t
        along = x - target_x
        y_m = self.corridor.main_lane_y_m
        near = abs(along) < 150.0 and abs(y - y_m) < 60.0
        if near:
            cmd = follow(self.corridor.segments[Lane.MAIN], x, y, tr.course, tr.speed, self.gains)
            speed = p.main_lane_speed_m_s - 0.15 * along
        else:
            aim_x, aim_y = target_x - 150.0, y_m
            course = math.atan2(aim_y - y, aim_x - x)
            cmd = CourseCommand(
                course, self.gains.line_accel_m_s2 * 2.0, cross_track_m=y - y_m, along_m=along
            )
            behind = along < 0.0  # the point is ahead: catch up
            speed = p.speed_max_m_s if behind else p.main_lane_speed_m_s
        return cmd, min(max(speed, p.speed_min_m_s), p.speed_max_m_s), along

    def _loiter(self, tr: Track, t: float, x: float, y: float) -> tuple[CourseCommand, float]:
        p = self.design.params
        cmd = follow(self.corridor.segments[Lane.LOITER], x, y, tr.course, tr.speed, self.gains)
        assert tr.slot is not None
        err = self.slots.along_track_error_m(tr.slot, t, x, y)
        speed = slot_keeping_speed(err, p.slot_speed_m_s, p.speed_min_m_s, p.speed_max_m_s)
        return cmd, speed

    def _maybe_decide(self, tr: Track, t: float) -> None:
        if tr.request_t is None or tr.slot is None:
            return
        t_pass = self.slots.next_pass_of_d(tr.slot, t - self.frame_s / 2.0)
        if t_pass > t + self.frame_s / 2.0 or t_pass < tr.request_t - 1e-9:
            return
        if tr.last_pass_decided is not None and abs(t_pass - tr.last_pass_decided) < 1e-6:
            return
        tr.last_pass_decided = t_pass
        decision = plan_reinsertion(self.corridor, self._traffic(tr, t, t_pass), self.sc.planner)
        self.decisions.append(decision)
        if decision.kind is Kind.DEFER:
            self._event(t_pass, tr.sysid, "deferred", reason=decision.reason)
            return
        tr.decision = decision
        tr.phase = Phase.OUTGOING
        tr.seg, tr.s_out, tr.s_out_t = 0, 0.0, t_pass
        tr.request_t = None
        self._event(t_pass, tr.sysid, "left_loiter", kind=decision.kind.value)
        if decision.room is not None and decision.merge_t_s is not None:
            self.rooms.append((decision.room, decision.merge_t_s))

    def _traffic(self, out: Track, t: float, t_pass: float) -> Traffic:
        p = self.design.params
        ids: list[int] = []
        ups: list[float] = []
        speeds: list[float] = []
        others: list[RouteVehicle] = []
        loiter = self.corridor.loiter_route()
        for tr in self.tracks.values():
            if tr is out or tr.fix_t is None or tr.lost:
                continue
            x, y = tr.at(t_pass)
            if tr.phase is Phase.MAIN:
                ids.append(tr.sysid)
                ups.append(self.corridor.upstream_of_q_m(x))
                speeds.append(tr.speed)
            elif tr.phase is Phase.JOIN:
                continue  # not on a lane yet; nothing to predict it by
            elif tr.phase is Phase.OUTGOING and tr.decision is not None:
                merge = tr.decision.merge_t_s
                assert merge is not None
                # It will merge at its planned time: a main-lane vehicle from then on.
                ids.append(tr.sysid)
                ups.append(p.main_lane_speed_m_s * (merge - t_pass))
                speeds.append(p.main_lane_speed_m_s)
            else:
                s = (math.atan2(y, x) % (2 * math.pi)) * self.design.loiter_radius_m
                others.append(RouteVehicle(tr.sysid, loiter, s, p.slot_speed_m_s))
        return Traffic(
            t_s=t_pass,
            main_ids=tuple(ids),
            main_upstream_m=tuple(ups),
            main_speed_m_s=tuple(speeds),
            outgoing_id=out.sysid,
            outgoing_speed_m_s=out.speed,
            others=tuple(others),
        )

    def _outgoing(self, tr: Track, t: float, x: float, y: float) -> tuple[CourseCommand, float]:
        p = self.design.params
        route = self.corridor.outgoing_route()
        offsets = route.offsets_m
        seg = route.segments[tr.seg]
        local = seg.project(x, y).along_m
        s = offsets[tr.seg] + local
        marks = (self.corridor.outgoing_lane_m, self.corridor.outgoing_path_m)
        names = ("entered_transit_link", "merged")
        for mark, name in zip(marks, names, strict=True):
            if tr.s_out < mark <= s:
                frac = (mark - tr.s_out) / max(s - tr.s_out, 1e-9)
                t_cross = tr.s_out_t + frac * (t - tr.s_out_t)
                detail: dict[str, Any] = {}
                if name == "merged" and tr.decision is not None and tr.decision.merge_t_s:
                    detail["planned_t_s"] = round(tr.decision.merge_t_s, 3)
                self._event(t_cross, tr.sysid, name, **detail)
        tr.s_out, tr.s_out_t = s, t
        while tr.seg < len(route.segments) - 1 and s >= offsets[tr.seg + 1]:
            tr.seg += 1
        if s >= self.corridor.outgoing_path_m:
            tr.phase = Phase.MAIN
            cmd = follow(self.corridor.segments[Lane.MAIN], x, y, tr.course, tr.speed, self.gains)
            return cmd, p.main_lane_speed_m_s
        cmd = follow(route.segments[tr.seg], x, y, tr.course, tr.speed, self.gains)
        assert tr.decision is not None and tr.decision.merge_t_s is not None
        remaining = self.corridor.outgoing_path_m - s
        left = tr.decision.merge_t_s - t
        speed = required_speed_m_s(remaining, left, p.speed_min_m_s, p.speed_max_m_s)
        accel = 0.0
        prof = tr.decision.profile
        if prof is not None and prof.kind is ProfileKind.BLEND:
            # Re-solved every step: cruise, then hand the autopilot the final speed and
            # the acceleration to reach it with (43000's p3) once the change is due.
            a = self.sc.planner.accel_m_s2
            live = solve_profile(
                remaining,
                max(left, 1e-3),
                v_start_m_s=tr.speed,
                v_end_m_s=p.main_lane_speed_m_s,
                accel_m_s2=a,
                v_min_m_s=p.speed_min_m_s,
                v_max_m_s=p.speed_max_m_s,
            )
            if live is None or live.times_s[2] <= self.frame_s:
                speed, accel = p.main_lane_speed_m_s, (0.0 if live is None else a)
            else:
                speed = live.cruise_m_s
        tr.accel_cmd = accel
        return cmd, speed

    def _main_lane_speeds(self, t: float) -> dict[int, float]:
        v_m = self.design.params.main_lane_speed_m_s
        main = [tr for tr in self.tracks.values() if tr.phase is Phase.MAIN and tr.fix_t]
        out = {tr.sysid: v_m for tr in main}
        self.rooms = [(room, until) for room, until in self.rooms if t < until]
        if main and self.rooms:
            ids = np.array([tr.sysid for tr in main], dtype=np.int64)
            d = np.array([self.corridor.upstream_of_q_m(tr.at(t)[0]) for tr in main])
            speeds = np.array([tr.speed for tr in main])
            prev = np.array([self.last_main_cmd.get(tr.sysid, v_m) for tr in main])
            for room, _ in self.rooms:
                cmds = making_room_speeds(room, t, ids, d, speeds, prev)
                for k, sid in enumerate(ids.tolist()):
                    if sid in room.ahead_ids or sid in room.behind_ids:
                        out[sid] = float(cmds[k])
        p = self.design.params
        for sid, v in out.items():
            band = _band(v, p.speed_min_m_s, p.main_lane_speed_m_s, p.speed_max_m_s)
            before = self.last_main_cmd.get(sid, v_m)
            if band != _band(before, p.speed_min_m_s, p.main_lane_speed_m_s, p.speed_max_m_s):
                self._event(t, sid, "speed_command", speed_m_s=round(v, 2), to=band)
            self.last_main_cmd[sid] = v
        return out

    def _separation_estimate(self, t: float, ready: list[Track]) -> None:
        pts = [(tr.sysid, *tr.at(t)) for tr in ready if not tr.lost]
        for i in range(len(pts)):
            for j in range(i + 1, len(pts)):
                dist = math.hypot(pts[i][1] - pts[j][1], pts[i][2] - pts[j][2])
                if self.min_estimate is None or dist < self.min_estimate[0]:
                    self.min_estimate = (dist, t, (pts[i][0], pts[j][0]))
