"""The ground station's MAVLink edge: messages <-> typed values with units.

Inbound, ``Decoder.decode_frame`` (a checked frame; the per-frame messages unpacked
with ``struct``, the rest through pymavlink) and ``Decoder.decode`` (a pymavlink
message) give one of ``Fix`` (a position
fix in corridor metres and radians, stamped in scenario seconds), ``Heartbeat``,
``Ack``, ``ParamValue``, ``StatusText`` or ``FrameMarker`` (the simulator's lockstep
TIMESYNC). Outbound, ``Commander`` turns each vehicle's setpoints into the commands
ArduPlane takes in GUIDED (43000 speed, 43002 course), sent on change and at a
keep-alive rate, and books every COMMAND_ACK. MAVLink's units (degE7, mm, cm/s, compass
degrees) and pymavlink appear only here and in the station loop that carries bytes.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.corridor.frames import GeoAnchor
from bridge.guidance.fleet import Setpoint
from bridge.guidance.limits import wire_speed
from mavcodec import Frame, FrameReader, payload_dtype

GCS_SYSID = 255
GCS_COMPID = M.MAV_COMP_ID_MISSIONPLANNER
MAX_FIX_SPEED_CM_S = 20_000
"""200 m/s: a GLOBAL_POSITION_INT faster than this is not a fixed wing's."""
CMD_HEADING = int(M.MAV_CMD_GUIDED_CHANGE_HEADING)
CMD_SPEED = int(M.MAV_CMD_GUIDED_CHANGE_SPEED)
KEEPALIVE_S = 1.0
RTT_GAIN = 0.1
"""Smoothing of the command round trip (an exponential average, about 10 ACKs)."""
MISS_GAIN = 0.05
"""Smoothing of the missed-ACK rate (about 20 commands)."""
COPY_MISS_RATES = (0.05, 0.25)
"""Missed-ACK rates from which each command goes out twice, and three times."""
ACK_PEAK_DECAY = 0.95
"""The peak change-to-ACK time decays by this factor at each sample that does not raise
it."""
CONFIRM_ACK_S = 0.05
"""On a link where a changed setpoint takes this long to be acknowledged (delayed,
jittery or lossy: an older command can arrive after a newer one and override it until
the next keep-alive), a changed setpoint is sent once more when the link's peak
change-to-ACK time has passed, so that the newest value lands last. In lockstep on a
clean link it is 0 (the ACK is read before the next frame)."""
CONFIRM_MAX_S = 1.0
RETRY_S = 0.1
"""A command not acknowledged this long after it went out is sent again (the link may
have lost it, or its ACK)."""
_QUIET_COURSE_RAD = math.radians(0.2)
"""Course changes below this (and the rounding) never reach the 0.25 degree resend."""
MODE_GUIDED = 15
CMD_SET_MESSAGE_INTERVAL = M.MAV_CMD_SET_MESSAGE_INTERVAL
UNREAD_STREAMS = (
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    M.MAVLINK_MSG_ID_ATTITUDE,
    M.MAVLINK_MSG_ID_VFR_HUD,
    M.MAVLINK_MSG_ID_SYS_STATUS,
    M.MAVLINK_MSG_ID_GPS_RAW_INT,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    M.MAVLINK_MSG_ID_SYSTEM_TIME,
)
"""Telemetry the station does not read (it reads HEARTBEAT and GLOBAL_POSITION_INT):
with ``trim_telemetry`` it turns these off on each simulated vehicle it discovers."""

# Wire layouts (pymavlink's own formats) of the messages that arrive every frame.
FIX_MSG_ID = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
"""The message a position fix comes in (``Decoder.fix_frames`` reads runs of it)."""
_GPI = M.MAVLink_global_position_int_message.unpacker
_GPI_ROWS = payload_dtype(M.MAVLink_global_position_int_message)
FIX_ROWS = _GPI_ROWS
"""The row layout of GLOBAL_POSITION_INT payloads at full length."""
_TIMESYNC_ID = M.MAVLINK_MSG_ID_TIMESYNC
_TIMESYNC = struct.Struct("<qq")  # tc1, ts1 (then the target extensions)
_HEARTBEAT_ID = M.MAVLINK_MSG_ID_HEARTBEAT
_HEARTBEAT = struct.Struct("<IBB")  # custom_mode, type, autopilot (then the rest)
ACK_MSG_ID = M.MAVLINK_MSG_ID_COMMAND_ACK
_ACK = struct.Struct("<HB")  # command, result (then the extensions)


@dataclass(slots=True)
class Fix:
    t_s: float
    x_m: float
    y_m: float
    up_m: float
    speed_m_s: float
    course_rad: float
    """Corridor course: 0 = +x (the main-lane flow), counter-clockwise."""


@dataclass(slots=True)
class Heartbeat:
    custom_mode: int
    autopilot: int
    vehicle_type: int

    @property
    def is_gcs(self) -> bool:
        return self.vehicle_type == int(M.MAV_TYPE_GCS)

    @property
    def is_arduplane(self) -> bool:
        return self.autopilot == int(M.MAV_AUTOPILOT_ARDUPILOTMEGA) and self.vehicle_type == int(
            M.MAV_TYPE_FIXED_WING
        )


@dataclass(slots=True)
class Ack:
    command: int
    result: int

    @property
    def accepted(self) -> bool:
        return self.result == int(M.MAV_RESULT_ACCEPTED)


@dataclass(frozen=True, slots=True)
class ParamValue:
    name: str
    value: float


@dataclass(frozen=True, slots=True)
class StatusText:
    text: str


@dataclass(slots=True)
class FrameMarker:
    """The simulator's lockstep request: the frame at ``t_ns`` of simulated time is done."""

    t_ns: int


Inbound = Fix | Heartbeat | Ack | ParamValue | StatusText | FrameMarker


@dataclass(frozen=True)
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


_LAT_E7_MAX, _LON_E7_MAX = 900_000_000, 1_800_000_000
"""The globe, in GLOBAL_POSITION_INT's degE7."""
_FIX_BOUNDS = (_LAT_E7_MAX, _LON_E7_MAX, float(MAX_FIX_SPEED_CM_S))
"""A plausible fix's bounds, as ``Decoder.fixes`` checks a frame of them."""


def _plausible(lat_e7: int, lon_e7: int, speed_cm_s: float) -> bool:
    """A fix on the globe, at a speed a fixed wing flies (``Decoder.fixes`` makes the
    same check on a frame's arrays)."""
    return (
        abs(lat_e7) <= _LAT_E7_MAX
        and abs(lon_e7) <= _LON_E7_MAX
        and speed_cm_s <= MAX_FIX_SPEED_CM_S
    )


class Decoder:
    """pymavlink messages -> typed values, in the corridor frame of ``anchor``.

    A fix is stamped with the vehicle's own clock (``time_boot_ms``); the station maps
    that to scenario time (in lockstep the simulator's clock is scenario time).
    """

    def __init__(self, anchor: GeoAnchor) -> None:
        self.anchor = anchor
        self.bad_fixes = 0
        self.bad_values = 0

    def load_kernels(self) -> None:
        """Load the compiled conversion of a batch of fixes (numba's first call in a
        process costs about 0.3 s): before the flight, not in its first frame."""
        # Fixes come in read-only rows (frames' payloads) and writable ones (in process),
        # and a one-row column is contiguous to numba: three signatures.
        size = 2 * _GPI_ROWS.itemsize
        for rows in (
            np.frombuffer(bytes(size), _GPI_ROWS),
            np.zeros(2, _GPI_ROWS),
            np.zeros(1, _GPI_ROWS),
        ):
            self.fixes(
                rows["time_boot_ms"], rows["lat"], rows["lon"], rows["alt"], rows["vx"], rows["vy"]
            )

    def fix(
        self, time_boot_ms: int, lat_e7: int, lon_e7: int, alt_mm: int, vx_cm_s: int, vy_cm_s: int
    ) -> Fix | None:
        """GLOBAL_POSITION_INT's fields (north ``vx``, east ``vy``) -> a corridor fix;
        None (counted in ``bad_fixes``) for a position off the globe or a speed no
        fixed wing flies."""
        if not _plausible(lat_e7, lon_e7, math.hypot(vx_cm_s, vy_cm_s)):
            self.bad_fixes += 1
            return None
        x, y, up, speed, course = self.anchor.fix_to_corridor(
            lat_e7, lon_e7, alt_mm, vx_cm_s, vy_cm_s
        )
        return Fix(time_boot_ms / 1000.0, x, y, up, speed, course)

    def fixes(
        self,
        time_boot_ms: np.ndarray,
        lat_e7: np.ndarray,
        lon_e7: np.ndarray,
        alt_mm: np.ndarray,
        vx_cm_s: np.ndarray,
        vy_cm_s: np.ndarray,
    ) -> list[Fix | None]:
        """``fix`` for a frame's GLOBAL_POSITION_INT rows at once, the same values: the
        conversion and the plausibility check in one compiled loop
        (``GeoAnchor.fixes_to_corridor``), the fixes made by one ``map``."""
        columns, good, bad = self.anchor.fixes_to_corridor(
            time_boot_ms, lat_e7, lon_e7, alt_mm, vx_cm_s, vy_cm_s, _FIX_BOUNDS
        )
        out: list[Fix | None] = list(map(Fix, *columns.tolist()))
        if bad:
            for k in np.flatnonzero(~good).tolist():
                out[k] = None
                self.bad_fixes += 1
        return out

    def fix_frames(self, payloads: list[bytes]) -> list[Fix | None]:
        """``fix`` for the payloads of many GLOBAL_POSITION_INT frames at once (full
        length, as ``Frame.payload`` has them): the same values as one at a time."""
        return self.fix_payloads(b"".join(payloads))

    def fix_payloads(self, rows_bytes: bytes) -> list[Fix | None]:
        """``fix_frames`` for the payloads already one after another (``Rows``)."""
        rows = np.frombuffer(rows_bytes, dtype=_GPI_ROWS)
        return self.fixes(
            rows["time_boot_ms"], rows["lat"], rows["lon"], rows["alt"], rows["vx"], rows["vy"]
        )

    def fix_frame(self, frame: Frame) -> Fix | None:
        """``fix`` for one GLOBAL_POSITION_INT frame, unpacked with one ``struct`` call."""
        return self.fix_payload(frame.payload)

    def fix_payload(self, payload: bytes) -> Fix | None:
        """``fix_frame`` for a frame's payload (full length)."""
        t_ms, lat, lon, alt, _rel, vx, vy, _vz, _hdg = _GPI.unpack(payload)
        return self.fix(t_ms, lat, lon, alt, vx, vy)

    @staticmethod
    def acks(payloads: bytes, count: int) -> list[Ack]:
        """The COMMAND_ACKs of ``count`` payloads one after another at one length (a
        datagram of them as ``Rows``), as ``decode_frame`` decodes each."""
        size = len(payloads) // count
        rows = struct.iter_unpack(f"<HB{size - _ACK.size}x", payloads)
        return [Ack(command, result) for command, result in rows]

    def decode_frame(self, frame: Frame, reader: FrameReader) -> Inbound | None:
        """A checked frame -> a typed value: the messages every frame brings unpacked
        here with one ``struct`` call each, the rest through pymavlink."""
        mid = frame.msg_id
        if mid == FIX_MSG_ID:
            return self.fix_frame(frame)
        if mid == _TIMESYNC_ID:
            tc1, ts1 = _TIMESYNC.unpack_from(frame.payload)
            return FrameMarker(ts1) if tc1 == 0 else None
        if mid == _HEARTBEAT_ID:
            custom_mode, mav_type, autopilot = _HEARTBEAT.unpack_from(frame.payload)
            return Heartbeat(custom_mode, autopilot, mav_type)
        if mid == ACK_MSG_ID:
            command, result = _ACK.unpack_from(frame.payload)
            return Ack(command, result)
        if mid not in _DECODED_IDS:
            return None  # a message the station does not read: no pymavlink object for it
        msg = reader.decode(frame)
        return None if msg is None else self.decode(msg)

    def decode(self, msg: Any) -> Inbound | None:
        """A pymavlink message -> a typed value; None for any message the station does
        not read (``decode_frame`` reads only ``_DECODED_IDS`` through pymavlink)."""
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            return self.fix(msg.time_boot_ms, msg.lat, msg.lon, msg.alt, msg.vx, msg.vy)
        if kind == "HEARTBEAT":
            return Heartbeat(int(msg.custom_mode), int(msg.autopilot), int(msg.type))
        if kind == "COMMAND_ACK":
            return Ack(int(msg.command), int(msg.result))
        if kind == "PARAM_VALUE":
            value = float(msg.param_value)
            if not math.isfinite(value):
                self.bad_values += 1
                return None
            return ParamValue(str(msg.param_id), value)
        if kind == "STATUSTEXT":
            return StatusText(str(msg.text))
        if kind == "TIMESYNC" and msg.tc1 == 0:
            return FrameMarker(int(msg.ts1))
        return None


_DECODED_IDS = frozenset({M.MAVLINK_MSG_ID_PARAM_VALUE, M.MAVLINK_MSG_ID_STATUSTEXT})
"""What ``decode_frame`` reads through pymavlink (``decode``): the messages ``decode``
makes a value of that are not unpacked with ``struct`` first. A vehicle's other
telemetry (ArduPlane streams dozens of messages the station does not read) is not
decoded at all."""


# -- outbound -----------------------------------------------------------------------
_F32 = struct.Struct("<f")


def wire_float(value: float) -> float:
    """A value as a MAVLink float parameter carries it (float32: rounded to nearest;
    past float32's range, an infinity, as numpy casts it)."""
    try:
        return float(_F32.unpack(_F32.pack(value))[0])
    except OverflowError:
        return math.copysign(math.inf, value)


_F32S = tuple(struct.Struct(f"<{n}f") for n in range(8))
"""float32 packing of 0 to 7 parameters at once."""
_ZEROS = (0.0,) * 7


def command_long(target: int, command: int, *params: float) -> Any:
    """COMMAND_LONG to ``target``'s autopilot, its parameters as the wire carries them
    (each ``wire_float``, all in one ``struct`` call; the rest 0)."""
    f32 = _F32S[len(params)]
    try:
        p = f32.unpack(f32.pack(*params))
    except OverflowError:
        p = tuple(map(wire_float, params))
    return M.MAVLink_command_long_message(target, 1, command, 0, *p, *_ZEROS[len(params) :])


def message_interval(target: int, msg_id: int, interval_us: float) -> Any:
    """MAV_CMD_SET_MESSAGE_INTERVAL: -1 stops the stream, 0 restores its default rate."""
    return command_long(target, M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)


def set_mode_guided(target: int) -> Any:
    return command_long(target, M.MAV_CMD_DO_SET_MODE, 1, MODE_GUIDED)


def release_heading(target: int) -> Any:
    return command_long(target, M.MAV_CMD_GUIDED_CHANGE_HEADING, 2, 0, 0)


def param_request(target: int, name: str) -> Any:
    return M.MAVLink_param_request_read_message(target, 1, name.encode(), -1)


def gcs_heartbeat() -> Any:
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def frame_answer(t_ns: int) -> Any:
    return M.MAVLink_timesync_message(1, t_ns)


class Commander:
    """One vehicle's setpoints as 43000/43002: sent on change and every ``KEEPALIVE_S``,
    with the ACKs booked; refusals go to ``on_refusal``."""

    def __init__(
        self,
        target: int,
        anchor: GeoAnchor,
        send: Callable[[Any], None],
        on_refusal: Callable[[Refusal], None],
        speed_limits_m_s: tuple[float, float] | None = None,
    ) -> None:
        """``speed_limits_m_s``: the vehicle's accepted airspeeds; speeds are sent on
        the 0.01 m/s grid at least 0.01 m/s inside them (``wire_speed``)."""
        self.target = target
        self.speed_limits_m_s = speed_limits_m_s
        self.anchor = anchor
        self.send = send
        self.on_refusal = on_refusal
        self.speed_m_s: float | None = None
        self.speed_sent_t_s = -math.inf
        self.speed_accel_m_s2 = 0.0
        self.heading_deg: float | None = None
        self.lat_accel_m_s2: float | None = None
        self.course_sent_t_s = -math.inf
        self.unacked: dict[int, float] = {}
        self.sent = 0
        self.acked = 0
        self.retries = 0
        self.rtt_s = 0.0
        """Smoothed command round trip (send to ACK), on the station's clock."""
        self.miss_rate = 0.0
        """Smoothed share of commands that needed a retry (no ACK in time)."""
        self.ack_peak_s = 0.0
        """The longest recent time from a setpoint's change to its first ACK, retries
        included (decaying: ``ACK_PEAK_DECAY``)."""
        self.confirms = 0
        """Changed setpoints sent once more on a delaying link (``CONFIRM_ACK_S``)."""
        self._confirm_at: dict[int, float] = {}
        self._changed_t_s: dict[int, float] = {}
        # What ``fly`` was given when each command last went out (for its quick check).
        self._course_raw: tuple[float, float] | None = None
        self._speed_raw: tuple[float, float] | None = None
        self._last_msg: dict[int, tuple[tuple[float, float, float], float, Any]] = {}
        """Each command's last message: (its parameters, when it went out, the message)."""

    def _send(self, t_s: float, command: int, p1: float, p2: float, p3: float) -> None:
        # A keep-alive (or a retry) sends what was sent before: the same message object,
        # not a new one (about 5 us each, half of a 251-vehicle fleet's sends a frame).
        # Not twice in one frame: a link keeps a second send of one object for a datagram
        # of its own (it takes it for a copy, ``Link.send``).
        params = (p1, p2, p3)
        last = self._last_msg.get(command)
        if last is not None and last[0] == params and last[1] != t_s:
            msg = last[2]
        else:
            msg = command_long(self.target, command, p1, p2, p3)
        self._last_msg[command] = (params, t_s, msg)
        for _ in range(self.copies):
            self.send(msg)
        self.unacked[command] = t_s
        self.sent += 1

    @property
    def copies(self) -> int:
        """Copies of each command: 1 on a clean link, 2 or 3 as commands go
        unacknowledged (a lossy link), so a setpoint rarely misses a frame."""
        miss = self.miss_rate
        return 1 if miss < COPY_MISS_RATES[0] else 2 if miss < COPY_MISS_RATES[1] else 3

    def set_speed(self, t_s: float, speed_m_s: float, accel_m_s2: float = 0.0) -> None:
        lim = self.speed_limits_m_s
        v = round(speed_m_s, 2) if lim is None else wire_speed(speed_m_s, *lim)
        changed = self.speed_m_s is None or abs(v - self.speed_m_s) >= 0.05
        if changed or t_s - self.speed_sent_t_s >= KEEPALIVE_S:
            if changed:
                self._confirm_later(t_s, CMD_SPEED)
            self._send(t_s, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, v, accel_m_s2)
            self.speed_m_s, self.speed_sent_t_s = v, t_s
            self.speed_accel_m_s2 = accel_m_s2

    def set_course(self, t_s: float, heading_deg: float, lat_accel_m_s2: float) -> None:
        h = round(heading_deg % 360.0, 2) % 360.0
        a = round(lat_accel_m_s2, 2)
        changed = (
            self.heading_deg is None
            or self.lat_accel_m_s2 is None
            or abs((h - self.heading_deg + 180.0) % 360.0 - 180.0) >= 0.25
            or abs(a - self.lat_accel_m_s2) >= 0.05
        )
        if changed or t_s - self.course_sent_t_s >= KEEPALIVE_S:
            if changed:
                self._confirm_later(t_s, CMD_HEADING)
            self._send(t_s, M.MAV_CMD_GUIDED_CHANGE_HEADING, 0, h, a)
            self.heading_deg, self.lat_accel_m_s2, self.course_sent_t_s = h, a, t_s

    def fly(self, t_s: float, sp: Setpoint) -> None:
        c, sv = self._course_raw, self._speed_raw
        if (
            c is not None
            and sv is not None
            and self.heading_deg is not None
            and self.speed_m_s is not None
            and t_s - self.course_sent_t_s < KEEPALIVE_S
            and t_s - self.speed_sent_t_s < KEEPALIVE_S
            and abs(sp.course_rad - c[0]) < _QUIET_COURSE_RAD
            and abs(sp.lat_accel_m_s2 - c[1]) < 0.04
            and abs(sp.speed_m_s - sv[0]) < 0.04
            and sp.accel_m_s2 == sv[1]
        ):
            return  # within the thresholds below of what was last sent: nothing to send
        sent = self.sent
        self.set_course(t_s, self.anchor.course_to_heading_deg(sp.course_rad), sp.lat_accel_m_s2)
        if self.sent != sent:
            self._course_raw = (sp.course_rad, sp.lat_accel_m_s2)
        sent = self.sent
        self.set_speed(t_s, sp.speed_m_s, sp.accel_m_s2)
        if self.sent != sent:
            self._speed_raw = (sp.speed_m_s, sp.accel_m_s2)

    def _confirm_later(self, t_s: float, command: int) -> None:
        """A changed setpoint: on a delaying link, due to be sent once more when the
        peak change-to-ACK time has passed (``CONFIRM_ACK_S``)."""
        self._changed_t_s[command] = t_s
        if self.ack_peak_s >= CONFIRM_ACK_S:
            self._confirm_at[command] = t_s + min(self.ack_peak_s, CONFIRM_MAX_S)

    def _send_current(self, t_s: float, command: int) -> bool:
        """Send the current setpoint of ``command`` (speed or heading) once more; False
        when there is none (never sent, or forgotten)."""
        if command == CMD_SPEED:
            if self.speed_m_s is None:
                return False
            self._send(t_s, command, 0, self.speed_m_s, self.speed_accel_m_s2)
        elif command == CMD_HEADING:
            if self.heading_deg is None or self.lat_accel_m_s2 is None:
                return False
            self._send(t_s, command, 0, self.heading_deg, self.lat_accel_m_s2)
        else:
            return False
        return True

    def _sent_fresh(self, t_s: float, command: int) -> None:
        """The setpoint of ``command`` went out whole at ``t_s``: its keep-alive is due
        ``KEEPALIVE_S`` from then (a retry does not count)."""
        if command == CMD_SPEED:
            self.speed_sent_t_s = t_s
        else:
            self.course_sent_t_s = t_s

    def retry(self, t_s: float) -> None:
        """Send again what is still unacknowledged ``RETRY_S`` after it went out (the
        current setpoint, which supersedes the lost one), and a changed setpoint whose
        confirmation is due (``CONFIRM_ACK_S``)."""
        if not self.unacked and not self._confirm_at:
            return  # everything acknowledged (each frame, on a clean link)
        if self._confirm_at:
            for command, due_t_s in list(self._confirm_at.items()):
                if t_s < due_t_s - 1e-9:
                    continue
                del self._confirm_at[command]
                if self._send_current(t_s, command):
                    self._sent_fresh(t_s, command)
                    self.confirms += 1
        for command, sent_t_s in list(self.unacked.items()):
            if t_s - sent_t_s < RETRY_S - 1e-9:
                continue
            if self._send_current(t_s, command):
                self.retries += 1
                self.miss_rate += MISS_GAIN * (1.0 - self.miss_rate)

    def forget(self) -> None:
        """Forget what was sent: the next ``fly`` sends both commands (a link that
        came back may have lost some)."""
        self.speed_m_s = self.heading_deg = self.lat_accel_m_s2 = None
        self._course_raw = self._speed_raw = None
        self._confirm_at.clear()
        self._changed_t_s.clear()

    def keep_alive(self, t_s: float) -> None:
        """Send the last setpoints again when they are due for a keep-alive."""
        for command, sent_t_s in (
            (CMD_HEADING, self.course_sent_t_s),
            (CMD_SPEED, self.speed_sent_t_s),
        ):
            if t_s - sent_t_s >= KEEPALIVE_S and self._send_current(t_s, command):
                self._sent_fresh(t_s, command)

    def on_ack(self, t_s: float, ack: Ack) -> None:
        sent = self.unacked.pop(ack.command, None)
        if sent is not None:
            self.rtt_s += RTT_GAIN * (max(0.0, t_s - sent) - self.rtt_s)
            self.miss_rate += MISS_GAIN * (0.0 - self.miss_rate)
        changed = self._changed_t_s.pop(ack.command, None)
        if changed is not None:
            self.ack_peak_s = max(t_s - changed, ACK_PEAK_DECAY * self.ack_peak_s)
        self.acked += 1
        if not ack.accepted:
            # Forget what was sent, so the next step sends its setpoint again.
            if ack.command == M.MAV_CMD_GUIDED_CHANGE_SPEED:
                self.speed_m_s = None
            elif ack.command == M.MAV_CMD_GUIDED_CHANGE_HEADING:
                self.heading_deg = None
            self.on_refusal(Refusal(t_s, self.target, ack.command, ack.result))
