"""The spacing guard's front-to-back pass over the main lane, compiled.

``FleetGuidance._spacing_guard`` says what the guard does and why; this is its loop
over the pairs (leader, follower), on arrays in the lane's order from the front. Each
pair's cap can become the premise of the next (a capped follower is the next pair's
leader), so the pass is sequential; compiled, a 250-vehicle lane costs microseconds
rather than a millisecond a frame.

The arithmetic is CPython's, operation for operation, so the caps are the same bits as
the loop in Python gave: Python's ``min`` and ``max`` (the first argument on a tie),
``math.sqrt``, and a square as CPython's ``x ** 2`` computes it (libm ``pow`` of the
magnitude: LLVM would fold a constant exponent into ``x * x``, so the exponent comes
in as an argument). ``tests/test_spacing.py`` checks the pass against that loop.
"""

from __future__ import annotations

import math

import numpy as np

from units.compiled import jit


@jit
def _pmin(a: float, b: float) -> float:
    return b if b < a else a


@jit
def _pmax(a: float, b: float) -> float:
    return b if b > a else a


@jit
def _square(x: float, two: float) -> float:
    """CPython's ``x ** 2``: libm ``pow`` of ``|x|`` (its float power takes a negative
    base's magnitude and sets the sign after)."""
    return math.pow(-x if x < 0.0 else x, two)


@jit
def _slowed(v: float, aim: float, decel: float, dt: float) -> tuple[float, float]:
    if aim >= v or dt <= 0.0:
        return v, 0.0
    t = _pmin(dt, (v - aim) / decel)
    v2 = v - decel * t
    return v2, 0.5 * decel * t * t + (v - v2) * (dt - t)


@jit
def _sped_up(v: float, aim: float, accel: float, dt: float) -> tuple[float, float]:
    if aim <= v or dt <= 0.0:
        return v, 0.0
    t = _pmin(dt, (aim - v) / accel)
    v2 = v + accel * t
    return v2, 0.5 * accel * t * t + (v2 - v) * (dt - t)


@jit
def guard_pass(
    x_m: np.ndarray,
    fix_t_s: np.ndarray,
    speed_m_s: np.ndarray,
    lost: np.ndarray,
    cmd_m_s: np.ndarray,
    out_m_s: np.ndarray,
    capped: np.ndarray,
    told_m_s: np.ndarray,
    accel_m_s2: np.ndarray,
    room_led: np.ndarray,
    t_s: float,
    floor_m: float,
    v_m: float,
    a_max: float,
    latency_s: float,
    decel_share: float,
    gain_1_s: float,
    slack_m_s: float,
    v_lo: float,
    two: float,
    guarded: np.ndarray,
    gap_m: np.ndarray,
) -> None:
    """The pass, in place. Rows are the lane's vehicles from the front. ``capped``: the
    row's command may be capped (False: a leaver on its link, a leader only);
    ``out_m_s`` its command (capped here), ``cmd_m_s`` what it flies as a leader (the
    command, or a leaver's aim); ``told_m_s`` its last setpoint's speed (NaN: none);
    ``accel_m_s2`` its identified acceleration (1e9: none); ``latency_s`` the guard's
    latency plus the frame. Out: ``guarded`` and, for guarded rows, ``gap_m``."""
    n = x_m.size
    held_to = np.full(n, np.nan)
    for f in range(1, n):
        if not capped[f]:
            continue
        ld = f - 1
        told = told_m_s[ld]
        aim = cmd_m_s[ld] if math.isnan(told) else _pmin(cmd_m_s[ld], told)
        age_l = _pmax(t_s - fix_t_s[ld], 0.0)
        v_l, lost_m = _slowed(speed_m_s[ld], aim, a_max, age_l)
        tau = latency_s + _pmax(t_s - fix_t_s[f], 0.0)
        v_l_tau, lost_tau_m = _slowed(v_l, aim, a_max, tau)
        told_me = told_m_s[f]
        v_me = speed_m_s[f]
        v_me_tau, gained_tau_m = _sped_up(v_me, 0.0 if math.isnan(told_me) else told_me, a_max, tau)
        gap = x_m[ld] - lost_m - x_m[f] + (v_l - v_me) * tau - lost_tau_m
        gap -= gained_tau_m
        v_end = _pmin(v_l_tau, cmd_m_s[ld])
        if v_end > v_m:
            v_end = v_m
        if not math.isnan(held_to[ld]):
            v_end = _pmin(v_end, held_to[ld])
        gap += _square(v_l_tau - v_end, two) / (2.0 * a_max)
        decel = decel_share * _pmin(a_max, accel_m_s2[f])
        room_holds = room_led[ld] and not guarded[ld] and not lost[ld] and out_m_s[f] <= v_m
        if room_holds and gap >= floor_m:
            continue  # the room's law holds this gap
        if gap >= floor_m:
            allowed = v_end + math.sqrt(2.0 * decel * (gap - floor_m))
        else:
            allowed = v_end - gain_1_s * (floor_m - gap)
        if out_m_s[f] > allowed and v_me_tau > allowed - slack_m_s:
            v = _pmax(allowed, v_lo)
            out_m_s[f] = v
            cmd_m_s[f] = v
            held_to[f] = _pmin(v_end, v)
            guarded[f] = True
            gap_m[f] = gap
