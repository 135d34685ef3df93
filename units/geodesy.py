"""WGS-84, Earth-centred Earth-fixed and local east/north/up frames (pure)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

G_M_S2 = 9.80665
WGS84_A_M = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    lat = math.radians(lat_deg)
    lon = math.radians(lon_deg)
    # The square as a product, as the compiled kernels and numpy square (CPython's
    # ``** 2`` is C's pow, one ulp off the product about once in a thousand).
    s = math.sin(lat)
    n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * (s * s))
    return (
        (n + alt_m) * math.cos(lat) * math.cos(lon),
        (n + alt_m) * math.cos(lat) * math.sin(lon),
        (n * (1.0 - WGS84_E2) + alt_m) * math.sin(lat),
    )


def ecef_to_geodetic(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Inverse of ``geodetic_to_ecef`` by fixed-point iteration (sub-millimetre in six
    steps anywhere but within a few km of the poles, which an origin excludes)."""
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1.0 - WGS84_E2))
    alt = 0.0
    for _ in range(6):
        s = math.sin(lat)
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * (s * s))
        alt = p / math.cos(lat) - n
        lat = math.atan2(z, p * (1.0 - WGS84_E2 * n / (n + alt)))
    return math.degrees(lat), math.degrees(lon), alt


def _ecef_array(lat_rad: FloatArray, lon_rad: FloatArray, alt_m: FloatArray) -> FloatArray:
    n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(lat_rad) ** 2)
    return np.stack(
        [
            (n + alt_m) * np.cos(lat_rad) * np.cos(lon_rad),
            (n + alt_m) * np.cos(lat_rad) * np.sin(lon_rad),
            (n * (1.0 - WGS84_E2) + alt_m) * np.sin(lat_rad),
        ],
        axis=-1,
    )


@dataclass(frozen=True)
class LocalFrame:
    """The local tangent plane (east/north/up) at a geodetic origin."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    _rot: FloatArray = field(init=False, repr=False, compare=False)
    _base: tuple[float, float, float] = field(init=False, repr=False, compare=False)
    _base_xyz: FloatArray = field(init=False, repr=False, compare=False)
    _r: tuple[float, ...] = field(init=False, repr=False, compare=False)
    """The rotation as nine Python floats, row by row, for the scalar conversions."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -85.0 <= self.lat_deg <= 85.0):
            raise ValueError(f"origin latitude must be in [-85, 85] degrees, got {self.lat_deg}")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"origin longitude must be in [-180, 180] degrees, got {self.lon_deg}")
        if not math.isfinite(self.alt_m):
            raise ValueError(f"origin altitude must be a finite number, got {self.alt_m}")
        lat0, lon0 = math.radians(self.lat_deg), math.radians(self.lon_deg)
        sl, cl, so, co = math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0)
        rot = np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])
        object.__setattr__(self, "_rot", rot)
        object.__setattr__(self, "_base", geodetic_to_ecef(self.lat_deg, self.lon_deg, self.alt_m))
        object.__setattr__(self, "_base_xyz", np.array(self._base))
        object.__setattr__(self, "_r", tuple(float(v) for v in rot.ravel()))

    @property
    def ecef_rotation(self) -> FloatArray:
        """ENU row vectors in ECEF: ``ecef = ecef_origin + enu @ ecef_rotation``."""
        return self._rot

    @property
    def ecef_origin(self) -> FloatArray:
        """The origin in ECEF, metres."""
        return self._base_xyz

    # -- scalars -------------------------------------------------------------------
    def to_geodetic(
        self, east_m: float, north_m: float, up_m: float = 0.0
    ) -> tuple[float, float, float]:
        """Local east/north/up -> (lat_deg, lon_deg, alt_m)."""
        r00, r01, _r02, r10, r11, r12, r20, r21, r22 = self._r
        x0, y0, z0 = self._base
        dx = r00 * east_m + r10 * north_m + r20 * up_m
        dy = r01 * east_m + r11 * north_m + r21 * up_m
        dz = r12 * north_m + r22 * up_m
        return ecef_to_geodetic(x0 + dx, y0 + dy, z0 + dz)

    def to_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m) -> local east/north/up."""
        r00, r01, _r02, r10, r11, r12, r20, r21, r22 = self._r
        x0, y0, z0 = self._base
        x, y, z = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
        dx, dy, dz = x - x0, y - y0, z - z0
        return (
            r00 * dx + r01 * dy,
            r10 * dx + r11 * dy + r12 * dz,
            r20 * dx + r21 * dy + r22 * dz,
        )

    # -- arrays --------------------------------------------------------------------
    def to_geodetic_array(
        self, east_m: FloatArray, north_m: FloatArray, up_m: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """1-D arrays of local east/north/up -> arrays of (lat_deg, lon_deg, alt_m), as
        ``to_geodetic`` computes each (one compiled loop, ``units.compiled``)."""
        from units.compiled import enu_to_geodetic

        e, n, u = (
            np.ascontiguousarray(a, dtype=np.float64).ravel() for a in (east_m, north_m, up_m)
        )
        lat, lon, alt = np.empty_like(e), np.empty_like(e), np.empty_like(e)
        enu_to_geodetic(self._rot, self._base_xyz, e, n, u, lat, lon, alt)
        return lat, lon, alt

    def to_enu_array(
        self, lat_deg: FloatArray, lon_deg: FloatArray, alt_m: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        xyz = _ecef_array(np.radians(lat_deg), np.radians(lon_deg), np.asarray(alt_m))
        enu = (xyz - np.asarray(self._base)) @ self._rot.T
        return enu[..., 0], enu[..., 1], enu[..., 2]
