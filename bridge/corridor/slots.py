"""Loiter slots (SPEC section 3): N equiangular virtual slots moving at V_s.

Slot k sits at polar angle phi_k(t) = phi_0 + k * alpha + (V_s / R_L) t on the loiter
circle (counter-clockwise); D is at polar angle 0 and I at pi.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from bridge.corridor.geometry import TWO_PI
from units import wrap_pi


@dataclass(frozen=True)
class SlotPass:
    slot: int
    t_s: float


@dataclass(frozen=True)
class LoiterSlots:
    count: int
    radius_m: float
    speed_m_s: float
    phase_rad: float
    """Polar angle of slot 0 at t = 0."""

    def __post_init__(self) -> None:
        if self.count < 2:
            raise ValueError(f"a loiter needs at least 2 slots, got {self.count}")
        if self.radius_m <= 0 or self.speed_m_s <= 0:
            raise ValueError("loiter radius and slot speed must be positive")

    @property
    def spacing_rad(self) -> float:
        return TWO_PI / self.count

    @property
    def rate_rad_s(self) -> float:
        return self.speed_m_s / self.radius_m

    @property
    def lap_s(self) -> float:
        return TWO_PI / self.rate_rad_s

    def _check(self, slot: int) -> None:
        if not 0 <= slot < self.count:
            raise ValueError(f"slot must be in 0..{self.count - 1}, got {slot}")

    def angle_rad(self, slot: int, t_s: float) -> float:
        """Polar angle of ``slot`` at ``t_s``, in [0, 2 pi)."""
        self._check(slot)
        return (self.phase_rad + slot * self.spacing_rad + self.rate_rad_s * t_s) % TWO_PI

    def position(self, slot: int, t_s: float) -> tuple[float, float]:
        a = self.angle_rad(slot, t_s)
        return self.radius_m * math.cos(a), self.radius_m * math.sin(a)

    def along_m(self, slot: int, t_s: float) -> float:
        """Arc length of the slot counter-clockwise from D, in [0, 2 pi R_L)."""
        return self.angle_rad(slot, t_s) * self.radius_m

    def next_pass_of_d(self, slot: int, t_s: float, *, strictly_after: bool = False) -> float:
        """Time at which ``slot`` next reaches D (polar angle 0) at or after ``t_s``."""
        to_go = (-self.angle_rad(slot, t_s)) % TWO_PI
        if strictly_after and to_go < 1e-12:
            to_go = TWO_PI
        return t_s + to_go / self.rate_rad_s

    def next_pass_of_i(self, slot: int, t_s: float) -> float:
        """Time at which ``slot`` next reaches I (polar angle pi, where the incoming
        transit lane meets the circle) at or after ``t_s``."""
        to_go = (math.pi - self.angle_rad(slot, t_s)) % TWO_PI
        return t_s + to_go / self.rate_rad_s

    def next_slot_at_d(self, t_s: float) -> SlotPass:
        """Which slot passes D next, and when."""
        passes = [SlotPass(k, self.next_pass_of_d(k, t_s)) for k in range(self.count)]
        return min(passes, key=lambda p: p.t_s)

    def along_track_error_m(self, slot: int, t_s: float, x_m: float, y_m: float) -> float:
        """Arc length by which a vehicle at (x, y) is ahead (+) or behind (-) its slot."""
        vehicle = math.atan2(y_m, x_m)
        return wrap_pi(vehicle - self.angle_rad(slot, t_s)) * self.radius_m

    def nearest_slot(self, t_s: float, x_m: float, y_m: float) -> int:
        return min(
            range(self.count),
            key=lambda k: abs(self.along_track_error_m(k, t_s, x_m, y_m)),
        )
