"""A long main lane's per-vehicle laws in one compiled pass.

Every frame, each main-lane vehicle (on its lane, its merge checked) gets the same
three things from ``FleetGuidance``: the line-following law with its integral
(``_follow_main``), a sample of its speed-change rate (``_longitudinal_accel``) and of
its lateral-acceleration ratio (``_lateral_ratio``), and its setpoint. With 250 of
them that is most of a frame in Python, about 4 us a vehicle. ``main_pass`` does the
same arithmetic for all of them at once, on arrays gathered from the guidance's
state; the guidance writes the results back (``FleetGuidance._main_batch``). Short
lanes keep the methods: gathering the arrays would cost more than the calls.

The arithmetic is the methods', operation for operation (the same ``min``, ``max``,
``math.atan2`` and Python's float ``%`` in ``wrap_pi``), so the setpoints and the
identified rates are the same bits either way; ``tests/test_main_lane.py`` checks it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from units.compiled import jit

TWO_PI = 2.0 * math.pi


def main_pass_py(
    t_s: float,
    est: np.ndarray,
    pos: np.ndarray,
    prev: np.ndarray,
    last: np.ndarray,
    integral_m_s: np.ndarray,
    lat_ratio: np.ndarray,
    accel_m_s2: np.ndarray,
    faster_since_s: np.ndarray,
    line: np.ndarray,
    rates: np.ndarray,
    course_out: np.ndarray,
    lat_out: np.ndarray,
    flags: np.ndarray,
) -> None:
    """One frame of the main-lane laws for each row (a vehicle).

    Inputs per row: ``est``, its estimate's fix time, speed, course and turn rate;
    ``pos``, its position carried to ``t_s``; ``prev``, its last setpoint's course,
    lateral acceleration and speed (NaN when none); ``last``, its last speed sample's
    time and speed (NaN when none); its cross-track integral on the main line, its
    lateral ratio (1 when none), its identified acceleration and since when it has
    been told to go faster (NaN: it is not; ``TOP_SPEED_HOLD_S``). ``line``: the main
    line's x0, y0, cos, sin, course, the lookahead minimum and time, the integral
    gain, trim limit and cap, the lateral acceleration limit, the frame, the integral
    band. ``rates``: the planner's
    acceleration, ``ACCEL_GAIN``, ``TOP_SPEED_RATE_M_S2``, the lateral ratio's
    gain, minimum, minimum error (rad), deadband and course time constant, the
    airframe's lateral acceleration limit and ``TOP_SPEED_HOLD_S``.

    Written back in place: ``integral_m_s``, ``lat_ratio``, ``accel_m_s2``,
    ``faster_since_s`` (new values), ``course_out`` and ``lat_out`` (the setpoint's),
    and ``flags`` per row: 1 a new speed sample (store the fix's time and speed), 2 the
    ratio changed, 4 the acceleration changed, 8 a top-speed sample (at its speed),
    16 its told-faster time changed."""
    x0, y0, c, s, line_course = line[0], line[1], line[2], line[3], line[4]
    look_min, look_s, ki, int_max, cap = line[5], line[6], line[7], line[8], line[9]
    line_accel, frame_s, band = line[10], line[11], line[12]
    plan_accel, accel_gain, top_rate = rates[0], rates[1], rates[2]
    ratio_gain, ratio_min, ratio_min_error, deadband, course_tau = (
        rates[3],
        rates[4],
        rates[5],
        rates[6],
        rates[7],
    )
    accel_max, top_hold = rates[8], rates[9]
    for k in range(est.shape[0]):
        t_fix, v, w = est[k, 0], est[k, 1], est[k, 3]
        # _follow_main
        dx = pos[k, 0] - x0
        dy = pos[k, 1] - y0
        cross = -dx * s + dy * c
        look = max(look_min, look_s * v)
        integral = integral_m_s[k]
        trim = min(max(ki * integral, -int_max), int_max)
        course_out[k] = (line_course - math.atan2(cross + trim, look) + math.pi) % TWO_PI - math.pi
        if abs(cross) < band:
            integral += cross * frame_s
            integral = min(max(integral, -cap), cap)
        integral_m_s[k] = integral
        flag = 0
        # _longitudinal_accel, on the estimate as it came (its fix's time and speed)
        last_t = last[k, 0]
        if t_fix != last_t:  # NaN (no sample yet) compares unequal
            flag |= 1
            prev_v = prev[k, 2]
            if not math.isnan(last_t) and not math.isnan(prev_v) and 0.0 < t_fix - last_t <= 0.5:
                short = prev_v - v
                since = faster_since_s[k]
                if short <= 1.5:
                    if not math.isnan(since):
                        faster_since_s[k] = math.nan
                        flag |= 16
                elif math.isnan(since):
                    since = t_fix
                    faster_since_s[k] = since
                    flag |= 16
                if abs(short) > 1.5:
                    rate = (v - last[k, 1]) / (t_fix - last_t)
                    if short > 0.0 and rate < top_rate:
                        if t_fix - since >= top_hold:
                            flag |= 8
                    else:
                        accel = accel_m_s2[k]
                        accel += accel_gain * (min(abs(rate), plan_accel) - accel)
                        accel_m_s2[k] = accel
                        flag |= 4
        # _lateral_ratio, on the estimate carried to the frame
        ratio = lat_ratio[k]
        prev_lat = prev[k, 1]
        if prev_lat > 2.0 and v > 5.0:  # False for NaN (no setpoint yet)
            est_course = est[k, 2]
            if not (t_s == t_fix or w == 0.0):
                est_course = (est_course + w * (t_s - t_fix) + math.pi) % TWO_PI - math.pi
            error = abs((prev[k, 0] - est_course + math.pi) % TWO_PI - math.pi)
            loop = course_tau * abs(w)
            if error > max(ratio_min_error, loop):
                sample = abs(v * w) / prev_lat
                sample = min(max(sample, ratio_min), 1.2)
                ratio += ratio_gain * (sample - ratio)
                lat_ratio[k] = ratio
                flag |= 2
        lat = line_accel
        if ratio < deadband:
            lat = min(lat / ratio, accel_max)
        lat_out[k] = lat
        flags[k] = flag


main_pass: Callable[..., None] = jit(main_pass_py)
"""``main_pass_py`` compiled, on numpy arrays (the same bits)."""


def load_kernels() -> None:
    """Load (or, the first time, compile) ``main_pass`` before the flight."""
    n = 2
    main_pass(
        0.0, np.zeros((n, 4)), np.zeros((n, 2)), np.full((n, 3), math.nan),
        np.full((n, 2), math.nan), np.zeros(n), np.ones(n), np.ones(n), np.full(n, math.nan),
        np.zeros(13), np.zeros(10), np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int64),
    )  # fmt: skip
