"""Calibrated airframes: simulator parameters that make its vehicles respond as a real
autopilot's airframe does (a leaf: plain numbers, importable without numpy)."""

from __future__ import annotations

SIM_HDG_TAU_S = 1.0
"""The simulator's own airframe: its course loop's time constant (``SIM_HDG_TAU``'s
default): it turns at its course error over this, within its bank limit."""

ARDUPLANE_PROFILE: dict[str, float] = {
    "SIM_SP_TIMEOUT": 0.0,
    "SIM_LAT_RATIO": 0.73,
    "SIM_ROLL_TAU": 0.3,
    "SIM_ACCEL_MAX": 0.6,
    "SIM_THR_VMAX": 32.7,
    "SIM_HDG_TAU": 2.0,
}
"""``--profile arduplane``: the default ArduPlane SITL airframe (plane.parm, V4.7.0-dev)
as measured with ``benchmarks/response.py`` (README: the ArduPlane profile). It turns
with 0.73 of the lateral acceleration its bank limit allows (it sideslips, at 30 and 45
deg alike), banks in about 0.3 s, closes the last of a heading step slowly, changes
speed at about 0.55 m/s2 (10-90 % of a 5 m/s step) and tops out at 32.7 m/s at full
throttle with AIRSPEED_MAX 36; ArduPlane has no setpoint timeout."""

__all__ = ["ARDUPLANE_PROFILE", "SIM_HDG_TAU_S"]
