"""The spacing guard's front-to-back pass over the main lane, in Python and compiled.

``FleetGuidance._spacing_guard`` says what the guard does and why; this is its loop
over the pairs (leader, follower), in the lane's order from the front. Each pair's
cap can become the premise of the next (a capped follower is the next pair's
leader), so the pass is sequential. One source runs two ways: on lists in Python
(``guard_pass_py``: a short lane, where making arrays would cost more than the loop)
and compiled on arrays (``guard_pass``: a 250-vehicle lane in microseconds rather
than a millisecond a frame).

Both are CPython's arithmetic operation for operation, so the caps are the same bits
either way and as the guard's loop gave before it was split out: the same ``min``,
``max`` and ``math.sqrt``, and a square as CPython's ``x ** 2`` computes it (libm
``pow`` of the magnitude; the exponent comes in as an argument, which the compiler
cannot fold into ``x * x``). ``tests/test_spacing.py`` checks both against that loop.
"""

from __future__ import annotations

import math
from collections.abc import Callable, MutableSequence, Sequence

import numpy as np

from units.compiled import jit


def guard_pass_py(
    x_m: Sequence[float],
    fix_t_s: Sequence[float],
    speed_m_s: Sequence[float],
    lost: Sequence[bool],
    cmd_m_s: MutableSequence[float],
    out_m_s: MutableSequence[float],
    capped: Sequence[bool],
    told_m_s: Sequence[float],
    accel_m_s2: Sequence[float],
    room_led: Sequence[bool],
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
    held_to: MutableSequence[float],
    guarded: MutableSequence[bool],
    gap_m: MutableSequence[float],
) -> None:
    """The pass, in place, on lists (in Python) or arrays (``guard_pass``, compiled
    from this source). Rows are the lane's vehicles from the front. ``capped``: the
    row's command may be capped (False: a leaver on its link, a leader only);
    ``out_m_s`` its command (capped here), ``cmd_m_s`` what it flies as a leader (the
    command, or a leaver's aim); ``told_m_s`` its last setpoint's speed (NaN: none);
    ``accel_m_s2`` its identified acceleration (1e9: none); ``latency_s`` the guard's
    latency plus the frame. Scratch: ``held_to``, all NaN. Out: ``guarded`` and, for
    guarded rows, ``gap_m``. The leader slows toward its aim at ``a_max`` (since its fix,
    then for the latency) and the follower speeds up toward what it was told, each
    worked out in place (``tests/test_spacing.py`` keeps the helpers the loop called
    before)."""
    for f in range(1, len(x_m)):
        if not capped[f]:
            continue
        ld = f - 1
        told = told_m_s[ld]
        aim = cmd_m_s[ld] if math.isnan(told) else min(cmd_m_s[ld], told)
        # The leader since its fix: slowed toward ``aim`` at a_max.
        age_l = max(t_s - fix_t_s[ld], 0.0)
        v_l, lost_m = speed_m_s[ld], 0.0
        if aim < v_l and age_l > 0.0:
            dt = min(age_l, (v_l - aim) / a_max)
            v0, v_l = v_l, v_l - a_max * dt
            lost_m = 0.5 * a_max * dt * dt + (v0 - v_l) * (age_l - dt)
        tau = latency_s + max(t_s - fix_t_s[f], 0.0)
        # ... and on for tau ...
        v_l_tau, lost_tau_m = v_l, 0.0
        if aim < v_l and tau > 0.0:
            dt = min(tau, (v_l - aim) / a_max)
            v_l_tau = v_l - a_max * dt
            lost_tau_m = 0.5 * a_max * dt * dt + (v_l - v_l_tau) * (tau - dt)
        # The follower for tau: speeding up to what it was told.
        told_me = told_m_s[f]
        aim_me = 0.0 if math.isnan(told_me) else told_me
        v_me = speed_m_s[f]
        v_me_tau, gained_tau_m = v_me, 0.0
        if aim_me > v_me and tau > 0.0:
            dt = min(tau, (aim_me - v_me) / a_max)
            v_me_tau = v_me + a_max * dt
            gained_tau_m = 0.5 * a_max * dt * dt + (v_me_tau - v_me) * (tau - dt)
        gap = x_m[ld] - lost_m - x_m[f] + (v_l - v_me) * tau - lost_tau_m
        gap -= gained_tau_m
        v_end = min(v_l_tau, cmd_m_s[ld])
        if v_end > v_m:
            v_end = v_m
        if not math.isnan(held_to[ld]):
            v_end = min(v_end, held_to[ld])
        # CPython's ``d ** 2``: libm pow of the magnitude (a literal exponent would be
        # folded into d * d by the compiler).
        gap += math.pow(abs(v_l_tau - v_end), two) / (2.0 * a_max)
        decel = decel_share * min(a_max, accel_m_s2[f])
        room_holds = room_led[ld] and not guarded[ld] and not lost[ld] and out_m_s[f] <= v_m
        if room_holds and gap >= floor_m:
            continue  # the room's law holds this gap
        if gap >= floor_m:
            allowed = v_end + math.sqrt(2.0 * decel * (gap - floor_m))
        else:
            allowed = v_end - gain_1_s * (floor_m - gap)
        if out_m_s[f] > allowed and v_me_tau > allowed - slack_m_s:
            v = max(allowed, v_lo)
            out_m_s[f] = v
            cmd_m_s[f] = v
            held_to[f] = min(v_end, v)
            guarded[f] = True
            gap_m[f] = gap


guard_pass: Callable[..., None] = jit(guard_pass_py)
"""``guard_pass_py`` compiled, on numpy arrays (the same bits)."""


def load_kernels() -> None:
    """Load (or, the first time, compile) ``guard_pass`` before the flight, for the
    argument types the guard passes (not in the first frame with a long lane)."""
    f, b = [0.0, 0.0], [False, False]
    columns = (f, f, f, b, f, f, b, f, f, b)
    arrays = [np.array(c) for c in columns]
    scalars = (0.0, 1.0, 1.0, 1.0, 0.2, 0.7, 0.5, 0.5, 1.0, 2.0)
    guard_pass(*arrays, *scalars, np.full(2, math.nan), np.zeros(2, np.bool_), np.zeros(2))
