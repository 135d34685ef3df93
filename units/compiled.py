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


@jit
def fixes_to_corridor(
    rot: np.ndarray,
    base: np.ndarray,
    sin_bearing: float,
    cos_bearing: float,
    bearing_deg: float,
    time_boot_ms: np.ndarray,
    lat_e7: np.ndarray,
    lon_e7: np.ndarray,
    alt_mm: np.ndarray,
    vn_cm_s: np.ndarray,
    ve_cm_s: np.ndarray,
    bounds: tuple[int, int, float],
    out: np.ndarray,
    good: np.ndarray,
) -> int:
    """GLOBAL_POSITION_INT rows -> corridor fixes, as columns into ``out`` (6 by n):
    time (s), x, y, up, speed (m/s), course. ``GeoAnchor.fix_to_corridor`` for a whole
    frame of fixes, the same operations in the same order, so the same bits (a test
    checks). ``good[i]``: row i within ``bounds`` (|lat|, |lon| in degE7, the speed in
    cm/s at most). Returns how many rows are not.

    The speed is the square root of the exact integer sum of squares: for integers that
    is CPython's ``math.hypot`` to the bit (its own algorithm, not C's hypot), checked
    for every pair up to 20,001 cm/s each way and on 5 million random int16 pairs
    (2026-12-21)."""
    deg = math.pi / 180.0
    to_deg = 180.0 / math.pi
    two_pi = 2.0 * math.pi
    lat_max, lon_max, speed_max = bounds
    bad = 0
    for i in range(lat_e7.size):
        lat = (lat_e7[i] / 1e7) * deg
        lon = (lon_e7[i] / 1e7) * deg
        alt = alt_mm[i] / 1000.0
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        n = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * (sin_lat * sin_lat))
        dx = (n + alt) * cos_lat * math.cos(lon) - base[0]
        dy = (n + alt) * cos_lat * math.sin(lon) - base[1]
        dz = (n * (1.0 - WGS84_E2) + alt) * sin_lat - base[2]
        east = rot[0, 0] * dx + rot[0, 1] * dy
        north = rot[1, 0] * dx + rot[1, 1] * dy + rot[1, 2] * dz
        up = rot[2, 0] * dx + rot[2, 1] * dy + rot[2, 2] * dz
        vn, ve = np.int64(vn_cm_s[i]), np.int64(ve_cm_s[i])
        heading = (math.atan2(float(ve), float(vn)) * to_deg) % 360.0
        course = ((bearing_deg - heading) * deg + math.pi) % two_pi - math.pi
        speed_cm_s = math.sqrt(float(vn * vn + ve * ve))
        out[0, i] = time_boot_ms[i] / 1000.0
        out[1, i] = east * sin_bearing + north * cos_bearing
        out[2, i] = -east * cos_bearing + north * sin_bearing
        out[3, i] = up
        out[4, i] = speed_cm_s / 100.0
        out[5, i] = course
        good[i] = (
            abs(np.int64(lat_e7[i])) <= lat_max
            and abs(np.int64(lon_e7[i])) <= lon_max
            and speed_cm_s <= speed_max
        )
        if not good[i]:
            bad += 1
    return bad


@jit
def closest_pair(east: np.ndarray, north: np.ndarray) -> tuple[float, int, int]:
    """The two closest of n points (distance, i, j with i < j; the lowest such pair on
    a tie); inf if n < 2. Sorted by east, the scan stops for each point at the first
    one farther east than the best distance so far: about n log n for a spread fleet.
    The distance is libm's ``hypot``, as numpy's: the same bits as a scan of every
    pair with ``np.hypot`` (``math.hypot`` in CPython is another algorithm)."""
    n = east.size
    best, bi, bj = np.inf, -1, -1
    order = np.argsort(east)
    for a in range(n):
        i = order[a]
        for b in range(a + 1, n):
            j = order[b]
            dx = east[j] - east[i]
            if dx > best:
                break
            dist = math.hypot(east[i] - east[j], north[i] - north[j])
            lo, hi = (i, j) if i < j else (j, i)
            # Ties go to the lowest (i, j), as a scan of every pair in order would.
            if dist < best or (dist == best and (lo < bi or (lo == bi and hi < bj))):
                best, bi, bj = dist, lo, hi
    return best, bi, bj


@jit
def closest_over_rows(east: np.ndarray, north: np.ndarray) -> tuple[float, int, int, int]:
    """``closest_pair`` of every row of (T, n) positions: the least distance, the first
    row it comes at and its pair (i < j, the lowest on a tie); the same as one scan of
    every pair at every row with ``np.hypot`` and the first ``argmin``. Row -1: no
    finite distance."""
    best, bk, bi, bj = np.inf, -1, -1, -1
    for k in range(east.shape[0]):
        m, i, j = closest_pair(east[k], north[k])
        if m < best:
            best, bk, bi, bj = m, k, i, j
    return best, bk, bi, bj
