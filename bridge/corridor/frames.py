"""Corridor frame <-> local east/north <-> WGS-84, and course <-> compass heading.

The corridor frame's +x points along the compass bearing of the main-lane flow and +y
90 degrees to its left; (x, y) = (0, 0) is the loiter centre O, anchored at a geodetic
position. East/north/up is the local tangent plane at O on the WGS-84 ellipsoid; the
geodetic conversion goes through Earth-centred Earth-fixed coordinates, so a round trip
is exact to floating-point precision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def course_to_heading_deg(course_rad: float, bearing_deg: float) -> float:
    """Corridor course (0 = +x, counter-clockwise, rad) -> compass heading (deg, [0, 360))."""
    return (bearing_deg - math.degrees(course_rad)) % 360.0


def heading_to_course_rad(heading_deg: float, bearing_deg: float) -> float:
    """Compass heading (0 = north, clockwise, deg) -> corridor course in [-pi, pi)."""
    c = math.radians(bearing_deg - heading_deg)
    return (c + math.pi) % (2.0 * math.pi) - math.pi


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    lat = math.radians(lat_deg)
    lon = math.radians(lon_deg)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** 2)
    return (
        (n + alt_m) * math.cos(lat) * math.cos(lon),
        (n + alt_m) * math.cos(lat) * math.sin(lon),
        (n * (1.0 - WGS84_E2) + alt_m) * math.sin(lat),
    )


def ecef_to_geodetic(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Inverse of ``geodetic_to_ecef`` by fixed-point iteration (sub-millimetre in 5 steps
    anywhere but within a few km of the poles, which a corridor anchor excludes)."""
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - WGS84_E2))
    alt = 0.0
    for _ in range(6):
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** 2)
        alt = p / math.cos(lat) - n
        lat = math.atan2(z, p * (1.0 - WGS84_E2 * n / (n + alt)))
    return math.degrees(lat), math.degrees(lon), alt


@dataclass(frozen=True)
class GeoAnchor:
    """Where the corridor sits on Earth: O's geodetic position and the main-lane bearing."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    bearing_deg: float

    def __post_init__(self) -> None:
        if not -85.0 <= self.lat_deg <= 85.0:
            raise ValueError(f"origin latitude must be in [-85, 85] degrees, got {self.lat_deg}")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"origin longitude must be in [-180, 180] degrees, got {self.lon_deg}")

    # -- corridor <-> east/north ------------------------------------------------
    def corridor_to_en(self, x_m: float, y_m: float) -> tuple[float, float]:
        b = math.radians(self.bearing_deg)
        sb, cb = math.sin(b), math.cos(b)
        return x_m * sb - y_m * cb, x_m * cb + y_m * sb

    def en_to_corridor(self, east_m: float, north_m: float) -> tuple[float, float]:
        b = math.radians(self.bearing_deg)
        sb, cb = math.sin(b), math.cos(b)
        return east_m * sb + north_m * cb, -east_m * cb + north_m * sb

    # -- east/north/up <-> geodetic ---------------------------------------------
    def enu_to_geodetic(
        self, east_m: float, north_m: float, up_m: float = 0.0
    ) -> tuple[float, float, float]:
        lat0, lon0 = math.radians(self.lat_deg), math.radians(self.lon_deg)
        x0, y0, z0 = geodetic_to_ecef(self.lat_deg, self.lon_deg, self.alt_m)
        sl, cl = math.sin(lat0), math.cos(lat0)
        so, co = math.sin(lon0), math.cos(lon0)
        dx = -so * east_m - sl * co * north_m + cl * co * up_m
        dy = co * east_m - sl * so * north_m + cl * so * up_m
        dz = cl * north_m + sl * up_m
        return ecef_to_geodetic(x0 + dx, y0 + dy, z0 + dz)

    def geodetic_to_enu(
        self, lat_deg: float, lon_deg: float, alt_m: float
    ) -> tuple[float, float, float]:
        lat0, lon0 = math.radians(self.lat_deg), math.radians(self.lon_deg)
        x0, y0, z0 = geodetic_to_ecef(self.lat_deg, self.lon_deg, self.alt_m)
        x, y, z = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
        dx, dy, dz = x - x0, y - y0, z - z0
        sl, cl = math.sin(lat0), math.cos(lat0)
        so, co = math.sin(lon0), math.cos(lon0)
        east = -so * dx + co * dy
        north = -sl * co * dx - sl * so * dy + cl * dz
        up = cl * co * dx + cl * so * dy + sl * dz
        return east, north, up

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

    def course_to_heading_deg(self, course_rad: float) -> float:
        return course_to_heading_deg(course_rad, self.bearing_deg)

    def heading_to_course_rad(self, heading_deg: float) -> float:
        return heading_to_course_rad(heading_deg, self.bearing_deg)
