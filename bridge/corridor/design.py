"""Corridor design: the paper's Propositions 1 and 2 (SPEC section 2).

Pure arithmetic on numbers. ``design_corridor`` turns the design parameters into the
derived corridor (loiter radius R_L, loiter separation d_L, outgoing path length L and
the insertion patch) and rejects impossible designs with a message that names the
parameter and the numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


class DesignError(ValueError):
    """An impossible corridor design; the message names the parameter and the numbers."""


@dataclass(frozen=True)
class CorridorParams:
    """What a corridor designer chooses. Distances in metres, speeds in m/s.

    ``loiter_radius_m`` and ``loiter_separation_m`` are normally derived (None); give
    them to fix the geometry explicitly, and the design reports how they compare with
    the propositions. With an explicit d_L the patch length follows from it.
    """

    slots: int = 6
    safety_distance_m: float = 50.0
    speed_min_m_s: float = 15.0
    speed_max_m_s: float = 35.0
    main_lane_speed_m_s: float = 25.0
    slot_speed_m_s: float = 25.0
    transit_link_radius_m: float = 80.0
    patch_length_m: float | None = 420.0
    loiter_radius_m: float | None = None
    loiter_separation_m: float | None = None


def prop1_loiter_radius(slots: int, safety_distance_m: float) -> float:
    """Proposition 1: R_L = d_s / (2 sin^2(pi/N))."""
    return safety_distance_m / (2.0 * math.sin(math.pi / slots) ** 2)


def prop2_loiter_separation(
    patch_length_m: float,
    main_lane_speed_m_s: float,
    speed_min_m_s: float,
    speed_max_m_s: float,
    transit_link_radius_m: float,
    loiter_radius_m: float,
) -> float:
    """Proposition 2: d_L = dP / (V_m (1/V_min - 1/V_max)) - pi R_T / 2 - R_L."""
    spread = 1.0 / speed_min_m_s - 1.0 / speed_max_m_s
    return (
        patch_length_m / (main_lane_speed_m_s * spread)
        - math.pi * transit_link_radius_m / 2.0
        - loiter_radius_m
    )


@dataclass(frozen=True)
class CorridorDesign:
    """The derived corridor. All lengths in metres, speeds in m/s."""

    params: CorridorParams
    loiter_radius_m: float
    loiter_separation_m: float
    outgoing_path_m: float
    patch_min_m: float
    patch_max_m: float
    prop1_loiter_radius_m: float
    prop2_loiter_separation_m: float | None
    notes: tuple[str, ...] = field(default=())

    @property
    def patch_length_m(self) -> float:
        return self.patch_max_m - self.patch_min_m

    @property
    def slot_spacing_rad(self) -> float:
        return 2.0 * math.pi / self.params.slots

    @property
    def slot_chord_m(self) -> float:
        """Straight-line distance between neighbouring slots."""
        return 2.0 * self.loiter_radius_m * math.sin(math.pi / self.params.slots)

    @property
    def lap_time_s(self) -> float:
        return 2.0 * math.pi * self.loiter_radius_m / self.params.slot_speed_m_s

    def corridor_json(self) -> dict[str, object]:
        """The ``corridor`` object of the results file (SPEC section 9)."""
        return {
            "loiter_radius_m": round(self.loiter_radius_m, 3),
            "loiter_separation_m": round(self.loiter_separation_m, 3),
            "outgoing_path_m": round(self.outgoing_path_m, 3),
            "patch_m": [round(self.patch_min_m, 3), round(self.patch_max_m, 3)],
        }


def _check_positive(name: str, value: float) -> None:
    if not math.isfinite(value) or value <= 0.0:
        raise DesignError(f"{name} must be a positive number of metres or m/s, got {value!r}")


def _check_speed_in_limits(name: str, value: float, lo: float, hi: float) -> None:
    if not lo <= value <= hi:
        raise DesignError(
            f"{name} = {value:g} m/s is outside the speed limits [{lo:g}, {hi:g}] m/s"
        )


def design_corridor(p: CorridorParams) -> CorridorDesign:
    """Derive R_L, d_L, L and the insertion patch from the design parameters."""
    if isinstance(p.slots, bool) or not isinstance(p.slots, int) or p.slots < 2:
        raise DesignError(f"slots (N) must be an integer >= 2, got {p.slots!r}")
    _check_positive("safety_distance_m (d_s)", p.safety_distance_m)
    _check_positive("speed_min_m_s (V_min)", p.speed_min_m_s)
    _check_positive("speed_max_m_s (V_max)", p.speed_max_m_s)
    _check_positive("transit_link_radius_m (R_T)", p.transit_link_radius_m)
    if p.speed_min_m_s >= p.speed_max_m_s:
        raise DesignError(
            f"speed_min_m_s (V_min = {p.speed_min_m_s:g} m/s) must be below "
            f"speed_max_m_s (V_max = {p.speed_max_m_s:g} m/s)"
        )
    _check_speed_in_limits(
        "main_lane_speed_m_s (V_m)", p.main_lane_speed_m_s, p.speed_min_m_s, p.speed_max_m_s
    )
    _check_speed_in_limits(
        "slot_speed_m_s (V_s)", p.slot_speed_m_s, p.speed_min_m_s, p.speed_max_m_s
    )

    notes: list[str] = []
    r1 = prop1_loiter_radius(p.slots, p.safety_distance_m)
    if p.loiter_radius_m is None:
        r_l = r1
    else:
        _check_positive("loiter_radius_m (R_L)", p.loiter_radius_m)
        r_l = p.loiter_radius_m
        chord = 2.0 * r_l * math.sin(math.pi / p.slots)
        if chord < p.safety_distance_m:
            raise DesignError(
                f"loiter_radius_m (R_L) = {r_l:g} m puts neighbouring slots {chord:.3f} m "
                f"apart, closer than safety_distance_m (d_s) = {p.safety_distance_m:g} m; "
                f"Proposition 1 gives R_L = {r1:.3f} m"
            )
        if r_l < r1 - 1e-9:
            notes.append(
                f"R_L = {r_l:g} m is below Proposition 1's {r1:.3f} m: a UAV leaving its slot "
                f"along the transit lane passes within "
                f"{2 * r_l * math.sin(math.pi / p.slots) ** 2:.3f} m of the next slot's line"
            )
        elif r_l > r1 + 1e-9:
            notes.append(f"R_L = {r_l:g} m is above Proposition 1's {r1:.3f} m (more margin)")

    spread = 1.0 / p.speed_min_m_s - 1.0 / p.speed_max_m_s
    half_link = math.pi * p.transit_link_radius_m / 2.0
    d2: float | None = None
    if p.loiter_separation_m is None:
        if p.patch_length_m is None:
            raise DesignError("give patch_length_m (dP) or loiter_separation_m (d_L)")
        _check_positive("patch_length_m (dP)", p.patch_length_m)
        d2 = prop2_loiter_separation(
            p.patch_length_m,
            p.main_lane_speed_m_s,
            p.speed_min_m_s,
            p.speed_max_m_s,
            p.transit_link_radius_m,
            r_l,
        )
        d_l = d2
        if d_l <= 0.0:
            needed = p.main_lane_speed_m_s * spread * (half_link + r_l)
            raise DesignError(
                f"patch_length_m (dP) = {p.patch_length_m:g} m gives loiter separation "
                f"d_L = {d_l:.3f} m (<= 0): with R_L = {r_l:.3f} m, R_T = "
                f"{p.transit_link_radius_m:g} m and speeds [{p.speed_min_m_s:g}, "
                f"{p.speed_max_m_s:g}] m/s at V_m = {p.main_lane_speed_m_s:g} m/s the patch "
                f"must be longer than {needed:.3f} m"
            )
    else:
        d_l = p.loiter_separation_m
        if not math.isfinite(d_l) or d_l <= 0.0:
            raise DesignError(f"loiter_separation_m (d_L) must be > 0 m, got {d_l!r}")
        if p.patch_length_m is not None:
            _check_positive("patch_length_m (dP)", p.patch_length_m)
            d2 = prop2_loiter_separation(
                p.patch_length_m,
                p.main_lane_speed_m_s,
                p.speed_min_m_s,
                p.speed_max_m_s,
                p.transit_link_radius_m,
                r_l,
            )
            if abs(d2 - d_l) > 1e-6:
                notes.append(
                    f"d_L = {d_l:g} m differs from Proposition 2's {d2:.3f} m for "
                    f"dP = {p.patch_length_m:g} m: the patch follows from d_L"
                )

    length = r_l + d_l + half_link
    patch_min = p.main_lane_speed_m_s * length / p.speed_max_m_s
    patch_max = p.main_lane_speed_m_s * length / p.speed_min_m_s
    return CorridorDesign(
        params=p,
        loiter_radius_m=r_l,
        loiter_separation_m=d_l,
        outgoing_path_m=length,
        patch_min_m=patch_min,
        patch_max_m=patch_max,
        prop1_loiter_radius_m=r1,
        prop2_loiter_separation_m=d2,
        notes=tuple(notes),
    )
