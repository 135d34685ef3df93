"""Separation monitoring on trajectories (pure)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from units.compiled import closest_over_rows, closest_pair


@dataclass(frozen=True)
class MinSeparation:
    m: float
    t_s: float
    pair: tuple[int, int]

    def to_json(self) -> dict[str, object]:
        return {"m": round(self.m, 3), "t_s": round(self.t_s, 3), "pair": list(self.pair)}


def min_separation(
    t_s: NDArray[np.float64],
    ids: list[int],
    east_m: NDArray[np.float64],
    north_m: NDArray[np.float64],
) -> MinSeparation | None:
    """Closest approach of any two of n vehicles over T samples ((T, n) positions).

    Each sample's closest pair by the compiled sorted scan (``closest_over_rows``),
    about n log n a sample: a truth log of 251 vehicles over 60 s took 2.3 s as every
    pair in numpy. The same distance, time and pair, to the bit; positions that are not
    all finite, or no pair of them at a finite distance (the scan's row -1), take the
    scan of every pair (its answer for them: a NaN, or the first infinite pair)."""
    n = len(ids)
    if n < 2 or t_s.size == 0:
        return None
    east = np.ascontiguousarray(east_m, dtype=np.float64)
    north = np.ascontiguousarray(north_m, dtype=np.float64)
    if np.isfinite(east).all() and np.isfinite(north).all():
        m, k, i, j = closest_over_rows(east, north)
        if k >= 0:
            return MinSeparation(float(m), float(t_s[k]), (ids[i], ids[j]))
    return _every_pair(t_s, ids, east_m, north_m)


def _every_pair(
    t_s: NDArray[np.float64],
    ids: list[int],
    east_m: NDArray[np.float64],
    north_m: NDArray[np.float64],
) -> MinSeparation | None:
    """``min_separation`` by every pair at every sample, in numpy."""
    n = len(ids)
    iu, ju = np.triu_indices(n, k=1)
    best: MinSeparation | None = None
    chunk = max(1, 2_000_000 // max(iu.size, 1))
    for start in range(0, t_s.size, chunk):
        e = east_m[start : start + chunk]
        no = north_m[start : start + chunk]
        d = np.hypot(e[:, iu] - e[:, ju], no[:, iu] - no[:, ju])
        k, p = np.unravel_index(int(np.argmin(d)), d.shape)
        if best is None or d[k, p] < best.m:
            best = MinSeparation(
                float(d[k, p]), float(t_s[start + k]), (ids[int(iu[p])], ids[int(ju[p])])
            )
    return best


class SeparationMonitor:
    """The running minimum over instants: ``update(t_s, ids, x_m, y_m)`` with every
    vehicle's position at ``t_s`` (any planar frame). Each instant's closest pair is a
    compiled sorted scan (``units.compiled.closest_pair``), not every pair in numpy:
    the same minimum and pair, to the bit."""

    def __init__(self) -> None:
        self.minimum: MinSeparation | None = None

    @staticmethod
    def load_kernels() -> None:
        """Load the compiled scan before the flight, not in its first frame."""
        closest_pair(np.zeros(2), np.zeros(2))

    def update(
        self,
        t_s: float,
        ids: list[int],
        x_m: NDArray[np.float64],
        y_m: NDArray[np.float64],
    ) -> None:
        if len(ids) < 2:
            return
        m, i, j = closest_pair(x_m, y_m)
        if self.minimum is None or m < self.minimum.m:
            self.minimum = MinSeparation(float(m), t_s, (ids[i], ids[j]))
