"""``loiter-sitl takeoff CONNECTION``: an ArduPlane (SITL) vehicle from boot to GUIDED
flight, with progress shown.

The sequence of ../shared/MAVLINK.md: telemetry rates by SET_MESSAGE_INTERVAL, the
given parameters and TKOFF_ALT by PARAM_SET (each confirmed), then DO_SET_MODE
TAKEOFF and COMPONENT_ARM_DISARM repeated until both are ACCEPTED (arming FAILs with
an "Arm:" STATUSTEXT until the EKF is ready), checking the mode in HEARTBEAT because
simulated RC can override a mode change; wait for the altitude; then DO_SET_MODE
GUIDED, confirmed in HEARTBEAT.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Any, TextIO

from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.clock import Clock, WallClock
from bridge.edge import gcs_heartbeat
from bridge.links import Link
from transport import Poller

MODE_TAKEOFF = 13
MODE_GUIDED = 15


class TakeoffError(RuntimeError):
    pass


@dataclass
class VehicleView:
    sysid: int | None = None
    mode: int | None = None
    armed: bool = False
    relative_alt_m: float | None = None


class Takeoff:
    def __init__(
        self,
        link: Link,
        out: TextIO | None = None,
        timeout_s: float = 180.0,
        clock: Clock | None = None,
    ) -> None:
        self.link = link
        self.clock = clock or WallClock()
        self._poller = Poller(self.clock)
        self._poller.add(link.transport)
        self.out = out or sys.stdout
        self.timeout_s = timeout_s
        self.v = VehicleView()
        self.acks: dict[int, int] = {}
        self.params: dict[str, float] = {}
        self._last_hb = -1e9
        self._start = self.clock.monotonic_s()

    def say(self, text: str) -> None:
        print(f"[{self.clock.monotonic_s() - self._start:6.1f}s] {text}", file=self.out, flush=True)

    def _check_time(self, what: str) -> None:
        if self.clock.monotonic_s() - self._start > self.timeout_s:
            raise TakeoffError(f"timed out after {self.timeout_s:g} s {what}")

    def pump(self, duration_s: float) -> None:
        """Read the link for ``duration_s``, keeping our heartbeat going."""
        end = self.clock.monotonic_s() + duration_s
        while True:
            now = self.clock.monotonic_s()
            if now - self._last_hb >= 1.0:
                self.link.send(gcs_heartbeat())
                self._last_hb = now
            if self._poller.wait(min(now + 0.05, end)):
                for msg in self.link.receive():
                    self._handle(msg)
            if self.clock.monotonic_s() >= end:
                return

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" and msg.type != M.MAV_TYPE_GCS:
            if self.v.sysid is None:
                self.v.sysid = msg.get_srcSystem()
                self.say(
                    f"vehicle {self.v.sysid} found (autopilot {msg.autopilot}, type {msg.type})"
                )
            if msg.get_srcSystem() == self.v.sysid:
                self.v.mode = msg.custom_mode
                self.v.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        elif self.v.sysid is not None and msg.get_srcSystem() != self.v.sysid:
            return
        elif kind == "COMMAND_ACK":
            self.acks[msg.command] = msg.result
        elif kind == "STATUSTEXT":
            self.say(f"vehicle: {msg.text}")
        elif kind == "GLOBAL_POSITION_INT":
            self.v.relative_alt_m = msg.relative_alt / 1000.0
        elif kind == "PARAM_VALUE":
            self.params[msg.param_id] = msg.param_value

    def command(self, command: int, *params: float, wait_s: float = 2.0) -> int | None:
        assert self.v.sysid is not None
        p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
        self.acks.pop(command, None)
        self.link.send(M.MAVLink_command_long_message(self.v.sysid, 1, command, 0, *p))
        end = self.clock.monotonic_s() + wait_s
        while self.clock.monotonic_s() < end and command not in self.acks:
            self.pump(0.05)
        return self.acks.get(command)

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET until the vehicle's PARAM_VALUE confirms it."""
        assert self.v.sysid is not None
        self.params.pop(name, None)
        for _ in range(10):
            self.link.send(
                M.MAVLink_param_set_message(
                    self.v.sysid, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32
                )
            )
            self.pump(0.5)
            got = self.params.get(name)
            if got is not None and abs(got - value) < 1e-3 * max(1.0, abs(value)):
                self.say(f"{name} = {got:g}")
                return
        raise TakeoffError(
            f"the vehicle did not confirm {name} = {value:g} (last value {self.params.get(name)})"
        )

    def run(self, altitude_m: float, params: dict[str, float] | None = None) -> None:
        self.say(f"waiting for a vehicle on {self.link.connection}")
        while self.v.sysid is None:
            self._check_time("waiting for a HEARTBEAT")
            self.pump(0.2)
        for msg_id, hz in (
            (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5.0),
            (M.MAVLINK_MSG_ID_HEARTBEAT, 1.0),
        ):
            self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
        for name, value in {**(params or {}), "TKOFF_ALT": altitude_m}.items():
            self.set_param(name, value)
        while not (self.v.armed and self.v.mode == MODE_TAKEOFF):
            self._check_time("setting TAKEOFF and arming")
            if self.v.mode != MODE_TAKEOFF:
                r = self.command(M.MAV_CMD_DO_SET_MODE, 1, MODE_TAKEOFF)
                self.say(f"mode TAKEOFF: {_result(r)}")
            if not self.v.armed:
                r = self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                self.say(f"arm: {_result(r)}")
                if r != M.MAV_RESULT_ACCEPTED:
                    self.pump(2.0)
            self.pump(0.5)  # HEARTBEAT confirms (simulated RC can override the mode)
        self.say("armed in TAKEOFF: climbing")
        while (self.v.relative_alt_m or 0.0) < 0.9 * altitude_m:
            self._check_time("climbing")
            self.pump(0.5)
            self.say(f"altitude {self.v.relative_alt_m or 0.0:.0f} m")
        while self.v.mode != MODE_GUIDED:
            self._check_time("setting GUIDED")
            r = self.command(M.MAV_CMD_DO_SET_MODE, 1, MODE_GUIDED)
            self.say(f"mode GUIDED: {_result(r)}")
            self.pump(1.0)
        self.say(f"vehicle {self.v.sysid} is flying in GUIDED at {self.v.relative_alt_m:.0f} m")


def _result(code: int | None) -> str:
    if code is None:
        return "no COMMAND_ACK"
    e = M.enums["MAV_RESULT"].get(code)
    return e.name if e else str(code)
