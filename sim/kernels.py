"""Compiled per-vehicle loops for the simulator's physics tick (numba, no I/O).

Every tick runs the autopilot's setpoint law and the unicycle step for the whole
fleet. As numpy expressions these were about a hundred small array operations per
tick, whose call overhead, not their arithmetic, bounded a run with a few vehicles.
Here each vehicle is one pass of scalar code, compiled once and cached on disk.

The formulas are documented where they are used: the unicycle in ``sim.dynamics``,
the setpoint law (course hold, clockwise loiter vector field) in ``sim.autopilot``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from units.compiled import closest_pair, enu_to_geodetic, jit

TWO_PI = 2.0 * math.pi

# How the setpoint law treats a vehicle's mode (see ``sim.autopilot.mode_kind``).
KIND_HOLD = 0
"""A pilot mode with no pilot: hold the current course and speed."""
KIND_GUIDED = 1
"""GUIDED or TAKEOFF: the course hold when one is active, else circle the nav point."""
KIND_CIRCLE = 2
"""LOITER, CIRCLE, RTL: circle the nav point."""

LOITER_GAIN = 2.0
"""Vector-field gain: the tangent turned towards the circle by atan(gain (r - R) / R)."""


@jit
def _wrap_pi(a: float) -> float:
    return (a + math.pi) % TWO_PI - math.pi


@jit
def _unicycle(
    i: int,
    east: np.ndarray,
    north: np.ndarray,
    speed: np.ndarray,
    course: np.ndarray,
    lat_accel: np.ndarray,
    sp_speed: float,
    sp_accel: float,
    sp_course: float,
    sp_lat_limit: float,
    sp_turn_rate: float,
    speed_min: float,
    speed_max: float,
    accel_max: float,
    lat_accel_max: float,
    tau: float,
    lat_ratio: float,
    roll_tau: float,
    thr_vmax: float,
    dt: float,
) -> None:
    """Vehicle ``i`` by ``dt`` (``sim.dynamics.step`` for one vehicle)."""
    v0 = speed[i]
    target = min(max(sp_speed, speed_min), speed_max)
    if thr_vmax > 0.0:
        target = min(target, thr_vmax)
    rate = sp_accel if (sp_accel > 0.0 and sp_accel < accel_max) else accel_max
    v1 = v0 + min(max(target - v0, -rate * dt), rate * dt)
    v_mid = 0.5 * (v0 + v1)
    a_lim = sp_lat_limit if (sp_lat_limit > 0.0 and sp_lat_limit < lat_accel_max) else lat_accel_max
    w_max = a_lim / max(v_mid, 1e-3)
    th0 = course[i]
    err = _wrap_pi(sp_course - th0)
    w = min(max(sp_turn_rate + err / tau, -w_max), w_max)
    if sp_turn_rate == 0.0 and abs(w * dt) > abs(err):
        w = err / dt
    if lat_ratio != 1.0 or roll_tau > 0.0:
        # The airframe: a share of the demanded lateral acceleration (it sideslips),
        # reached through first-order roll dynamics.
        v_eff = max(v_mid, 1e-3)
        a = v_eff * w * lat_ratio
        if roll_tau > 0.0:
            a = lat_accel[i] + (a - lat_accel[i]) * (dt / (roll_tau + dt))
        w = a / v_eff
    dth = w * dt
    factor = 1.0
    if abs(dth) >= 1e-9:
        factor = math.sin(dth / 2.0) / (dth / 2.0)
    dist = v_mid * dt * factor
    mid = th0 + dth / 2.0
    east[i] += dist * math.cos(mid)
    north[i] += dist * math.sin(mid)
    course[i] = _wrap_pi(th0 + dth)
    speed[i] = v1
    lat_accel[i] = v_mid * w


@jit
def unicycle_step(
    east: np.ndarray,
    north: np.ndarray,
    speed: np.ndarray,
    course: np.ndarray,
    lat_accel: np.ndarray,
    sp_speed: np.ndarray,
    sp_accel: np.ndarray,
    sp_course: np.ndarray,
    sp_lat_limit: np.ndarray,
    sp_turn_rate: np.ndarray,
    speed_min: np.ndarray,
    speed_max: np.ndarray,
    accel_max: np.ndarray,
    lat_accel_max: np.ndarray,
    tau: np.ndarray,
    lat_ratio: np.ndarray,
    roll_tau: np.ndarray,
    thr_vmax: np.ndarray,
    dt: float,
) -> None:
    """Every vehicle by ``dt`` under explicit setpoints, in place."""
    for i in range(east.size):
        _unicycle(
            i, east, north, speed, course, lat_accel,
            sp_speed[i], sp_accel[i], sp_course[i], sp_lat_limit[i], sp_turn_rate[i],
            speed_min[i], speed_max[i], accel_max[i], lat_accel_max[i], tau[i],
            lat_ratio[i], roll_tau[i], thr_vmax[i], dt,
        )  # fmt: skip


@jit
def fleet_tick(
    east: np.ndarray,
    north: np.ndarray,
    speed: np.ndarray,
    course: np.ndarray,
    lat_accel: np.ndarray,
    kind: np.ndarray,
    landed: np.ndarray,
    hold_active: np.ndarray,
    hold_course: np.ndarray,
    hold_lat_accel: np.ndarray,
    nav_east: np.ndarray,
    nav_north: np.ndarray,
    target_speed: np.ndarray,
    min_groundspeed: np.ndarray,
    speed_accel: np.ndarray,
    speed_min: np.ndarray,
    speed_max: np.ndarray,
    accel_max: np.ndarray,
    lat_accel_max: np.ndarray,
    loiter_radius: np.ndarray,
    tau: np.ndarray,
    lat_ratio: np.ndarray,
    roll_tau: np.ndarray,
    thr_vmax: np.ndarray,
    dt: float,
) -> None:
    """One tick of the autopilot's setpoint law and the dynamics for every vehicle, in
    place; a landed vehicle does not move."""
    for i in range(east.size):
        if landed[i]:
            lat_accel[i] = 0.0
            continue
        k = kind[i]
        turn_rate = 0.0
        lat_limit = 0.0
        if k == KIND_HOLD:
            sp_course = course[i]
        elif k == KIND_GUIDED and hold_active[i]:
            sp_course = hold_course[i]
            lat_limit = hold_lat_accel[i]
        else:
            # ArduPlane loiters clockwise for a positive WP_LOITER_RAD; feed-forward
            # turn rate within two radii of the centre.
            radius = loiter_radius[i]
            de = east[i] - nav_east[i]
            dn = north[i] - nav_north[i]
            r = math.hypot(de, dn)
            tangent = math.atan2(dn, de) - math.pi / 2.0
            correction = math.atan(LOITER_GAIN * (r - radius) / max(radius, 1.0))
            sp_course = _wrap_pi(tangent - correction)
            if r < 2.0 * radius:
                turn_rate = -speed[i] / radius
        _unicycle(
            i, east, north, speed, course, lat_accel,
            max(target_speed[i], min_groundspeed[i]), speed_accel[i], _wrap_pi(sp_course),
            lat_limit, turn_rate,
            speed_min[i], speed_max[i], accel_max[i], lat_accel_max[i], tau[i],
            lat_ratio[i], roll_tau[i], thr_vmax[i], dt,
        )  # fmt: skip


@jit
def fill_global_position_int(
    p: np.ndarray,
    idx: np.ndarray,
    east: np.ndarray,
    north: np.ndarray,
    up: np.ndarray,
    speed: np.ndarray,
    course: np.ndarray,
    home_alt_m: np.ndarray,
    rot: np.ndarray,
    base: np.ndarray,
    boot_ms: int,
) -> None:
    """GLOBAL_POSITION_INT payloads (structured rows ``p``) for vehicles ``idx``, in
    MAVLink units: degE7, mm, cm/s, centidegrees, rounded half to even."""
    lat = np.empty(1)
    lon = np.empty(1)
    alt = np.empty(1)
    for j in range(idx.size):
        i = idx[j]
        enu_to_geodetic(rot, base, east[i : i + 1], north[i : i + 1], up[i : i + 1], lat, lon, alt)
        v, c = speed[i], course[i]
        hdg_deg = (90.0 - math.degrees(c)) % 360.0
        row = p[j]
        row["time_boot_ms"] = boot_ms
        row["lat"] = np.round(lat[0] * 1e7)
        row["lon"] = np.round(lon[0] * 1e7)
        row["alt"] = np.round(alt[0] * 1000.0)
        row["relative_alt"] = np.round((alt[0] - home_alt_m[i]) * 1000.0)
        row["vx"] = np.round(v * math.sin(c) * 100.0)
        row["vy"] = np.round(v * math.cos(c) * 100.0)
        row["hdg"] = np.round(hdg_deg * 100.0) % 36000.0


@jit
def frame_ticks(
    tick: tuple[Any, ...],
    dt: float,
    up: np.ndarray,
    home_alt_m: np.ndarray,
    rot: np.ndarray,
    base: np.ndarray,
    p: np.ndarray,
    idx: np.ndarray,
    starts: np.ndarray,
    boot_ms: np.ndarray,
    closest: bool,
    closest_m: np.ndarray,
    closest_i: np.ndarray,
    closest_j: np.ndarray,
    states: np.ndarray,
) -> None:
    """``boot_ms.size`` ticks in one call, each what a tick does with nothing else due
    (``Simulator._ticks_batched``): ``fleet_tick`` on ``tick`` (its arguments but the
    tick, ``Fleet.tick_arrays``); then, if ``states`` has rows, the state after tick
    ``s`` into ``states[s]`` (east, north, speed, course, lateral acceleration: the
    truth log's rows); then, if ``closest``, the closest pair into ``closest_*[s]``;
    then the GLOBAL_POSITION_INT rows of the vehicles due,
    ``idx[starts[s]:starts[s + 1]]`` into the same rows of ``p``, stamped ``boot_ms[s]``.
    The same kernels as tick by tick, so the same bits."""
    east, north, speed, course, lat = tick[0], tick[1], tick[2], tick[3], tick[4]
    args: tuple[Any, ...] = (*tick, dt)
    keep = states.shape[0] > 0
    for s in range(boot_ms.size):
        fleet_tick(*args)
        if keep:
            states[s, 0] = east
            states[s, 1] = north
            states[s, 2] = speed
            states[s, 3] = course
            states[s, 4] = lat
        if closest:
            closest_m[s], closest_i[s], closest_j[s] = closest_pair(east, north)
        a, b = starts[s], starts[s + 1]
        if b > a:
            fill_global_position_int(
                p[a:b], idx[a:b], east, north, up, speed, course, home_alt_m, rot, base,
                boot_ms[s],
            )  # fmt: skip


@jit
def guided_setpoints(
    idx: np.ndarray,
    is_speed: np.ndarray,
    p1: np.ndarray,
    p2: np.ndarray,
    p3: np.ndarray,
    t_s: float,
    guided: int,
    mode: np.ndarray,
    speed_min: np.ndarray,
    speed_max: np.ndarray,
    target_speed: np.ndarray,
    speed_accel: np.ndarray,
    speed_locked: np.ndarray,
    hold_active: np.ndarray,
    hold_course: np.ndarray,
    hold_lat_accel: np.ndarray,
    nav_east: np.ndarray,
    nav_north: np.ndarray,
    east: np.ndarray,
    north: np.ndarray,
    last_setpoint_s: np.ndarray,
    failsafe: np.ndarray,
    timeout_s: np.ndarray,
    gate_s: float,
    results: np.ndarray,
) -> float:
    """A run of MAV_CMD_GUIDED_CHANGE_SPEED (``is_speed``) and _HEADING setpoints, in
    order, row ``k`` for vehicle ``idx[k]`` with parameters 1 to 3: what
    ``Fleet.guided_change_speed`` and ``guided_change_heading`` do one at a time (and
    the MAVLink face's check that the parameters are numbers), ``results[k]`` their
    MAV_RESULT. No vehicle of the run may be holding after a setpoint timeout (its
    resume is an event: ``Fleet.guided_setpoints`` takes such a run one at a time).
    ``int(x) != 0`` and ``int(x) in (0, 1)`` of a finite parameter are worked out as
    ranges (the same for any float). Returns the earliest failsafe check the accepted
    setpoints call for (inf: none)."""
    check = math.inf
    for k in range(idx.size):
        i = idx[k]
        a, b, c = p1[k], p2[k], p3[k]
        if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
            results[k] = 2  # DENIED: not a number
            continue
        if mode[i] != guided:
            results[k] = 4  # FAILED
            continue
        if is_speed[k]:
            if not -1.0 < a < 1.0:  # int(speed type) != 0
                results[k] = 2
                continue
            if not speed_min[i] <= b <= speed_max[i]:
                results[k] = 4
                continue
            target_speed[i] = b
            speed_accel[i] = 0.0 if c < 0.0 else c  # max(c, 0.0), -0.0 kept as CPython's
            speed_locked[i] = True
        elif 2.0 <= a < 3.0:  # heading type 2: release the course hold
            hold_active[i] = False
            nav_east[i], nav_north[i] = east[i], north[i]
        elif not -1.0 < a < 2.0 or not 0.0 <= b < 360.0:
            results[k] = 2
            continue
        else:
            hold_active[i] = True
            hold_course[i] = math.radians(90.0 - b)  # units.compass_to_math_rad
            hold_lat_accel[i] = 0.0 if c < 0.0 else c
        last_setpoint_s[i] = t_s
        if timeout_s[i] > 0:
            check = min(check, t_s + timeout_s[i] - gate_s)
        failsafe[i] = 0  # NONE
        results[k] = 0  # ACCEPTED
    return check


@jit
def take_seqs(seqs: np.ndarray, idx: np.ndarray, out: np.ndarray) -> None:
    """Row ``k`` takes vehicle ``idx[k]``'s next MAVLink sequence number (``seqs``,
    advanced in place, modulo 256) into ``out[k]``, in order: a vehicle twice in the rows
    takes two."""
    for k in range(idx.size):
        i = idx[k]
        out[k] = seqs[i]
        seqs[i] = (seqs[i] + 1) % 256


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernels a tick and its telemetry use,
    before the simulator's clock starts (a cold compile takes seconds)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    from mavcodec import Framer
    from units import LocalFrame

    one = np.zeros(1)
    idx = np.zeros(1, dtype=np.int64)
    frame = LocalFrame(0.0, 0.0, 0.0)
    frame.to_geodetic_array(one, one, one)
    framer = Framer(mavlink.MAVLink_global_position_int_message)
    p = framer.empty(1)
    fill_global_position_int(
        p, idx, one, one, one, one, one, one, frame.ecef_rotation, frame.ecef_origin, 0
    )
    closest_pair(np.zeros(2), np.ones(2))
    from mavcodec.batch import frame_all

    rows = np.zeros(1, dtype=np.int64)
    frame_all(
        p.tobytes(), p.dtype.itemsize, rows, rows,
        framer.msgid, framer.crc_extra[0], framer.component,
    )  # fmt: skip
    from sim.autopilot import Fleet, VehicleInit

    fleet = Fleet([VehicleInit(1, 0.0, 0.0, 0.0, 20.0, 90.0)])
    fleet.step(0.0, 0.02)
    starts = np.array([0, 1], dtype=np.int64)
    near = np.zeros(1), np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
    frame_ticks(
        fleet.tick_arrays(), 0.02, one, one, frame.ecef_rotation, frame.ecef_origin,
        p, idx, starts, idx, True, *near, np.zeros((1, 5, 1)),
    )  # fmt: skip
    fleet.guided_setpoints(0.0, idx, np.zeros(1, dtype=np.bool_), one, one, one)
    take_seqs(np.zeros(1, dtype=np.int64), idx, np.zeros(1, dtype=np.int64))
