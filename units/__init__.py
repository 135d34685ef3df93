"""Units and frames shared by ``sim`` and ``bridge`` (a leaf: it imports neither).

- ``G_M_S2``: standard gravity.
- WGS-84 <-> Earth-centred Earth-fixed <-> local east/north/up at an origin, for scalars
  (``LocalFrame.to_geodetic`` / ``to_enu``) and for numpy arrays (``*_array``). Both go
  through ECEF, so a round trip is exact to floating-point precision.
- Compass heading (0 = north, clockwise, degrees) <-> mathematical course (0 = east or
  the frame's +x, counter-clockwise, radians).
"""

from units.angles import (
    compass_to_math_rad,
    course_to_heading_deg,
    heading_to_course_rad,
    math_to_compass_deg,
    wrap_pi,
)
from units.geodesy import G_M_S2, WGS84_A_M, WGS84_E2, WGS84_F, LocalFrame

__all__ = [
    "G_M_S2",
    "WGS84_A_M",
    "WGS84_E2",
    "WGS84_F",
    "LocalFrame",
    "compass_to_math_rad",
    "course_to_heading_deg",
    "heading_to_course_rad",
    "math_to_compass_deg",
    "wrap_pi",
]
