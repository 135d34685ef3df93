"""The closest pair of a fleet: the compiled sorted scan against every pair in numpy, to
the bit and to the pair on ties; the station's running minimum against the whole
trajectory's."""

from __future__ import annotations

import numpy as np
import pytest

from bridge.separation import SeparationMonitor, min_separation
from units.compiled import closest_pair


def _fleet(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    east = rng.uniform(-3000.0, 3000.0, n) + rng.uniform(0, 1) * 1e5
    north = rng.normal(0.0, rng.choice([1.0, 50.0, 400.0]), n)
    if n >= 4:  # ties: repeated points and repeated east values
        k = rng.integers(0, n, 3)
        east[k[0]], north[k[0]] = east[k[1]], north[k[1]]
        east[k[2]] = east[k[1]]
    return east, north


def _every_pair(east: np.ndarray, north: np.ndarray) -> tuple[float, int, int]:
    iu, ju = np.triu_indices(east.size, k=1)
    d = np.hypot(east[iu] - east[ju], north[iu] - north[ju])
    k = int(np.argmin(d))  # the first minimum: the lowest (i, j)
    return float(d[k]), int(iu[k]), int(ju[k])


@pytest.mark.parametrize("seed", range(200))
def test_the_sorted_scan_is_the_every_pair_minimum_to_the_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 80))
    east, north = _fleet(rng, n)
    m, i, j = closest_pair(east, north)
    assert (m, i, j) == _every_pair(east, north)
    # A column of a (n, 2) array, as the station passes it: the same answer.
    pts = np.stack([east, north], axis=1)
    assert closest_pair(pts[:, 0], pts[:, 1]) == (m, i, j)


def test_fewer_than_two_points_have_no_pair() -> None:
    assert closest_pair(np.zeros(1), np.zeros(1)) == (np.inf, -1, -1)
    assert closest_pair(np.zeros(0), np.zeros(0)) == (np.inf, -1, -1)


def test_the_running_minimum_is_the_trajectorys() -> None:
    rng = np.random.default_rng(7)
    ids = [11, 3, 25, 8, 14, 2]
    t = np.arange(0.0, 30.0, 0.1)
    east = 25.0 * t[:, None] + rng.uniform(0, 400, len(ids))
    north = np.sin(t[:, None] * rng.uniform(0.1, 0.5, len(ids))) * 60.0
    monitor = SeparationMonitor()
    for k, t_s in enumerate(t.tolist()):
        monitor.update(t_s, ids, east[k], north[k])
    assert monitor.minimum == min_separation(t, ids, east, north)


def _every_pair_over_time(
    t: np.ndarray, ids: list[int], east: np.ndarray, north: np.ndarray
) -> tuple[float, float, tuple[int, int]]:
    iu, ju = np.triu_indices(len(ids), k=1)
    d = np.hypot(east[:, iu] - east[:, ju], north[:, iu] - north[:, ju])
    k, p = np.unravel_index(int(np.argmin(d)), d.shape)  # the first row, the lowest pair
    return float(d[k, p]), float(t[k]), (ids[int(iu[p])], ids[int(ju[p])])


@pytest.mark.parametrize("seed", range(60))
def test_a_trajectorys_minimum_is_every_pairs_at_every_sample(seed: int) -> None:
    """``min_separation`` scans each sample compiled (``closest_over_rows``): the same
    distance, time and pair as every pair at every sample, ties across samples (the
    first) and within one (the lowest pair) included."""
    rng = np.random.default_rng(seed)
    steps, n = int(rng.integers(1, 50)), int(rng.integers(2, 40))
    east = rng.uniform(-800.0, 800.0, (steps, n))
    north = rng.normal(0.0, rng.choice([1.0, 60.0, 400.0]), (steps, n))
    if seed % 2:
        east[steps // 2], north[steps // 2] = east[0], north[0]  # the same sample again
        k = rng.integers(0, n, 2)
        east[:, k[0]], north[:, k[0]] = east[:, k[1]], north[:, k[1]] + 1e-9
    ids = [int(v) for v in rng.permutation(250)[:n] + 1]
    t = np.arange(steps) * 0.02
    got = min_separation(t, ids, east, north)
    assert got is not None and (got.m, got.t_s, got.pair) == _every_pair_over_time(
        t, ids, east, north
    )


def test_positions_not_all_finite_are_scanned_every_pair() -> None:
    east = np.array([[0.0, 10.0, np.nan], [0.0, 5.0, 20.0]])
    north = np.zeros((2, 3))
    got = min_separation(np.array([0.0, 0.1]), [1, 2, 3], east, north)
    assert got is not None and np.isnan(got.m) and got.t_s == 0.0  # numpy's argmin takes NaN


def test_finite_positions_at_no_finite_distance_are_scanned_every_pair() -> None:
    """Two points at opposite ends of the float range: the distance overflows, the
    sorted scan finds no pair (row -1), and the answer is every pair's (inf, 1 and 2)."""
    east, north = np.array([[1e308, -1e308]]), np.zeros((1, 2))
    with np.errstate(over="ignore"):
        got = min_separation(np.array([0.0]), [1, 2], east, north)
    assert got is not None and got.m == np.inf and got.t_s == 0.0 and got.pair == (1, 2)
