"""The MAVLink face of each simulated vehicle: telemetry and command handling.

Thin edge: decoded pymavlink messages -> ``Fleet`` calls -> COMMAND_ACKs; fleet arrays
-> telemetry messages. MAVLink units (degE7, cdeg, mm, cm/s, compass degrees) appear
only here.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavcodec import Framer, Rows, plain
from mavcodec.framer import frame_v2, payload_dtype
from sim.autopilot import PARAMS, Failsafe, Fleet, Mode, Result
from sim.clock import SimClock
from sim.dynamics import bank_angle_rad
from sim.geo import Origin
from sim.kernels import fill_global_position_int, take_seqs
from units import math_to_compass_deg

M = mavlink
COMPID = 1
FLIGHT_SW_VERSION = (4 << 24) | (7 << 16) | (0 << 8) | 255
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)

MAX_REPOSITION_M = 100_000.0
"""DO_REPOSITION farther than this from the origin is DENIED."""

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
    """One vehicle's MAVLink codec. Its sequence number is row ``index`` of the
    fleet's ``seqs`` (``FleetMavlink.seqs``), so that a fleet's fast streams take
    theirs in one array operation."""

    index: int
    sysid: int
    codec: mavlink.MAVLink
    seqs: np.ndarray

    def take_seq(self) -> int:
        """The next sequence number, taken."""
        seq = int(self.seqs[self.index])
        self.seqs[self.index] = (seq + 1) % 256
        return seq

    def pack(self, msg: Any) -> bytes:
        codec = self.codec
        seq = self.take_seq()
        buf = plain.pack(msg, seq, codec.srcSystem, codec.srcComponent)
        if buf is None:
            codec.seq = seq
            buf = msg.pack(codec)
        return buf

    def frame(self, msg_id: int, crc_extra: bytes, body: bytes) -> bytes:
        """A payload packed already (``plain``'s wire order), framed as ``pack`` frames
        that message."""
        seq, codec = self.take_seq(), self.codec
        return frame_v2(msg_id, crc_extra, body, seq, codec.srcSystem, codec.srcComponent)


# Payloads packed and unpacked in wire order with pymavlink's own ``struct`` for each
# message (its ``unpacker``): COMMAND_ACK (command, result, progress, result_param2,
# target system and component), TIMESYNC (tc1, ts1), COMMAND_LONG (param1 to param7,
# command, target system and component, confirmation).
_ACK = M.MAVLink_command_ack_message.unpacker
_ACK_ID = M.MAVLINK_MSG_ID_COMMAND_ACK
_ACK_CRC_EXTRA = bytes([M.MAVLink_command_ack_message.crc_extra])
_TIMESYNC = M.MAVLink_timesync_message.unpacker
_TIMESYNC_ID = M.MAVLINK_MSG_ID_TIMESYNC
_TIMESYNC_CRC_EXTRA = bytes([M.MAVLink_timesync_message.crc_extra])
_HEARTBEAT_ID = M.MAVLINK_MSG_ID_HEARTBEAT
_HEARTBEAT_CRC_EXTRA = bytes([M.MAVLink_heartbeat_message.crc_extra])
_COMMAND_LONG = M.MAVLink_command_long_message.unpacker
_SETPOINT_COMMANDS = frozenset({M.MAV_CMD_GUIDED_CHANGE_SPEED, M.MAV_CMD_GUIDED_CHANGE_HEADING})
COMMAND_LONG_ID = M.MAVLINK_MSG_ID_COMMAND_LONG
_COMMAND_LONG_MSG = M.MAVLink_command_long_message
_COMMAND_LONG_ROWS = payload_dtype(M.MAVLink_command_long_message)
"""COMMAND_LONG payloads at full length, as rows (``FleetMavlink.setpoint_rows``)."""


def _command_long(fields: tuple[Any, ...], sysid: int, compid: int, seq: int) -> Any:
    """The pymavlink COMMAND_LONG of ``command_rows``' fields, with the header its
    decode sets (what ``handle`` reads of it)."""
    ts, tc, command, confirmation, *params = fields
    msg = M.MAVLink_command_long_message(ts, tc, command, confirmation, *params)
    msg._header = M.MAVLink_header(COMMAND_LONG_ID, 0, 0, 33, seq, sysid, compid)
    return msg


STREAMS: tuple[int, ...] = tuple(DEFAULT_RATES_HZ)
STREAM_COLUMN = {msg_id: k for k, msg_id in enumerate(STREAMS)}
POSITION = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
POSITION_COLUMN = STREAM_COLUMN[POSITION]
HEARTBEAT_COLUMN = STREAM_COLUMN[M.MAVLINK_MSG_ID_HEARTBEAT]
assert HEARTBEAT_COLUMN < POSITION_COLUMN, "batch_packets sends a tick's HEARTBEATs first"
_NO_VEHICLES = np.zeros(0, dtype=np.int64)
FAST = (
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    M.MAVLINK_MSG_ID_ATTITUDE,
    M.MAVLINK_MSG_ID_VFR_HUD,
)
"""Streams framed for the whole fleet at once (``mavcodec.Framer``)."""


Send = Callable[[int, list[bytes]], None]
"""Send packets from vehicle index i to all its peers (one datagram)."""


class DirectSink(Protocol):
    """Takes the fleet's messages unpacked, for a ground station in the same process:
    ``fast`` gets a fast stream's payload rows (MAVLink units, the fields ``Framer``
    would pack; the rows of several ticks in one call, in tick order, when ticks are
    run together), ``message`` any other message object."""

    def fast(self, msg_id: int, idx: np.ndarray, payload: np.ndarray) -> None: ...

    def message(self, i: int, msg: Any) -> None: ...

    def ack(self, i: int, command: int, result: int) -> None:
        """A COMMAND_ACK's two fields: the one message every command brings back."""
        ...


class FleetMavlink:
    """Telemetry and command handling for every vehicle of a fleet."""

    def __init__(
        self,
        fleet: Fleet,
        origin: Origin,
        clock: SimClock,
        send: Send,
        telemetry_hz: float = 10.0,
        direct: DirectSink | None = None,
        send_each: Callable[[list[int], list[bytes]], None] | None = None,
    ) -> None:
        """``send``: a vehicle's packets to its port; ``send_each``: each vehicle's
        packet in turn, as ``send`` of each (default: that)."""
        self.fleet = fleet
        self.direct = direct
        self.origin = origin
        self.clock = clock
        self.send = send
        self.send_each = send_each or self._send_each
        self.seqs = np.zeros(fleet.count, dtype=np.int64)
        """Each vehicle's next MAVLink sequence number."""
        self.vehicles = [
            VehicleMav(i, sid, mavlink.MAVLink(None, sid, COMPID), self.seqs)
            for i, sid in enumerate(fleet.sysids)
        ]
        n = fleet.count
        self.sysids = np.asarray(fleet.sysids, dtype=np.int64)
        # Stream schedule: period in ticks (0 = off) and next due tick, per vehicle and
        # stream. All of a vehicle's streams share its phase, so what is due at one tick
        # goes out in one datagram; vehicles are spread over the period.
        self.period = np.zeros((n, len(STREAMS)), dtype=np.int64)
        for k, msg_id in enumerate(STREAMS):
            hz = DEFAULT_RATES_HZ[msg_id]
            self.period[:, k] = clock.ticks_for(1.0 / (telemetry_hz if hz >= 4.0 else hz))
        self.phase = np.arange(n, dtype=np.int64)
        # Stream (i, k) is due at the ticks t with t % period == offset (0 = off).
        safe = np.where(self.period > 0, self.period, 1)
        self.offset = (clock.ticks + self.phase[:, None] % safe) % safe
        # What is due depends only on the tick modulo the periods' least common
        # multiple: each residue's (stream, vehicles) list is worked out once.
        self._schedule: dict[int, list[tuple[int, np.ndarray]]] = {}
        self._cycle: int | None = None
        """The periods' common multiple in ticks (0: too long to keep the schedule by
        residue); None until worked out again after a period changed (a station turns a
        fleet's streams off in one burst of commands: worked out once for it)."""
        self.framers = {msg_id: Framer(mavlink.mavlink_map[msg_id]) for msg_id in FAST}
        self._ack_framer = Framer(M.MAVLink_command_ack_message, component=COMPID)
        self._vehicle_of_served: dict[int, tuple[dict[int, list[int]], np.ndarray]] = {}
        self._snapshot: Snapshot | None = None
        self._snapshot_tick = -1
        home = fleet.home
        hl = origin.to_geodetic_array(home[:, 0], home[:, 1], home[:, 2])
        self.home_geo = Snapshot(hl[0], hl[1], hl[2])
        self.statustext_sent = 0
        self._served: dict[int, list[int]] = {}
        self._heartbeats: dict[tuple[int, bool, int, bool], Any] = {}
        self._heartbeat_bodies: dict[tuple[int, bool, int, bool], bytes] = {}

    # -- telemetry ---------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        if self._snapshot is None or self._snapshot_tick != self.clock.ticks:
            st = self.fleet.state
            lat, lon, alt = self.origin.to_geodetic_array(st.east_m, st.north_m, st.up_m)
            self._snapshot = Snapshot(lat, lon, alt)
            self._snapshot_tick = self.clock.ticks
        return self._snapshot

    SCHEDULE_CYCLE_MAX = 100_000
    """Longest cycle (ticks) whose residues are remembered (else each tick is worked
    out afresh)."""

    def _schedule_cycle(self) -> int:
        active = {int(p) for p in np.unique(self.period) if p > 0}
        cycle = math.lcm(*active) if active else 1
        return cycle if cycle <= self.SCHEDULE_CYCLE_MAX else 0

    def _due(self, now: int) -> list[tuple[int, np.ndarray]]:
        """(stream column, vehicle indices) of every stream due at tick ``now``."""
        if self._cycle is None:
            self._cycle = self._schedule_cycle()
        key = now % self._cycle if self._cycle else -1
        groups = self._schedule.get(key) if key >= 0 else None
        if groups is None:
            on = self.period > 0
            due = on & (now % np.where(on, self.period, 1) == self.offset)
            groups = [(int(k), np.flatnonzero(due[:, k])) for k in np.flatnonzero(due.any(axis=0))]
            if key >= 0:
                self._schedule[key] = groups
        return groups

    def send_due(self) -> int:
        """Send every stream that is due at this tick; returns the packets sent."""
        groups = self._due(self.clock.ticks)
        if not groups:
            return 0
        if self.direct is not None:
            return sum(self._direct(STREAMS[k], idx) for k, idx in groups)
        outbox = self._outbox(groups)
        for i, packets in outbox.items():
            self.send(i, packets)
        return sum(len(packets) for packets in outbox.values())

    def send_positions_not_due(self) -> int:
        """Send the GLOBAL_POSITION_INT of every vehicle whose position stream is on but
        not due at this tick (``Simulator.begin``: the fleet's first fixes all at t = 0);
        returns the packets sent."""
        due = self._due(self.clock.ticks)
        now = next((idx for k, idx in due if k == POSITION_COLUMN), _NO_VEHICLES)
        on = self.period[:, POSITION_COLUMN] > 0
        on[now] = False
        idx = np.flatnonzero(on)
        if not idx.size:
            return 0
        if self.direct is not None:
            return self._direct(POSITION, idx)
        for i, packet in zip(idx.tolist(), self.packets(POSITION, idx), strict=True):
            self.send(i, [packet])
        return int(idx.size)

    def _outbox(
        self, groups: list[tuple[int, np.ndarray]], positions: np.ndarray | None = None
    ) -> dict[int, list[bytes]]:
        """The packets of the streams ``groups`` (``_due``) by vehicle, in the order they
        are sent: the vehicles as they first come, each one's packets in stream order,
        taking its next sequence numbers so. ``positions``: the GLOBAL_POSITION_INT
        rows already filled (a batch's, ``batch_outbox``), else filled now."""
        outbox: dict[int, list[bytes]] = {}
        for k, idx in groups:
            if k == POSITION_COLUMN and positions is not None:
                packets = self._framed(POSITION, idx, positions)
            else:
                packets = self.packets(STREAMS[k], idx)
            for i, packet in zip(idx.tolist(), packets, strict=True):
                outbox.setdefault(i, []).append(packet)
        return outbox

    def batch_outbox(
        self, heartbeats: np.ndarray, positions: np.ndarray, rows: np.ndarray
    ) -> dict[int, list[bytes]]:
        """One batched tick's packets by vehicle, as ``send_due`` would have sent them
        at it: the HEARTBEATs of vehicles ``heartbeats`` and the GLOBAL_POSITION_INTs
        of vehicles ``positions`` (``batch_due``), their ``rows`` filled. A HEARTBEAT
        carries the mode and state flags, which plain ticks do not change, so it is
        built after them (as ``deliver_heartbeats``)."""
        groups = [(HEARTBEAT_COLUMN, heartbeats), (POSITION_COLUMN, positions)]
        return self._outbox(sorted((g for g in groups if g[1].size), key=lambda g: g[0]), rows)

    def batch_packets(
        self, heartbeats: np.ndarray, positions: np.ndarray, rows: np.ndarray
    ) -> list[bytes]:
        """``batch_outbox``'s packets as one list, in the order it has them (each
        vehicle's together, the vehicles as they first come): what a port that serves
        every vehicle sends of the tick, without a list for each vehicle. The same
        packets with the same sequence numbers (the HEARTBEATs are framed first)."""
        if not heartbeats.size:
            return self._framed(POSITION, positions, rows)
        beats = self.packets(STREAMS[HEARTBEAT_COLUMN], heartbeats)
        if not positions.size:
            return beats
        fixes = self._framed(POSITION, positions, rows)
        # A vehicle with a HEARTBEAT comes first, its fix (if it has one) right after;
        # then the other fixes in row order. (In Python: a tick has a few of each.)
        row_of = {v: k for k, v in enumerate(positions.tolist())}
        out: list[bytes] = []
        taken: set[int] = set()
        for beat, v in zip(beats, heartbeats.tolist(), strict=True):
            out.append(beat)
            k = row_of.get(v)
            if k is not None:
                out.append(fixes[k])
                taken.add(k)
        out += fixes if not taken else [f for k, f in enumerate(fixes) if k not in taken]
        return out

    def batch_due(self, tick: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(vehicles whose GLOBAL_POSITION_INT is due at ``tick``, vehicles whose
        HEARTBEAT is) when nothing else is due then (either maybe none); else None."""
        groups = self._due(tick)
        positions = heartbeat = _NO_VEHICLES
        for k, idx in groups:
            if k == POSITION_COLUMN:
                positions = idx
            elif k == HEARTBEAT_COLUMN:
                heartbeat = idx
            else:
                return None
        return positions, heartbeat

    def deliver_heartbeats(self, idx: np.ndarray) -> None:
        """The HEARTBEATs of vehicles ``idx`` (``batch_due``), in process: a
        HEARTBEAT carries the mode and state flags, which a run of plain ticks does not
        change, so it is built after them."""
        self._direct(M.MAVLINK_MSG_ID_HEARTBEAT, idx)

    def position_rows(self, n: int) -> np.ndarray:
        return self.framers[POSITION].empty(n)

    def position_frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``sim.kernels.fill_global_position_int``'s fleet arguments: altitude, home
        altitude, the origin's ECEF rotation and offset."""
        return (
            self.fleet.state.up_m,
            self.home_geo.alt_m,
            self.origin.ecef_rotation,
            self.origin.ecef_origin,
        )

    def deliver_positions(self, idx: np.ndarray, rows: np.ndarray) -> None:
        """GLOBAL_POSITION_INT rows filled for vehicles ``idx`` (``batch_due``),
        in process."""
        assert self.direct is not None
        self.direct.fast(POSITION, idx, rows)

    def position_packets(self, idx: np.ndarray, rows: np.ndarray) -> list[bytes]:
        """GLOBAL_POSITION_INT rows filled for vehicles ``idx`` (``batch_due``),
        packed: each vehicle's packets take its next sequence numbers in row order."""
        return self._framed(POSITION, idx, rows)

    def _framed(self, msg_id: int, idx: np.ndarray, payload: np.ndarray) -> list[bytes]:
        """A fast stream's payloads for vehicles ``idx`` framed, with each vehicle's next
        sequence numbers in row order."""
        seqs = self.seqs[idx]  # distinct vehicles: each takes its next number once
        self.seqs[idx] = (seqs + 1) % 256
        return self.framers[msg_id].frame(payload, self.sysids[idx], seqs)

    def _direct(self, msg_id: int, idx: np.ndarray) -> int:
        assert self.direct is not None
        framer = self.framers.get(msg_id)
        if framer is not None:
            self.direct.fast(msg_id, idx, self._fast_payload(msg_id, framer.empty(idx.size), idx))
            return int(idx.size)
        for i in idx.tolist():
            msg = self.build(i, msg_id)
            if msg is not None:
                self.direct.message(i, msg)
        return int(idx.size)

    def packets(self, msg_id: int, idx: np.ndarray) -> list[bytes]:
        """Packed ``msg_id`` for the vehicles ``idx`` (empty if not a known message)."""
        if msg_id == _HEARTBEAT_ID:
            return self._heartbeat_packets(idx)
        if msg_id in self.framers:
            payload = self._fast_payload(msg_id, self.framers[msg_id].empty(idx.size), idx)
            return self._framed(msg_id, idx, payload)
        out = []
        for i in idx.tolist():
            msg = self.build(i, msg_id)
            if msg is None:
                return []
            out.append(self.vehicles[i].pack(msg))
        return out

    def supports(self, msg_id: int) -> bool:
        return msg_id in self.framers or self.build(0, msg_id) is not None

    def _send_each(self, idx: list[int], packets: list[bytes]) -> None:
        for i, packet in zip(idx, packets, strict=True):
            self.send(i, [packet])

    def send_msg(self, i: int, msg: Any) -> None:
        if self.direct is not None:
            self.direct.message(i, msg)
            return
        self.send(i, [self.vehicles[i].pack(msg)])

    def timesync(self, i: int, tc1: int, ts1: int) -> None:
        """Vehicle ``i``'s TIMESYNC: packed here (one ``struct`` call), the bytes
        ``VehicleMav.pack`` gives for pymavlink's message, without making it (the
        lockstep marker, a frame each)."""
        if self.direct is not None:
            self.direct.message(i, M.MAVLink_timesync_message(tc1, ts1))
            return
        body = _TIMESYNC.pack(tc1, ts1)
        self.send(i, [self.vehicles[i].frame(_TIMESYNC_ID, _TIMESYNC_CRC_EXTRA, body)])

    def statustext(self, i: int, text: str, severity: int = M.MAV_SEVERITY_WARNING) -> None:
        self.send_msg(i, M.MAVLink_statustext_message(severity, text[:50].encode(), 0, 0))
        self.statustext_sent += 1

    def _heartbeat_packets(self, idx: np.ndarray) -> list[bytes]:
        """The HEARTBEATs of vehicles ``idx``, framed from a payload kept for each
        state: the bytes ``VehicleMav.pack`` gives for ``heartbeat``'s message
        (``tests/test_sim_commands.py``), without packing it anew."""
        f = self.fleet
        bodies = self._heartbeat_bodies
        keys = zip(
            f.mode[idx].tolist(), f.armed[idx].tolist(), f.failsafe[idx].tolist(),
            f.landed[idx].tolist(), strict=True,
        )  # fmt: skip
        out = []
        for i, key in zip(idx.tolist(), keys, strict=True):
            body = bodies.get(key)
            if body is None:
                made = plain.body(self.heartbeat(i))
                assert made is not None  # HEARTBEAT is a plain message
                body = bodies[key] = made
            out.append(self.vehicles[i].frame(_HEARTBEAT_ID, _HEARTBEAT_CRC_EXTRA, body))
        return out

    def heartbeat(self, i: int) -> Any:
        f = self.fleet
        key = (int(f.mode[i]), bool(f.armed[i]), int(f.failsafe[i]), bool(f.landed[i]))
        msg = self._heartbeats.get(key)
        if msg is None:  # the few distinct states, built once each
            mode, armed, failsafe, landed = key
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
            if mode == Mode.GUIDED:
                base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
            if armed:
                base |= M.MAV_MODE_FLAG_SAFETY_ARMED
            status = M.MAV_STATE_CRITICAL if failsafe != Failsafe.NONE else M.MAV_STATE_ACTIVE
            if landed and not armed:
                status = M.MAV_STATE_STANDBY
            msg = M.MAVLink_heartbeat_message(
                M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode, status, 3
            )
            self._heartbeats[key] = msg
        return msg

    def _fast_payload(self, msg_id: int, p: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Fill the payloads of a fast stream for vehicles ``idx`` (MAVLink units)."""
        f = self.fleet
        st = f.state
        if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:  # the hot stream: one loop
            fill_global_position_int(
                p, idx, st.east_m, st.north_m, st.up_m, st.speed_m_s, st.course_rad,
                self.home_geo.alt_m, self.origin.ecef_rotation, self.origin.ecef_origin,
                self.clock.boot_ms() & 0xFFFFFFFF,
            )  # fmt: skip
            return p
        speed = st.speed_m_s[idx]
        course = st.course_rad[idx]
        v_n, v_e = speed * np.sin(course), speed * np.cos(course)
        hdg_deg = np.mod(90.0 - np.degrees(course), 360.0)
        if "time_boot_ms" in (p.dtype.names or ()):
            p["time_boot_ms"] = self.clock.boot_ms() & 0xFFFFFFFF
        if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            s = self.snapshot()
            p["lat"] = np.round(s.lat_deg[idx] * 1e7)
            p["lon"] = np.round(s.lon_deg[idx] * 1e7)
            p["alt"] = np.round(s.alt_m[idx] * 1000)
            p["relative_alt"] = np.round((s.alt_m[idx] - self.home_geo.alt_m[idx]) * 1000)
            p["vx"] = np.round(v_n * 100)
            p["vy"] = np.round(v_e * 100)
            p["hdg"] = np.mod(np.round(hdg_deg * 100), 36000)
        elif msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            p["x"] = st.north_m[idx] - f.home[idx, 1]
            p["y"] = st.east_m[idx] - f.home[idx, 0]
            p["z"] = -(st.up_m[idx] - f.home[idx, 2])
            p["vx"] = v_n
            p["vy"] = v_e
        elif msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            lat_acc = st.lat_accel_m_s2[idx]
            p["roll"] = bank_angle_rad(lat_acc)
            p["yaw"] = np.radians(np.where(hdg_deg > 180.0, hdg_deg - 360.0, hdg_deg))
            p["yawspeed"] = -lat_acc / np.maximum(speed, 1e-3)
        elif msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
            s = self.snapshot()
            p["airspeed"] = speed
            p["groundspeed"] = speed
            p["heading"] = np.mod(np.round(hdg_deg), 360)
            p["throttle"] = 50
            p["alt"] = s.alt_m[idx]
        return p

    def build(self, i: int, msg_id: int) -> Any:
        f = self.fleet
        st = f.state
        boot_ms = self.clock.boot_ms() & 0xFFFFFFFF
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return self.heartbeat(i)
        speed = float(st.speed_m_s[i])
        hdg_deg = math_to_compass_deg(float(st.course_rad[i]))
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
            landed = M.MAV_LANDED_STATE_ON_GROUND if f.landed[i] else M.MAV_LANDED_STATE_IN_AIR
            return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed)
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
        if self.direct is not None:  # in process: no ACK to address
            self.direct.ack(i, command, int(result))
            return
        self.ack_to(i, command, result, requester.get_srcSystem(), requester.get_srcComponent())

    def ack_to(self, i: int, command: int, result: Result, sysid: int, compid: int) -> None:
        """Vehicle ``i``'s COMMAND_ACK to system ``sysid``, component ``compid``: packed
        here (one ``struct`` call, ``frame_v2``), the bytes ``VehicleMav.pack`` gives
        for pymavlink's message (``tests/test_sim_commands.py``), without making it."""
        if self.direct is not None:
            self.direct.ack(i, command, int(result))
            return
        body = _ACK.pack(command, int(result), 0, 0, sysid, compid)
        self.send(i, [self.vehicles[i].frame(_ACK_ID, _ACK_CRC_EXTRA, body)])

    def command_rows(self, rows: Rows) -> list[tuple[Any, ...]]:
        """A run of COMMAND_LONGs (``mavcodec.Rows``) as each one's fields, in the order
        ``handle_command_row`` takes them: target system and component, command,
        confirmation, param1 to param7 (float32 as pymavlink unpacks them)."""
        # (One ``struct`` call for the run: quicker than numpy's columns up to about 64
        # rows, and a frame's commands are fewer; the same floats.)
        return [
            (ts, tc, command, confirmation, p1, p2, p3, p4, p5, p6, p7)
            for p1, p2, p3, p4, p5, p6, p7, command, ts, tc, confirmation in (
                _COMMAND_LONG.iter_unpack(rows.payloads)
            )
        ]

    def setpoint_rows(self, rows: Rows, served: dict[int, list[int]]) -> bool:
        """``handle_command_row`` of each of a run of COMMAND_LONGs at once, when every
        one is a guided speed or heading setpoint for one served vehicle (what a
        guidance step sends a fleet): read as columns, the setpoints in one compiled
        pass (``Fleet.guided_setpoints``), their ACKs framed together and kept for the
        port in order (``send_each``): the same bytes with the same sequence numbers.
        False, and nothing done, for any other run."""
        if self.direct is not None:
            return False
        cols = np.frombuffer(rows.payloads, dtype=_COMMAND_LONG_ROWS)
        command = cols["command"]
        target = cols["target_system"]
        component = cols["target_component"]
        vehicle = self._vehicle_of(served)[target]  # -1: none, or not one (0: all)
        speed = command == M.MAV_CMD_GUIDED_CHANGE_SPEED
        ok = (speed | (command == M.MAV_CMD_GUIDED_CHANGE_HEADING)) & (vehicle >= 0)
        if not (ok & ((component == 0) | (component == COMPID))).all():
            return False
        results = self.fleet.guided_setpoints(
            self.clock.t_s,
            vehicle,
            speed,
            cols["param1"].astype(np.float64),
            cols["param2"].astype(np.float64),
            cols["param3"].astype(np.float64),
        )
        if results is None:
            return False
        payload = self._ack_framer.empty(vehicle.size)
        payload["command"] = command
        payload["result"] = results
        payload["target_system"] = rows.sysids
        payload["target_component"] = rows.compids
        # Each ACK takes its vehicle's next sequence number, in order (a vehicle sent
        # both setpoints takes two).
        seqs = np.empty(vehicle.size, dtype=np.int64)
        take_seqs(self.seqs, vehicle, seqs)
        packets = self._ack_framer.frame(payload, self.sysids[vehicle], seqs)
        self.send_each(vehicle.tolist(), packets)
        return True

    def setpoint_messages(
        self, commands: list[tuple[int, Any]], served: dict[int, list[int]]
    ) -> bool:
        """In process: ``handle`` of each of a frame's commands (system id the station
        sent it to, the message) at once, when every one is a guided speed or heading
        setpoint COMMAND_LONG for that one served vehicle: the setpoints in one
        compiled pass (``Fleet.guided_setpoints``), then their ACKs to the station in
        order. False, and nothing done, for any other frame."""
        if self.direct is None:
            return False
        idx: list[int] = []
        for sid, msg in commands:
            got = served.get(sid)
            if (
                type(msg) is not _COMMAND_LONG_MSG
                or msg.command not in _SETPOINT_COMMANDS
                or msg.target_system != sid
                or msg.target_component not in (0, COMPID)
                or got is None
                or len(got) != 1
            ):
                return False
            idx.append(got[0])
        msgs = [msg for _, msg in commands]
        kinds = [msg.command for msg in msgs]
        results = self.fleet.guided_setpoints(
            self.clock.t_s,
            np.array(idx, dtype=np.int64),
            np.array([c == M.MAV_CMD_GUIDED_CHANGE_SPEED for c in kinds], dtype=np.bool_),
            np.array([msg.param1 for msg in msgs], dtype=np.float64),
            np.array([msg.param2 for msg in msgs], dtype=np.float64),
            np.array([msg.param3 for msg in msgs], dtype=np.float64),
        )
        if results is None:
            return False
        ack = self.direct.ack
        for i, command, result in zip(idx, kinds, results.tolist(), strict=True):
            ack(i, command, result)
        return True

    def _vehicle_of(self, served: dict[int, list[int]]) -> np.ndarray:
        """System id (0-255) -> the one vehicle ``served`` has for it, -1 for none, for
        more than one and for 0 (every vehicle); made once for each ``served``."""
        got = self._vehicle_of_served.get(id(served))
        if got is None or got[0] is not served:
            table = np.full(256, -1, dtype=np.int64)
            for sid, ids in served.items():
                if 0 < sid < 256 and len(ids) == 1:
                    table[sid] = ids[0]
            got = self._vehicle_of_served[id(served)] = (served, table)
        return got[1]

    def handle_command_row(
        self,
        fields: tuple[Any, ...],
        sysid: int,
        compid: int,
        seq: int,
        served: dict[int, list[int]],
    ) -> None:
        """``handle`` for one COMMAND_LONG of ``command_rows`` from ``sysid``/``compid``:
        a guided speed or heading setpoint (what a guidance step sends each vehicle)
        taken without a message object, anything else as ``handle`` takes it."""
        ts, tc, command = fields[0], fields[1], fields[2]
        if command not in _SETPOINT_COMMANDS:
            self.handle(_command_long(fields, sysid, compid, seq), served)
            return
        self._served = served
        p1, p2, p3 = fields[4], fields[5], fields[6]
        for i in self._addressed(ts, tc):
            self.ack_to(i, command, self._setpoint(i, command, p1, p2, p3), sysid, compid)

    def handle(self, msg: Any, served: dict[int, list[int]]) -> None:
        """Dispatch one decoded message to the vehicles it is addressed to among those
        ``served`` (sysid -> vehicle indices) by the endpoint it arrived on."""
        self._served = served
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            c = msg.command
            if c in _SETPOINT_COMMANDS:  # what a guidance step sends: ``_command``'s first case
                p1, p2, p3 = msg.param1, msg.param2, msg.param3
                for i in self._targets(msg):
                    self.ack(i, c, self._setpoint(i, c, p1, p2, p3), msg)
                return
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
        return self._addressed(ts, tc)

    def _addressed(self, ts: int, tc: int) -> list[int]:
        """The served vehicles a message to system ``ts``, component ``tc`` is for."""
        if tc not in (0, COMPID):
            return []
        if ts == 0:
            return [i for ids in self._served.values() for i in ids]
        return self._served.get(ts, [])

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
        for msg_id in ids:
            period = self.clock.ticks_for(1.0 / rate_hz) if start and rate_hz > 0 else 0
            self._set_interval(i, msg_id, period)

    def _set_interval(self, i: int, msg_id: int, period: int) -> None:
        k = STREAM_COLUMN[msg_id]
        if period == self.period[i, k] and (
            period == 0 or self.offset[i, k] == self.phase[i] % period
        ):
            return
        self.period[i, k] = period
        if period > 0:
            # Keep the vehicle's phase, so its streams still share datagrams.
            self.offset[i, k] = self.phase[i] % period
        self._schedule.clear()
        self._cycle = None

    def _velocity_target(self, i: int, msg: Any) -> None:
        ignore_velocity = (
            M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
        )
        if msg.type_mask & ignore_velocity:
            return
        speed = math.hypot(msg.vx, msg.vy)
        if not math.isfinite(speed) or speed <= 0:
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

    def _setpoint(self, i: int, c: int, p1: float, p2: float, p3: float) -> Result:
        """MAV_CMD_GUIDED_CHANGE_SPEED or _HEADING (``_SETPOINT_COMMANDS``) for vehicle
        ``i``, denied for a parameter that is not a number."""
        if not (math.isfinite(p1) and math.isfinite(p2) and math.isfinite(p3)):
            return Result.DENIED  # NaN or infinity where every command here wants a number
        f, t = self.fleet, self.clock.t_s
        if c == M.MAV_CMD_GUIDED_CHANGE_SPEED:
            return f.guided_change_speed(i, t, p1, p2, p3)
        return f.guided_change_heading(i, t, p1, p2, p3)

    def _command(self, i: int, msg: Any) -> Result:
        f = self.fleet
        t = self.clock.t_s
        c = msg.command
        p1, p2, p3 = msg.param1, msg.param2, msg.param3
        is_int = msg.get_type() == "COMMAND_INT"
        # (A setpoint command, ``_SETPOINT_COMMANDS``, never comes here: ``handle``.)
        if not (math.isfinite(p1) and math.isfinite(p2) and math.isfinite(p3)):
            return Result.DENIED  # NaN or infinity where every command here wants a number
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
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(msg.z)):
                return Result.DENIED
            e, n, u = self.origin.to_enu_array(np.asarray(lat), np.asarray(lon), np.asarray(msg.z))
            if math.hypot(float(e), float(n)) > MAX_REPOSITION_M or abs(float(u)) > 1e5:
                return Result.DENIED  # farther than a fixed wing flies in a simulation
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
            packets = self.packets(int(p1), np.array([i]))
            if not packets:
                return Result.DENIED
            self.send(i, packets)
            return Result.ACCEPTED
        if c == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.send_msg(i, self.build(i, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
            return Result.ACCEPTED
        if c == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = int(p1), p2
            if msg_id not in STREAM_COLUMN:
                return Result.DENIED
            if interval_us < 0:
                period = 0
            elif interval_us == 0:
                period = self.clock.ticks_for(1.0 / DEFAULT_RATES_HZ[msg_id])
            else:  # at most once a tick, at least once an hour
                period = max(1, self.clock.ticks_for(min(interval_us / 1e6, 3600.0)))
            self._set_interval(i, msg_id, period)
            return Result.ACCEPTED
        if c == M.MAV_CMD_COMPONENT_ARM_DISARM:
            return f.arm(i, p1 >= 0.5, force=int(p2) == 21196)
        return Result.UNSUPPORTED
