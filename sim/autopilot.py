"""ArduPlane-like GUIDED behaviour for a fleet, as arrays (no I/O, no pymavlink).

Each method that a MAVLink command maps to returns a ``Result`` with ArduPlane's
result codes; ``setpoints`` turns every vehicle's mode state into the speed and course
setpoints that ``dynamics.step`` flies. Angles inside are mathematical (east = 0,
counter-clockwise, radians); compass degrees appear only in the method arguments that
come from MAVLink.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from sim.dynamics import FleetState, FloatArray, Limits
from sim.kernels import KIND_CIRCLE, KIND_GUIDED, KIND_HOLD, fleet_tick, guided_setpoints
from sim.profiles import SIM_HDG_TAU_S
from units import G_M_S2, compass_to_math_rad


class Result(IntEnum):
    """MAV_RESULT values."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Mode(IntEnum):
    """ArduPlane custom modes the simulator flies."""

    MANUAL = 0
    CIRCLE = 1
    FBWA = 5
    CRUISE = 7
    RTL = 11
    LOITER = 12
    TAKEOFF = 13
    GUIDED = 15


HOLD_MODES = (Mode.MANUAL, Mode.FBWA, Mode.CRUISE)
"""No pilot in a simulation: these hold the current course and speed."""

MODE_KIND = np.full(max(Mode) + 1, KIND_CIRCLE, dtype=np.int8)
"""How the setpoint law treats each mode (``sim.kernels``), indexed by mode number."""
MODE_KIND[[int(m) for m in HOLD_MODES]] = KIND_HOLD
MODE_KIND[[int(Mode.GUIDED), int(Mode.TAKEOFF)]] = KIND_GUIDED


class Failsafe(IntEnum):
    NONE = 0
    HOLDING = 1
    """No setpoint for SIM_SP_TIMEOUT s: holding the last course and speed."""
    CIRCLING = 2
    """No setpoint for a further SIM_SP_HOLD s: circling where it is (mode LOITER)."""


# Members as module constants for the per-command paths: looking one up through its
# class goes through EnumType.__getattr__ on Python 3.11. The ones compared with numpy
# array elements as plain ints: numpy probes an IntEnum's type for its array protocol,
# through that same slow path, on every comparison.
_GUIDED, _HOLDING, _NONE = int(Mode.GUIDED), int(Failsafe.HOLDING), int(Failsafe.NONE)
_ACCEPTED, _FAILED, _DENIED = Result.ACCEPTED, Result.FAILED, Result.DENIED


@dataclass(frozen=True)
class ParamSpec:
    default: float
    lo: float
    hi: float
    doc: str


PARAMS: dict[str, ParamSpec] = {
    "SYSID_THISMAV": ParamSpec(1, 1, 255, "MAVLink system id (read at start)"),
    "AIRSPEED_MIN": ParamSpec(15.0, 5, 100, "minimum airspeed, m/s"),
    "AIRSPEED_MAX": ParamSpec(35.0, 5, 100, "maximum airspeed, m/s"),
    "AIRSPEED_CRUISE": ParamSpec(25.0, 5, 100, "cruise airspeed, m/s"),
    "ROLL_LIMIT_DEG": ParamSpec(45.0, 5, 80, "bank limit, deg (lateral acceleration g tan)"),
    "WP_LOITER_RAD": ParamSpec(80.0, 10, 1000, "loiter radius, m"),
    "SIM_ACCEL_MAX": ParamSpec(3.0, 0.1, 20, "simulator: speed change limit, m/s^2"),
    "SIM_HDG_TAU": ParamSpec(SIM_HDG_TAU_S, 0.1, 10, "simulator: course loop time constant, s"),
    "SIM_LAT_RATIO": ParamSpec(
        1.0, 0.3, 1.0, "simulator: achieved / demanded lateral acceleration (sideslip)"
    ),
    "SIM_ROLL_TAU": ParamSpec(0.0, 0.0, 5.0, "simulator: roll (bank) time constant, s (0 off)"),
    "SIM_THR_VMAX": ParamSpec(
        0.0, 0.0, 100.0, "simulator: top speed at full throttle, m/s (0: AIRSPEED_MAX)"
    ),
    "SIM_SP_TIMEOUT": ParamSpec(5.0, 0, 600, "simulator: GUIDED setpoint timeout, s (0 off)"),
    "SIM_SP_HOLD": ParamSpec(10.0, 0, 600, "simulator: hold before circling, s"),
    "TKOFF_ALT": ParamSpec(50.0, 5, 1000, "takeoff altitude above home, m"),
    "SIM_EKF_DELAY": ParamSpec(8.0, 0, 120, "simulator: seconds after boot before arming works"),
}

CLIMB_RATE_M_S = 5.0

FAILSAFE_GATE_S = 1e-6
"""The failsafe check runs from this long before the earliest deadline it could meet
(the check itself compares the silence with the timeout, as the deadline's sum may
round the other way)."""


@dataclass(frozen=True)
class VehicleInit:
    sysid: int
    east_m: float
    north_m: float
    up_m: float
    speed_m_s: float
    heading_deg: float


class Fleet:
    """N simulated aircraft: the dynamics state plus each autopilot's mode state."""

    def __init__(
        self,
        vehicles: list[VehicleInit],
        params: dict[str, float] | None = None,
        on_event: Callable[[int, str], None] | None = None,
        unique_ids: bool = True,
        arduplane: bool = False,
        on_ground: bool = False,
    ) -> None:
        """``unique_ids`` False allows a system id twice, for vehicles on separate links
        (like ArduPilot SITL instances that all keep sysid 1).

        ``arduplane``: start in GUIDED circling where each vehicle is (as ArduPlane does
        on entering GUIDED) and refuse the simulator-only velocity setpoint.
        ``on_ground``: start landed, disarmed, in MANUAL; arming fails until
        SIM_EKF_DELAY s after boot; TAKEOFF climbs to TKOFF_ALT and circles there.
        """
        if not vehicles:
            raise ValueError("a fleet needs at least one vehicle")
        ids = [v.sysid for v in vehicles]
        if unique_ids and len(set(ids)) != len(ids):
            dup = sorted({s for s in ids if ids.count(s) > 1})
            raise ValueError(f"vehicle system ids must be unique, {dup} repeat")
        for sid in ids:
            if not 1 <= sid <= 254:
                raise ValueError(f"system id {sid} outside 1..254 (255 is the GCS)")
        n = len(vehicles)
        self.sysids = ids
        base = {k: s.default for k, s in PARAMS.items()}
        for k, v in (params or {}).items():
            self._check_param(k, v)
            base[k] = v
        if base["AIRSPEED_MIN"] >= base["AIRSPEED_MAX"]:
            raise ValueError(
                f"AIRSPEED_MIN = {base['AIRSPEED_MIN']:g} must be below AIRSPEED_MAX = "
                f"{base['AIRSPEED_MAX']:g}"
            )
        self.params: list[dict[str, float]] = []
        self._param_arrays: dict[str, FloatArray] = {}
        for sid in ids:
            p = dict(base)
            p["SYSID_THISMAV"] = float(sid)
            self.params.append(p)
        self.state = FleetState.create(
            np.array([v.east_m for v in vehicles]),
            np.array([v.north_m for v in vehicles]),
            np.array([v.up_m for v in vehicles]),
            np.array([v.speed_m_s for v in vehicles]),
            np.array([compass_to_math_rad(v.heading_deg) for v in vehicles]),
        )
        self.limits = Limits.uniform(n, 1.0, 2.0, 1.0, 1.0)
        for i in range(n):
            self._apply_limits(i)
        self.home = np.stack([self.state.east_m, self.state.north_m, self.state.up_m], axis=1)
        self.mode = np.full(n, int(Mode.GUIDED), dtype=np.int16)
        self.armed = np.ones(n, dtype=bool)
        self.target_speed = np.clip(
            self.state.speed_m_s, self.limits.speed_min_m_s, self.limits.speed_max_m_s
        )
        self.speed_accel = np.zeros(n)
        self.min_groundspeed = np.zeros(n)
        self.speed_locked = np.zeros(n, dtype=bool)
        # Start as if a GCS had already set the initial course with 43002.
        self.hold_active = np.ones(n, dtype=bool)
        self.hold_course = self.state.course_rad.copy()
        self.hold_lat_accel = np.zeros(n)
        self.nav_east = self.state.east_m.copy()
        self.nav_north = self.state.north_m.copy()
        self.last_setpoint_s = np.zeros(n)
        self.failsafe = np.zeros(n, dtype=np.int8)
        self.on_event = on_event or (lambda i, text: None)
        self.arduplane = arduplane or on_ground
        self.landed = np.zeros(n, dtype=bool)
        self.t_s = 0.0
        self._failsafe_next_s = -math.inf
        """No failsafe can trigger before this time (recomputed when one might)."""
        self._taking_off = False
        if self.arduplane:
            self.hold_active[:] = False  # GUIDED with no heading hold: circle here
        if on_ground:
            self.landed[:] = True
            self.armed[:] = False
            self.mode[:] = int(Mode.MANUAL)
            self.state.speed_m_s[:] = 0.0
            self.target_speed[:] = self.param_array("AIRSPEED_CRUISE")

    @property
    def count(self) -> int:
        return len(self.sysids)

    # -- parameters -----------------------------------------------------------
    @staticmethod
    def _check_param(name: str, value: float) -> None:
        spec = PARAMS.get(name)
        if spec is None:
            raise KeyError(f"unknown parameter {name!r}; known: {', '.join(PARAMS)}")
        if not spec.lo <= value <= spec.hi or not math.isfinite(value):
            raise ValueError(f"parameter {name} = {value} outside [{spec.lo}, {spec.hi}]")

    def _apply_limits(self, i: int) -> None:
        p = self.params[i]
        self.limits.speed_min_m_s[i] = p["AIRSPEED_MIN"]
        self.limits.speed_max_m_s[i] = max(p["AIRSPEED_MAX"], p["AIRSPEED_MIN"] + 0.1)
        self.limits.accel_max_m_s2[i] = p["SIM_ACCEL_MAX"]
        self.limits.lat_accel_max_m_s2[i] = G_M_S2 * math.tan(math.radians(p["ROLL_LIMIT_DEG"]))
        self.limits.lat_ratio[i] = p["SIM_LAT_RATIO"]
        self.limits.roll_tau_s[i] = p["SIM_ROLL_TAU"]
        self.limits.throttle_speed_max_m_s[i] = p["SIM_THR_VMAX"]

    def param_array(self, name: str) -> FloatArray:
        """One parameter for every vehicle (cached until a parameter is set)."""
        cached = self._param_arrays.get(name)
        if cached is None:
            cached = np.array([p[name] for p in self.params])
            self._param_arrays[name] = cached
        return cached

    def set_param(self, i: int, name: str, value: float) -> bool:
        """Set a parameter; False if unknown or out of range (nothing changes)."""
        try:
            self._check_param(name, value)
        except (KeyError, ValueError):
            return False
        p = self.params[i]
        if (name == "AIRSPEED_MIN" and value >= p["AIRSPEED_MAX"]) or (
            name == "AIRSPEED_MAX" and value <= p["AIRSPEED_MIN"]
        ):
            return False  # the speed limits would cross
        if name == "SYSID_THISMAV":
            return True  # stored in ArduPilot until reboot; the simulator keeps its id
        self.params[i][name] = float(value)
        self._param_arrays.pop(name, None)
        self._failsafe_next_s = -math.inf
        self._apply_limits(i)
        return True

    # -- commands (ArduPlane semantics) ----------------------------------------
    def _setpoint_received(self, i: int, t_s: float) -> None:
        self.last_setpoint_s[i] = t_s
        timeout = self.params[i]["SIM_SP_TIMEOUT"]
        if timeout > 0:
            self._failsafe_next_s = min(self._failsafe_next_s, t_s + timeout - FAILSAFE_GATE_S)
        if self.failsafe[i] == _HOLDING:
            self.on_event(i, "GUIDED: setpoints resumed")
        self.failsafe[i] = _NONE

    def guided_change_speed(
        self, i: int, t_s: float, speed_type: float, speed_m_s: float, accel_m_s2: float
    ) -> Result:
        """MAV_CMD_GUIDED_CHANGE_SPEED (43000)."""
        if self.mode[i] != _GUIDED:
            return _FAILED
        if int(speed_type) != 0:
            return _DENIED
        if not self.limits.speed_min_m_s[i] <= speed_m_s <= self.limits.speed_max_m_s[i]:
            return _FAILED
        self.target_speed[i] = speed_m_s
        self.speed_accel[i] = max(accel_m_s2, 0.0)
        self.speed_locked[i] = True
        self._setpoint_received(i, t_s)
        return _ACCEPTED

    def guided_change_heading(
        self, i: int, t_s: float, heading_type: float, heading_deg: float, lat_accel: float
    ) -> Result:
        """MAV_CMD_GUIDED_CHANGE_HEADING (43002): 0 course, 1 heading, 2 release."""
        if self.mode[i] != _GUIDED:
            return _FAILED
        kind = int(heading_type)
        if kind == 2:
            self.hold_active[i] = False
            self.nav_east[i], self.nav_north[i] = self.state.east_m[i], self.state.north_m[i]
            self._setpoint_received(i, t_s)
            return _ACCEPTED
        if kind not in (0, 1) or not 0.0 <= heading_deg < 360.0:
            return _DENIED
        # No wind in the simulator: heading and course over ground coincide.
        self.hold_active[i] = True
        self.hold_course[i] = compass_to_math_rad(heading_deg)
        self.hold_lat_accel[i] = max(lat_accel, 0.0)
        self._setpoint_received(i, t_s)
        return _ACCEPTED

    def guided_setpoints(
        self,
        t_s: float,
        idx: np.ndarray,
        is_speed: np.ndarray,
        p1: np.ndarray,
        p2: np.ndarray,
        p3: np.ndarray,
    ) -> np.ndarray | None:
        """A run of 43000 (``is_speed``) and 43002 setpoints in one compiled pass
        (``sim.kernels.guided_setpoints``): row ``k`` ``guided_change_speed`` or
        ``guided_change_heading`` of vehicle ``idx[k]`` with parameters 1 to 3, in
        order, its parameters first checked to be numbers. Their MAV_RESULTs; None, and
        nothing done, when a vehicle of the run is holding after a setpoint timeout
        (its resume is an event: take such a run one at a time)."""
        if (self.failsafe[idx] == _HOLDING).any():
            return None
        st, lim = self.state, self.limits
        results = np.empty(idx.size, dtype=np.int64)
        check = guided_setpoints(
            idx, is_speed, p1, p2, p3, t_s, _GUIDED, self.mode,
            lim.speed_min_m_s, lim.speed_max_m_s,
            self.target_speed, self.speed_accel, self.speed_locked,
            self.hold_active, self.hold_course, self.hold_lat_accel,
            self.nav_east, self.nav_north, st.east_m, st.north_m,
            self.last_setpoint_s, self.failsafe,
            np.asarray(self.param_array("SIM_SP_TIMEOUT"), dtype=np.float64),
            FAILSAFE_GATE_S, results,
        )  # fmt: skip
        self._failsafe_next_s = min(self._failsafe_next_s, check)
        return results

    def do_change_speed(self, i: int, t_s: float, speed_type: float, speed_m_s: float) -> Result:
        """MAV_CMD_DO_CHANGE_SPEED (178): 0 airspeed, 1 minimum groundspeed."""
        if self.mode[i] != Mode.GUIDED:
            return Result.FAILED
        kind = int(speed_type)
        if speed_m_s < 0:  # -1: no change
            return Result.ACCEPTED
        if kind == 1:
            self.min_groundspeed[i] = min(speed_m_s, self.limits.speed_max_m_s[i])
            self._setpoint_received(i, t_s)
            return Result.ACCEPTED
        if kind not in (0, 2):
            return Result.DENIED
        if not self.limits.speed_min_m_s[i] <= speed_m_s <= self.limits.speed_max_m_s[i]:
            return Result.FAILED
        if not self.speed_locked[i]:  # after 43000, ignored until GUIDED is re-entered
            self.target_speed[i] = speed_m_s
            self.speed_accel[i] = 0.0
        self._setpoint_received(i, t_s)
        return Result.ACCEPTED

    def set_mode(self, i: int, t_s: float, custom_mode: int) -> Result:
        try:
            mode = Mode(custom_mode)
        except ValueError:
            return Result.FAILED
        was = self.mode[i]
        self.mode[i] = int(mode)
        self._failsafe_next_s = -math.inf
        self._taking_off = bool(np.any(self.mode == Mode.TAKEOFF))
        if mode is Mode.GUIDED and was != Mode.GUIDED:
            # Entering GUIDED: circle the current position; speed commands apply again.
            self.speed_locked[i] = False
            self.hold_active[i] = False
            self.min_groundspeed[i] = 0.0
            self.nav_east[i], self.nav_north[i] = self.state.east_m[i], self.state.north_m[i]
            self.last_setpoint_s[i] = t_s
            self.failsafe[i] = Failsafe.NONE
        elif mode in (Mode.LOITER, Mode.CIRCLE) and was != mode:
            self.nav_east[i], self.nav_north[i] = self.state.east_m[i], self.state.north_m[i]
        elif mode is Mode.RTL:
            self.nav_east[i], self.nav_north[i] = self.home[i, 0], self.home[i, 1]
        if mode is not Mode.GUIDED:
            self.hold_active[i] = False
        if was != mode:
            self.on_event(i, f"mode {Mode(int(was)).name} -> {mode.name}")
        return Result.ACCEPTED

    def reposition(self, i: int, t_s: float, east_m: float, north_m: float, up_m: float) -> Result:
        """MAV_CMD_DO_REPOSITION (192): GUIDED to a point, then circle it."""
        if not self.armed[i]:
            return Result.FAILED
        if self.mode[i] != Mode.GUIDED:
            self.set_mode(i, t_s, Mode.GUIDED)
        self.hold_active[i] = False
        self.nav_east[i], self.nav_north[i] = east_m, north_m
        if math.isfinite(up_m):
            self.state.up_m[i] = up_m
        self._setpoint_received(i, t_s)
        return Result.ACCEPTED

    def velocity_setpoint(self, i: int, t_s: float, speed_m_s: float, course_rad: float) -> Result:
        """Simulator-only combined speed + course setpoint (SET_POSITION_TARGET_LOCAL_NED);
        ignored in the ArduPlane-compatible profile, as ArduPlane ignores it."""
        if self.mode[i] != Mode.GUIDED or self.arduplane:
            return Result.FAILED
        self.target_speed[i] = float(
            np.clip(speed_m_s, self.limits.speed_min_m_s[i], self.limits.speed_max_m_s[i])
        )
        self.speed_accel[i] = 0.0
        self.hold_active[i] = True
        self.hold_course[i] = course_rad
        self.hold_lat_accel[i] = 0.0
        self._setpoint_received(i, t_s)
        return Result.ACCEPTED

    def arm(self, i: int, arm: bool, force: bool) -> Result:
        if arm:
            if self.armed[i]:
                return Result.ACCEPTED
            if self.t_s < self.params[i]["SIM_EKF_DELAY"] and self.landed[i] and not force:
                self.on_event(i, "Arm: waiting for EKF to be ready")
                return Result.FAILED
            self.armed[i] = True
            self.on_event(i, "Arming motors")
            return Result.ACCEPTED
        if not force and not self.landed[i]:
            return Result.FAILED  # ArduPlane refuses to disarm in flight unless forced
        self.armed[i] = False
        return Result.ACCEPTED

    def _takeoff(self, dt_s: float) -> None:
        """TAKEOFF mode: launch at V_min, climb to TKOFF_ALT, then circle there."""
        climbing = (self.mode == Mode.TAKEOFF) & self.armed
        for i in np.flatnonzero(climbing).tolist():
            target = self.home[i, 2] + self.params[i]["TKOFF_ALT"]
            if self.landed[i]:
                self.landed[i] = False
                self.state.speed_m_s[i] = self.limits.speed_min_m_s[i]
                self.hold_active[i] = True
                self.hold_course[i] = self.state.course_rad[i]
                self.on_event(i, "Takeoff started")
            if self.state.up_m[i] < target - 1e-6:
                self.state.up_m[i] = min(target, self.state.up_m[i] + CLIMB_RATE_M_S * dt_s)
                if self.state.up_m[i] >= target - 1e-6:
                    self.hold_active[i] = False
                    self.nav_east[i], self.nav_north[i] = (
                        self.state.east_m[i],
                        self.state.north_m[i],
                    )
                    self.on_event(i, f"Takeoff complete at {self.params[i]['TKOFF_ALT']:g} m")

    # -- every tick ------------------------------------------------------------
    def check_failsafe(self, t_s: float) -> None:
        """Hold after SIM_SP_TIMEOUT s without a setpoint in GUIDED, circle (LOITER)
        after SIM_SP_HOLD s more."""
        timeout = self.param_array("SIM_SP_TIMEOUT")
        hold = self.param_array("SIM_SP_HOLD")
        silent_all = t_s - self.last_setpoint_s
        stage = self.failsafe
        watch = (timeout > 0) & (self.mode == Mode.GUIDED)
        due = watch & (
            ((stage == Failsafe.NONE) & (silent_all >= timeout))
            | ((stage == Failsafe.HOLDING) & (silent_all >= timeout + hold))
        )
        for i in np.flatnonzero(due).tolist():
            silent = float(silent_all[i])
            if self.failsafe[i] == Failsafe.NONE:
                self.failsafe[i] = Failsafe.HOLDING
                self.on_event(i, f"GUIDED: no setpoint {silent:.1f} s, holding course")
            elif self.failsafe[i] == Failsafe.HOLDING:
                self.set_mode(i, t_s, Mode.LOITER)
                self.failsafe[i] = Failsafe.CIRCLING
                self.on_event(i, f"GUIDED: no setpoint {silent:.1f} s, circling (LOITER)")
        watch = (timeout > 0) & (self.mode == Mode.GUIDED)
        deadline = np.where(
            watch & (stage == Failsafe.NONE),
            self.last_setpoint_s + timeout,
            np.where(
                watch & (stage == Failsafe.HOLDING), self.last_setpoint_s + timeout + hold, math.inf
            ),
        )
        self._failsafe_next_s = float(deadline.min()) - FAILSAFE_GATE_S

    def step(self, t_s: float, dt_s: float) -> None:
        """One physics tick: failsafes, takeoff, then every vehicle's setpoint law and
        dynamics (``sim.kernels.fleet_tick``). The law: a pilot mode holds its course
        and speed; GUIDED (and TAKEOFF) flies its course hold when one is active, at
        most its lateral-acceleration setpoint, else circles its nav point; LOITER,
        CIRCLE and RTL circle their nav point clockwise at WP_LOITER_RAD (a vector field
        with feed-forward turn rate within two radii); the speed setpoint is the target
        speed, at least the minimum groundspeed."""
        self.t_s = t_s
        if t_s >= self._failsafe_next_s:
            self.check_failsafe(t_s)
        if self._taking_off:
            self._takeoff(dt_s)
        args: tuple[Any, ...] = (*self.tick_arrays(), dt_s)
        fleet_tick(*args)

    def tick_arrays(self) -> tuple[Any, ...]:
        """``sim.kernels.fleet_tick``'s arguments but the tick: the state it advances in
        place and what the setpoint law reads."""
        st, lim = self.state, self.limits
        return (
            st.east_m, st.north_m, st.speed_m_s, st.course_rad, st.lat_accel_m_s2,
            MODE_KIND[self.mode], self.landed,
            self.hold_active, self.hold_course, self.hold_lat_accel,
            self.nav_east, self.nav_north,
            self.target_speed, self.min_groundspeed, self.speed_accel,
            lim.speed_min_m_s, lim.speed_max_m_s, lim.accel_max_m_s2, lim.lat_accel_max_m_s2,
            self.param_array("WP_LOITER_RAD"), self.param_array("SIM_HDG_TAU"),
            lim.lat_ratio, lim.roll_tau_s, lim.throttle_speed_max_m_s,
        )  # fmt: skip

    def plain_tick(self, t_s: float) -> bool:
        """Whether ``step(t_s, ...)`` would do nothing but the setpoint law and the
        dynamics (no failsafe to check, no takeoff), so that several such ticks can run
        in one compiled call (``sim.kernels.frame_ticks``)."""
        return t_s < self._failsafe_next_s and not self._taking_off
