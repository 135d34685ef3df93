"""Local east/north/up <-> WGS-84 for arrays, through Earth-centred Earth-fixed
coordinates (the same tangent plane a ground station uses, so positions agree to
floating-point precision)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
A_M = 6378137.0
F = 1.0 / 298.257223563
E2 = F * (2.0 - F)


def _ecef(lat_rad: FloatArray, lon_rad: FloatArray, alt_m: FloatArray) -> FloatArray:
    n = A_M / np.sqrt(1.0 - E2 * np.sin(lat_rad) ** 2)
    return np.stack(
        [
            (n + alt_m) * np.cos(lat_rad) * np.cos(lon_rad),
            (n + alt_m) * np.cos(lat_rad) * np.sin(lon_rad),
            (n * (1.0 - E2) + alt_m) * np.sin(lat_rad),
        ],
        axis=-1,
    )


@dataclass(frozen=True)
class Origin:
    lat_deg: float
    lon_deg: float
    alt_m: float

    def __post_init__(self) -> None:
        if not -85.0 <= self.lat_deg <= 85.0 or not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(
                f"origin must have latitude in [-85, 85] and longitude in [-180, 180] "
                f"degrees, got {self.lat_deg}, {self.lon_deg}"
            )

    def _frame(self) -> tuple[FloatArray, FloatArray]:
        lat0, lon0 = np.radians(self.lat_deg), np.radians(self.lon_deg)
        sl, cl, so, co = np.sin(lat0), np.cos(lat0), np.sin(lon0), np.cos(lon0)
        rot = np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])
        base = _ecef(np.asarray(lat0), np.asarray(lon0), np.asarray(self.alt_m))
        return rot, base

    def to_geodetic(
        self, east_m: FloatArray, north_m: FloatArray, up_m: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(lat_deg, lon_deg, alt_m) arrays."""
        rot, base = self._frame()
        enu = np.stack([np.asarray(east_m), np.asarray(north_m), np.asarray(up_m)], axis=-1)
        xyz = base + enu @ rot
        x, y, z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
        lon = np.arctan2(y, x)
        p = np.hypot(x, y)
        lat = np.arctan2(z, p * (1.0 - E2))
        alt = np.zeros_like(p)
        for _ in range(6):
            n = A_M / np.sqrt(1.0 - E2 * np.sin(lat) ** 2)
            alt = p / np.cos(lat) - n
            lat = np.arctan2(z, p * (1.0 - E2 * n / (n + alt)))
        return np.degrees(lat), np.degrees(lon), alt

    def to_enu(
        self, lat_deg: FloatArray, lon_deg: FloatArray, alt_m: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        rot, base = self._frame()
        xyz = _ecef(np.radians(lat_deg), np.radians(lon_deg), np.asarray(alt_m)) - base
        enu = xyz @ rot.T
        return enu[..., 0], enu[..., 1], enu[..., 2]
