"""What a prediction starts from, in the paper's terms: the corridor at a decision
instant (``Traffic``: main-lane UAVs by their distance upstream of Q, others on
routes), a leaver's profile extended past the merge, and the closest of several
separations. The prediction itself is ``bridge.guidance.fleet_plan``.
"""

from __future__ import annotations

from dataclasses import dataclass

from bridge.corridor.lanes import Route
from bridge.guidance.speed_profile import SpeedProfile
from bridge.separation import MinSeparation


@dataclass(frozen=True)
class RouteVehicle:
    """A vehicle that keeps ``speed_m_s`` along ``route`` from arc length ``s_m``."""

    id: int
    route: Route
    s_m: float
    speed_m_s: float


@dataclass(frozen=True)
class Traffic:
    """The corridor at the decision instant ``t_s``."""

    t_s: float
    main_ids: tuple[int, ...]
    main_upstream_m: tuple[float, ...]
    """Distance upstream of Q of each main-lane vehicle."""
    main_speed_m_s: tuple[float, ...]
    outgoing_id: int
    outgoing_speed_m_s: float
    others: tuple[RouteVehicle, ...] = ()

    def __post_init__(self) -> None:
        if not len(self.main_ids) == len(self.main_upstream_m) == len(self.main_speed_m_s):
            raise ValueError("main_ids, main_upstream_m and main_speed_m_s differ in length")
        ids = [*self.main_ids, self.outgoing_id, *(v.id for v in self.others)]
        if len(set(ids)) != len(ids):
            raise ValueError(f"vehicle ids must be unique, got {sorted(ids)}")


Separation = MinSeparation
"""A prediction's closest approach; its ``t_s`` counts from the decision instant."""


def with_merge_transition(
    profile: SpeedProfile, main_speed_m_s: float, accel_m_s2: float
) -> SpeedProfile:
    """The profile extended past the merge by the change to V_m at ``accel_m_s2``."""
    final = profile.final_m_s
    t_change = abs(main_speed_m_s - final) / accel_m_s2
    if t_change < 1e-9:
        return profile
    return SpeedProfile(
        kind=profile.kind,
        times_s=(*profile.times_s, profile.duration_s + t_change),
        speeds_m_s=(*profile.speeds_m_s, main_speed_m_s),
        cruise_m_s=profile.cruise_m_s,
    )


def closest(*seps: Separation | None) -> Separation | None:
    real = [s for s in seps if s is not None]
    return min(real, key=lambda s: s.m) if real else None
