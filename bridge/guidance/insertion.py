"""The paper's Algorithm 1, made precise (SPEC section 4), as candidate insertions.

Positions are distances upstream of Q (d = x_Q - x) of the main-lane UAVs at the
decision instant. ``paper_choice`` is Algorithm 1 exactly; ``candidates`` lists every
insertion it could make, in the order the planner tries them: the fitting gaps
nearest Q first (the first is the paper's choice), then compression into the gaps
from the largest down (the first is the paper's h).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from bridge.corridor.design import CorridorDesign


class Kind(StrEnum):
    FRONT = "front"
    GAP = "gap"
    END = "end"
    COMPRESS = "compress"
    DEFER = "defer"


@dataclass(frozen=True)
class Patch:
    """The main-lane UAVs in the insertion patch at the decision instant."""

    front_m: float
    end_m: float
    indices: tuple[int, ...]
    """Indices into the caller's arrays, nearest Q first."""
    upstream_m: tuple[float, ...]
    """Their distances upstream of Q, ascending."""

    @property
    def count(self) -> int:
        return len(self.indices)

    @property
    def length_m(self) -> float:
        return self.end_m - self.front_m

    def gaps_m(self) -> tuple[float, ...]:
        """g_0 = d_1 - d_Pmin, g_j = d_{j+1} - d_j, g_m = d_Pmax - d_m (m + 1 gaps)."""
        if not self.upstream_m:
            return (self.length_m,)
        d = self.upstream_m
        inner = tuple(d[j + 1] - d[j] for j in range(len(d) - 1))
        return (d[0] - self.front_m, *inner, self.end_m - d[-1])


@dataclass(frozen=True)
class Candidate:
    kind: Kind
    t_out_s: float
    gap_index: int
    """j of the gap g_j used (0-based)."""
    insert_at_m: float
    """Insertion point's distance upstream of Q at the decision instant (V_m t_out)."""

    @property
    def h(self) -> int | None:
        """The paper's 1-based segment index, for compression."""
        return self.gap_index + 1 if self.kind is Kind.COMPRESS else None


def find_patch(design: CorridorDesign, upstream_m: NDArray[np.float64]) -> Patch:
    d = np.asarray(upstream_m, dtype=np.float64)
    inside = np.flatnonzero((d >= design.patch_min_m) & (d <= design.patch_max_m))
    order = inside[np.argsort(d[inside], kind="stable")]
    return Patch(
        front_m=design.patch_min_m,
        end_m=design.patch_max_m,
        indices=tuple(int(i) for i in order),
        upstream_m=tuple(float(d[i]) for i in order),
    )


def patch_is_full(patch: Patch, spacing_m: float) -> bool:
    """The paper's necessary condition fails: dP < m d_s."""
    return patch.length_m < patch.count * spacing_m


def fitting_gaps(patch: Patch, main_speed_m_s: float, spacing_m: float) -> list[Candidate]:
    """Every gap that fits without moving anyone, nearest Q first."""
    out: list[Candidate] = []
    if patch.count == 0:
        return [Candidate(Kind.FRONT, patch.front_m / main_speed_m_s, 0, patch.front_m)]
    gaps = patch.gaps_m()
    m = patch.count
    d = patch.upstream_m
    for j, g in enumerate(gaps):
        if j == 0:
            if g > spacing_m:
                out.append(Candidate(Kind.FRONT, patch.front_m / main_speed_m_s, 0, patch.front_m))
        elif j == m:
            if g > spacing_m:
                out.append(Candidate(Kind.END, patch.end_m / main_speed_m_s, m, patch.end_m))
        elif g > 2 * spacing_m:
            mid = (d[j - 1] + d[j]) / 2
            out.append(Candidate(Kind.GAP, mid / main_speed_m_s, j, mid))
    return out


def compression(patch: Patch, main_speed_m_s: float, spacing_m: float, gap_index: int) -> Candidate:
    """Make room in gap g_j: t_out = (d_Pmax - ((m + 1) - h) d_s) / V_m, h = j + 1."""
    h = gap_index + 1
    insert_at = patch.end_m - ((patch.count + 1) - h) * spacing_m
    return Candidate(Kind.COMPRESS, insert_at / main_speed_m_s, gap_index, insert_at)


def compression_order(patch: Patch) -> list[int]:
    """Gap indices from the largest gap down; ties nearest Q first (MATLAB's find)."""
    gaps = patch.gaps_m()
    return sorted(range(len(gaps)), key=lambda j: (-gaps[j], j))


def paper_choice(patch: Patch, main_speed_m_s: float, spacing_m: float) -> Candidate | None:
    """Algorithm 1 as SPEC section 4 states it; None means keep loitering."""
    if patch_is_full(patch, spacing_m):
        return None
    fits = fitting_gaps(patch, main_speed_m_s, spacing_m)
    if fits:
        return fits[0]
    return compression(patch, main_speed_m_s, spacing_m, compression_order(patch)[0])


def candidates(patch: Patch, main_speed_m_s: float, spacing_m: float) -> list[Candidate]:
    """What the planner tries, in order (empty when the patch is full)."""
    if patch_is_full(patch, spacing_m):
        return []
    out = fitting_gaps(patch, main_speed_m_s, spacing_m)
    if patch.count > 0:
        out += [compression(patch, main_speed_m_s, spacing_m, j) for j in compression_order(patch)]
    return out
