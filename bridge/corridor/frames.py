"""Corridor frame <-> local east/north <-> WGS-84, and course <-> compass heading.

The corridor frame's +x points along the compass bearing of the main-lane flow and +y
90 degrees to its left; (x, y) = (0, 0) is the loiter centre O, anchored at a geodetic
position. East/north/up is the local tangent plane at O on the WGS-84 ellipsoid; the
geodetic conversion goes through Earth-centred Earth-fixed coordinates, so a round trip
is exact to floating-point precision.
The geodesy and the heading conversions themselves live in the shared leaf ``units``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from units import (
    WGS84_A_M,
    WGS84_E2,
    LocalFrame,
    course_to_heading_deg,
    heading_to_course_rad,
)
from units.angles import TWO_PI


@dataclass(frozen=True)
class GeoAnchor:
    """Where the corridor sits on Earth: O's geodetic position and the main-lane bearing."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    bearing_deg: float

    _frame: LocalFrame = field(init=False, repr=False, compare=False)
    _sb: float = field(init=False, repr=False, compare=False)
    _cb: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_frame", LocalFrame(self.lat_deg, self.lon_deg, self.alt_m))
        b = math.radians(self.bearing_deg)
        object.__setattr__(self, "_sb", math.sin(b))
        object.__setattr__(self, "_cb", math.cos(b))

    # -- corridor <-> east/north ------------------------------------------------
    def corridor_to_en(self, x_m: float, y_m: float) -> tuple[float, float]:
        sb, cb = self._sb, self._cb
        return x_m * sb - y_m * cb, x_m * cb + y_m * sb

    def en_to_corridor(self, east_m: float, north_m: float) -> tuple[float, float]:
        sb, cb = self._sb, self._cb
        return east_m * sb + north_m * cb, -east_m * cb + north_m * sb

    # -- east/north/up <-> geodetic ---------------------------------------------
    def enu_to_geodetic(
        self, east_m: float, north_m: float, up_m: float = 0.0
    ) -> tuple[float, float, float]:
        return self._frame.to_geodetic(east_m, north_m, up_m)

    def geodetic_to_enu(
        self, lat_deg: float, lon_deg: float, alt_m: float
    ) -> tuple[float, float, float]:
        return self._frame.to_enu(lat_deg, lon_deg, alt_m)

    # -- corridor <-> geodetic -------------------------------------------------
    def corridor_to_geodetic(
        self, x_m: float, y_m: float, up_m: float = 0.0
    ) -> tuple[float, float, float]:
        """Corridor point at height ``up_m`` above O's tangent plane -> (lat, lon, alt)."""
        e, n = self.corridor_to_en(x_m, y_m)
        return self.enu_to_geodetic(e, n, up_m)

    def geodetic_to_corridor(
        self, lat_deg: float, lon_deg: float, alt_m: float
    ) -> tuple[float, float, float]:
        """(lat, lon, alt) -> corridor (x, y) and height above O's tangent plane."""
        e, n, u = self.geodetic_to_enu(lat_deg, lon_deg, alt_m)
        x, y = self.en_to_corridor(e, n)
        return x, y, u

    def fix_to_corridor(
        self, lat_e7: int, lon_e7: int, alt_mm: int, vn_cm_s: int, ve_cm_s: int
    ) -> tuple[float, float, float, float, float]:
        """GLOBAL_POSITION_INT's position and velocity -> corridor (x, y, up, speed,
        course): ``geodetic_to_corridor`` and ``heading_to_course_rad`` of the velocity's
        compass heading, fused into one call for the hot path, the same operations in
        the same order (so the same bits)."""
        r00, r01, _r02, r10, r11, r12, r20, r21, r22 = self._frame._r
        x0, y0, z0 = self._frame._base
        lat = math.radians(lat_e7 / 1e7)
        lon = math.radians(lon_e7 / 1e7)
        alt = alt_mm / 1000.0
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * (sin_lat * sin_lat))
        dx = (n + alt) * cos_lat * math.cos(lon) - x0
        dy = (n + alt) * cos_lat * math.sin(lon) - y0
        dz = (n * (1.0 - WGS84_E2) + alt) * sin_lat - z0
        east = r00 * dx + r01 * dy
        north = r10 * dx + r11 * dy + r12 * dz
        up = r20 * dx + r21 * dy + r22 * dz
        sb, cb = self._sb, self._cb
        speed = math.hypot(vn_cm_s, ve_cm_s) / 100.0
        heading_deg = math.degrees(math.atan2(ve_cm_s, vn_cm_s)) % 360.0
        course = (math.radians(self.bearing_deg - heading_deg) + math.pi) % TWO_PI - math.pi
        return east * sb + north * cb, -east * cb + north * sb, up, speed, course

    def fixes_to_corridor(
        self,
        time_boot_ms: np.ndarray,
        lat_e7: np.ndarray,
        lon_e7: np.ndarray,
        alt_mm: np.ndarray,
        vn_cm_s: np.ndarray,
        ve_cm_s: np.ndarray,
        bounds: tuple[int, int, float],
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """``fix_to_corridor`` for a frame of fixes at once (one compiled loop, the
        same bits): (columns of time in s, x, y, up, speed in m/s and course; whether
        each row is within ``bounds``: |lat|, |lon| in degE7, speed in cm/s; how many
        rows are not)."""
        from units.compiled import fixes_to_corridor

        n = lat_e7.size
        out, good = np.empty((6, n)), np.empty(n, dtype=np.bool_)
        frame = self._frame
        bad = fixes_to_corridor(
            frame.ecef_rotation, frame.ecef_origin, self._sb, self._cb, self.bearing_deg,
            time_boot_ms, lat_e7, lon_e7, alt_mm, vn_cm_s, ve_cm_s, bounds, out, good,
        )  # fmt: skip
        return out, good, bad

    def course_to_heading_deg(self, course_rad: float) -> float:
        return course_to_heading_deg(course_rad, self.bearing_deg)

    def heading_to_course_rad(self, heading_deg: float) -> float:
        return heading_to_course_rad(heading_deg, self.bearing_deg)
