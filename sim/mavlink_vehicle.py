"""The MAVLink face of each simulated vehicle: telemetry and command handling.

Thin edge: decoded pymavlink messages -> ``Fleet`` calls -> COMMAND_ACKs; fleet arrays
-> telemetry messages. MAVLink units (degE7, cdeg, mm, cm/s, compass degrees) appear
only here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.autopilot import PARAMS, Failsafe, Fleet, Mode, Result, math_to_compass_deg
from sim.clock import SimClock
from sim.dynamics import bank_angle_rad
from sim.geo import Origin

M = mavlink
COMPID = 1
FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 255
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)

DEFAULT_RATES_HZ: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 4.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    M.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}
"""Streams and their default rates; the telemetry rate option scales the fast ones."""

STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (
        M.MAVLINK_MSG_ID_SYS_STATUS,
        M.MAVLINK_MSG_ID_GPS_RAW_INT,
        M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    ),
    M.MAV_DATA_STREAM_POSITION: (
        M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    ),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
}

FTP_NAK = 129
FTP_ERR_FILE_NOT_FOUND = 10

ON_REQUEST = (
    M.MAVLINK_MSG_ID_HOME_POSITION,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
)


def accepts_target(target_system: int, target_component: int, sysid: int) -> bool:
    """Own id or broadcast, for the autopilot component or all components."""
    return target_system in (0, sysid) and target_component in (0, COMPID)


@dataclass
class Snapshot:
    """Per-tick geodetic position of the fleet, computed once for all messages."""

    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray


@dataclass
class VehicleMav:
    """One vehicle's MAVLink codec and stream schedule."""

    index: int
    sysid: int
    codec: mavlink.MAVLink
    intervals: dict[int, int] = field(default_factory=dict)
    """Message id -> period in ticks (0 = off)."""
    next_due: dict[int, int] = field(default_factory=dict)

    def pack(self, msg: Any) -> bytes:
        buf: bytes = msg.pack(self.codec)
        self.codec.seq = (self.codec.seq + 1) % 256
        return buf


Send = Callable[[int, bytes], None]
"""Send a packet from vehicle index i to all its peers."""


class FleetMavlink:
    """Telemetry and command handling for every vehicle of a fleet."""

    def __init__(
        self,
        fleet: Fleet,
        origin: Origin,
        clock: SimClock,
        send: Send,
        telemetry_hz: float = 10.0,
    ) -> None:
        self.fleet = fleet
        self.origin = origin
        self.clock = clock
        self.send = send
        self.vehicles: list[VehicleMav] = []
        for i, sid in enumerate(fleet.sysids):
            codec = mavlink.MAVLink(None, srcSystem=sid, srcComponent=COMPID)
            codec.robust_parsing = True
            v = VehicleMav(index=i, sysid=sid, codec=codec)
            for msg_id, hz in DEFAULT_RATES_HZ.items():
                if hz >= 4.0:
                    hz = telemetry_hz
                period = clock.ticks_for(1.0 / hz)
                v.intervals[msg_id] = period
                # Spread vehicles over the period so a big fleet does not burst.
                v.next_due[msg_id] = clock.ticks + (i % period)
            self.vehicles.append(v)
        self._snapshot: Snapshot | None = None
        self._snapshot_tick = -1
        home = fleet.home
        hl = origin.to_geodetic(home[:, 0], home[:, 1], home[:, 2])
        self.home_geo = Snapshot(hl[0], hl[1], hl[2])
        self.statustext_sent = 0
        self._served: list[int] = []

    # -- telemetry ---------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        if self._snapshot is None or self._snapshot_tick != self.clock.ticks:
            st = self.fleet.state
            lat, lon, alt = self.origin.to_geodetic(st.east_m, st.north_m, st.up_m)
            self._snapshot = Snapshot(lat, lon, alt)
            self._snapshot_tick = self.clock.ticks
        return self._snapshot

    def send_due(self) -> int:
        """Send every stream that is due at this tick; returns the packets sent."""
        now = self.clock.ticks
        sent = 0
        for v in self.vehicles:
            for msg_id, due in v.next_due.items():
                period = v.intervals.get(msg_id, 0)
                if period <= 0 or due > now:
                    continue
                v.next_due[msg_id] = now + period
                msg = self.build(v.index, msg_id)
                if msg is not None:
                    self.send(v.index, v.pack(msg))
                    sent += 1
        return sent

    def send_msg(self, i: int, msg: Any) -> None:
        self.send(i, self.vehicles[i].pack(msg))

    def statustext(self, i: int, text: str, severity: int = M.MAV_SEVERITY_WARNING) -> None:
        self.send_msg(i, M.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0))
        self.statustext_sent += 1

    def heartbeat(self, i: int) -> Any:
        f = self.fleet
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if f.mode[i] == Mode.GUIDED:
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if f.armed[i]:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        status = M.MAV_STATE_CRITICAL if f.failsafe[i] != Failsafe.NONE else M.MAV_STATE_ACTIVE
        return M.MAVLink_heartbeat_message(
            M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, int(f.mode[i]), status, 3
        )

    def build(self, i: int, msg_id: int) -> Any:
        f = self.fleet
        st = f.state
        boot_ms = self.clock.boot_ms() & 0xFFFFFFFF
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat(i)
        speed = float(st.speed_m_s[i])
        course = float(st.course_rad[i])
        hdg_deg = math_to_compass_deg(course)
        v_n, v_e = speed * math.sin(course), speed * math.cos(course)
        if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            s = self.snapshot()
            return M.MAVLink_global_position_int_message(
                boot_ms,
                round(s.lat_deg[i] * 1e7),
                round(s.lon_deg[i] * 1e7),
                round(s.alt_m[i] * 1000),
                round((s.alt_m[i] - self.home_geo.alt_m[i]) * 1000),
                round(v_n * 100),
                round(v_e * 100),
                0,
                round(hdg_deg * 100) % 36000,
            )
        if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return M.MAVLink_local_position_ned_message(
                boot_ms,
                float(st.north_m[i] - f.home[i, 1]),
                float(st.east_m[i] - f.home[i, 0]),
                float(-(st.up_m[i] - f.home[i, 2])),
                v_n,
                v_e,
                0.0,
            )
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            yaw = math.radians(hdg_deg)
            yaw = yaw - 2 * math.pi if yaw > math.pi else yaw
            roll = float(bank_angle_rad(np.asarray(st.lat_accel_m_s2[i])))
            yaw_rate = -float(st.lat_accel_m_s2[i]) / max(speed, 1e-3)
            return M.MAVLink_attitude_message(boot_ms, roll, 0.0, yaw, 0.0, 0.0, yaw_rate)
        if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
            s = self.snapshot()
            return M.MAVLink_vfr_hud_message(
                speed, speed, round(hdg_deg) % 360, 50, float(s.alt_m[i]), 0.0
            )
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (
                M.MAV_SYS_STATUS_SENSOR_3D_GYRO
                | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | M.MAV_SYS_STATUS_SENSOR_GPS
                | M.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
            )
            # No fence is configured, so it is never breached: ArduPilot then reports
            # the geofence bit as healthy (MAVProxy says "fence breach" otherwise).
            health = sensors | M.MAV_SYS_STATUS_GEOFENCE | M.MAV_SYS_STATUS_AHRS
            return M.MAVLink_sys_status_message(
                sensors, sensors, health, 250, 12600, 1500, 80, 0, 0, 0, 0, 0, 0
            )
        if msg_id == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            s = self.snapshot()
            return M.MAVLink_gps_raw_int_message(
                self.clock.unix_time_us(),
                M.GPS_FIX_TYPE_3D_FIX,
                round(s.lat_deg[i] * 1e7),
                round(s.lon_deg[i] * 1e7),
                round(s.alt_m[i] * 1000),
                80,
                120,
                round(speed * 100),
                round(hdg_deg * 100) % 36000,
                16,
            )
        if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return M.MAVLink_extended_sys_state_message(
                M.MAV_VTOL_STATE_UNDEFINED, M.MAV_LANDED_STATE_IN_AIR
            )
        if msg_id == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            return M.MAVLink_system_time_message(self.clock.unix_time_us(), boot_ms)
        if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            h = self.home_geo
            return M.MAVLink_home_position_message(
                round(h.lat_deg[i] * 1e7),
                round(h.lon_deg[i] * 1e7),
                round(h.alt_m[i] * 1000),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
                self.clock.unix_time_us(),
            )
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            sid = self.vehicles[i].sysid
            return M.MAVLink_autopilot_version_message(
                CAPABILITIES,
                FLIGHT_SW_VERSION,
                0,
                0,
                0,
                [0] * 8,
                [0] * 8,
                [0] * 8,
                0x1209,
                0x5741,
                sid,
                [0] * 18,
            )
        return None

    # -- commands -------------------------------------------------------------
    def ack(self, i: int, command: int, result: Result, requester: Any) -> None:
        self.send_msg(
            i,
            M.MAVLink_command_ack_message(
                command, int(result), 0, 0, requester.get_srcSystem(), requester.get_srcComponent()
            ),
        )

    def handle(self, msg: Any, served: list[int]) -> None:
        """Dispatch one decoded message to the vehicles it is addressed to among those
        ``served`` by the endpoint it arrived on."""
        self._served = served
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            for i in self._targets(msg):
                result = self._command(i, msg)
                self.ack(i, msg.command, result, msg)
        elif kind == "SET_MODE":
            for i in self._targets(msg, component=False):
                result = self.fleet.set_mode(i, self.clock.t_s, msg.custom_mode)
                self.ack(i, M.MAVLINK_MSG_ID_SET_MODE, result, msg)
        elif kind == "PARAM_REQUEST_LIST":
            for i in self._targets(msg):
                for k, name in enumerate(PARAMS):
                    self._param_value(i, name, k)
        elif kind == "PARAM_REQUEST_READ":
            for i in self._targets(msg):
                names = list(PARAMS)
                wanted: str | None = msg.param_id if msg.param_index < 0 else None
                if wanted is None and 0 <= msg.param_index < len(names):
                    wanted = names[msg.param_index]
                if wanted in PARAMS:
                    self._param_value(i, wanted, names.index(wanted))
        elif kind == "PARAM_SET":
            for i in self._targets(msg):
                name = msg.param_id
                if name in PARAMS:
                    self.fleet.set_param(i, name, float(msg.param_value))
                    self._param_value(i, name, list(PARAMS).index(name))
        elif kind == "REQUEST_DATA_STREAM":
            for i in self._targets(msg):
                self._data_stream(i, msg.req_stream_id, msg.req_message_rate, msg.start_stop)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            for i in self._targets(msg):
                self._velocity_target(i, msg)
        elif kind == "FILE_TRANSFER_PROTOCOL":
            for i in self._targets(msg):
                self._ftp_nak(i, msg)

    def _targets(self, msg: Any, component: bool = True) -> list[int]:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0) if component else 0
        if tc not in (0, COMPID):
            return []
        if ts == 0:
            return list(self._served)
        i = self.fleet.index.get(ts)
        return [i] if i is not None and i in self._served else []

    def _param_value(self, i: int, name: str, index: int) -> None:
        self.send_msg(
            i,
            M.MAVLink_param_value_message(
                name.encode(),
                float(self.fleet.params[i][name]),
                M.MAV_PARAM_TYPE_REAL32,
                len(PARAMS),
                index,
            ),
        )

    def _data_stream(self, i: int, stream: int, rate_hz: int, start: int) -> None:
        ids: tuple[int, ...]
        if stream == M.MAV_DATA_STREAM_ALL:
            ids = tuple(m for group in STREAM_GROUPS.values() for m in group)
        else:
            ids = STREAM_GROUPS.get(stream, ())
        v = self.vehicles[i]
        for msg_id in ids:
            period = self.clock.ticks_for(1.0 / rate_hz) if start and rate_hz > 0 else 0
            self._set_interval(v, msg_id, period)

    def _set_interval(self, v: VehicleMav, msg_id: int, period: int) -> None:
        v.intervals[msg_id] = period
        v.next_due[msg_id] = self.clock.ticks + (period if period > 0 else 0)

    def _velocity_target(self, i: int, msg: Any) -> None:
        ignore_velocity = (
            M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
        )
        if msg.type_mask & ignore_velocity:
            return
        speed = math.hypot(msg.vx, msg.vy)
        if speed <= 0:
            return
        course = math.atan2(msg.vx, msg.vy)  # NED: vx north, vy east -> east = 0, CCW
        self.fleet.velocity_setpoint(i, self.clock.t_s, speed, course)

    def _ftp_nak(self, i: int, msg: Any) -> None:
        """Answer MAVFTP with a NAK (no file system), so clients fall back to PARAM_*.

        Header: seq (uint16), session, opcode, size, req_opcode, burst_complete,
        padding, offset (uint32), then data; a NAK carries one error byte.
        """
        request = bytes(msg.payload)
        seq = int.from_bytes(request[0:2], "little")
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        reply[2] = request[2]  # session
        reply[3] = FTP_NAK
        reply[4] = 1  # one byte of error data
        reply[5] = request[3]  # the opcode being answered
        reply[12] = FTP_ERR_FILE_NOT_FOUND
        self.send_msg(
            i,
            M.MAVLink_file_transfer_protocol_message(
                0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)
            ),
        )

    def _command(self, i: int, msg: Any) -> Result:
        f = self.fleet
        t = self.clock.t_s
        c = msg.command
        p1, p2, p3 = msg.param1, msg.param2, msg.param3
        is_int = msg.get_type() == "COMMAND_INT"
        if c == M.MAV_CMD_GUIDED_CHANGE_SPEED:
            return f.guided_change_speed(i, t, p1, p2, p3)
        if c == M.MAV_CMD_GUIDED_CHANGE_HEADING:
            return f.guided_change_heading(i, t, p1, p2, p3)
        if c == M.MAV_CMD_DO_CHANGE_SPEED:
            return f.do_change_speed(i, t, p1, p2)
        if c == M.MAV_CMD_DO_SET_MODE:
            if not int(p1) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return Result.DENIED
            return f.set_mode(i, t, int(p2))
        if c == M.MAV_CMD_DO_REPOSITION:
            if not is_int:
                return Result.UNSUPPORTED
            lat, lon = msg.x / 1e7, msg.y / 1e7
            e, n, u = self.origin.to_enu(np.asarray(lat), np.asarray(lon), np.asarray(msg.z))
            up = (
                float(u)
                if msg.frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT)
                else (float(f.home[i, 2]) + msg.z)
            )
            return f.reposition(i, t, float(e), float(n), up)
        if c == M.MAV_CMD_GET_HOME_POSITION:
            self.send_msg(i, self.build(i, M.MAVLINK_MSG_ID_HOME_POSITION))
            return Result.ACCEPTED
        if c == M.MAV_CMD_REQUEST_MESSAGE:
            out = self.build(i, int(p1))
            if out is None:
                return Result.DENIED
            self.send_msg(i, out)
            return Result.ACCEPTED
        if c == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.send_msg(i, self.build(i, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
            return Result.ACCEPTED
        if c == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = int(p1), p2
            if self.build(i, msg_id) is None:
                return Result.DENIED
            v = self.vehicles[i]
            if interval_us < 0:
                period = 0
            elif interval_us == 0:
                hz = DEFAULT_RATES_HZ.get(msg_id, 0.0)
                period = self.clock.ticks_for(1.0 / hz) if hz > 0 else 0
            else:
                period = self.clock.ticks_for(interval_us / 1e6)
            self._set_interval(v, msg_id, period)
            return Result.ACCEPTED
        if c == M.MAV_CMD_COMPONENT_ARM_DISARM:
            return f.arm(i, p1 >= 0.5, force=int(p2) == 21196)
        return Result.UNSUPPORTED
