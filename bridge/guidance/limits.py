"""Speed commands a vehicle accepts.

ArduPlane (and the simulator) refuse a 43000 speed outside AIRSPEED_MIN..MAX with
MAV_RESULT_FAILED and keep flying the old speed. A command travels rounded to 0.01 m/s
and as float32, so a command at exactly a limit that is not on that grid can land a
hair outside it. The guidance therefore plans every speed within the corridor's limits
inset by ``COMMAND_MARGIN_M_S``, and the edge clamps what it sends to the 0.01 m/s
grid points at least 0.01 m/s inside the limits: no rounding can push it out.
"""

from __future__ import annotations

import math

from bridge.corridor.design import CorridorParams

COMMAND_MARGIN_M_S = 0.02
PLAN_HEADROOM_M_S = 1.0
"""A leaver's planned cruise stays this far under the top speed limit, so the plan
keeping (``bridge.guidance.fleet``) can always catch up (a leaver falls behind its
plan where the transit link is flown wide). Not at the bottom: the corridor is
designed so that the patch end is reached at exactly V_min, and a plan that starts
where the vehicle is needs no slowing down past it."""


def command_limits(params: CorridorParams) -> tuple[float, float]:
    """(lowest, highest) speed the guidance plans with."""
    return (
        params.speed_min_m_s + COMMAND_MARGIN_M_S,
        params.speed_max_m_s - COMMAND_MARGIN_M_S,
    )


def wire_speed(speed_m_s: float, v_min_m_s: float, v_max_m_s: float) -> float:
    """``speed_m_s`` rounded to 0.01 m/s and clamped to the grid points at least
    0.01 m/s inside [v_min, v_max]."""
    lo = math.ceil(round((v_min_m_s + 0.01) * 100.0, 6)) / 100.0
    hi = math.floor(round((v_max_m_s - 0.01) * 100.0, 6)) / 100.0
    if hi < lo:  # a range narrower than the grid: its middle
        return round((v_min_m_s + v_max_m_s) / 2.0, 6)
    return min(max(round(speed_m_s, 2), lo), hi)
