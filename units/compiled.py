"""Compiled loops (numba) for array conversions on the hot path, and the ``jit``
decorator the other packages use for theirs.

Kernels are compiled on first use and cached beside their source (``cache=True``), so
only the first process after a change pays the compile. This module is imported
lazily by ``units.geodesy``: importing ``units`` does not load numba.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba
import numpy as np

from units.geodesy import WGS84_A_M, WGS84_E2

F = TypeVar("F", bound=Callable[..., Any])


def jit(f: F) -> F:
    """numba's ``njit`` with an on-disk cache, typed for mypy."""
    return cast(F, numba.njit(cache=True, nogil=True)(f))


@jit
def enu_to_geodetic(
    rot: np.ndarray,
    base: np.ndarray,
    east: np.ndarray,
    north: np.ndarray,
    up: np.ndarray,
    lat_deg: np.ndarray,
    lon_deg: np.ndarray,
    alt_m: np.ndarray,
) -> None:
    """Local east/north/up to WGS-84 into the output arrays: ECEF by the frame's
    rotation, then the fixed-point iteration of ``ecef_to_geodetic`` (six steps)."""
    for i in range(east.size):
        e, n_, u = east[i], north[i], up[i]
        x = base[0] + e * rot[0, 0] + n_ * rot[1, 0] + u * rot[2, 0]
        y = base[1] + e * rot[0, 1] + n_ * rot[1, 1] + u * rot[2, 1]
        z = base[2] + e * rot[0, 2] + n_ * rot[1, 2] + u * rot[2, 2]
        lon = math.atan2(y, x)
        p = math.hypot(x, y)
        lat = math.atan2(z, p * (1.0 - WGS84_E2))
        alt = 0.0
        for _ in range(6):
            s = math.sin(lat)
            nn = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
            alt = p / math.cos(lat) - nn
            lat = math.atan2(z, p * (1.0 - WGS84_E2 * nn / (nn + alt)))
        lat_deg[i] = math.degrees(lat)
        lon_deg[i] = math.degrees(lon)
        alt_m[i] = alt
