"""The simulator's local frame: east/north/up metres about a geodetic origin.

The geodesy itself (WGS-84 through ECEF) lives in the shared leaf package ``units``,
so the simulator and a ground station built on it convert positions identically.
"""

from __future__ import annotations

from units import LocalFrame

Origin = LocalFrame
"""A fleet's geodetic origin; ``to_geodetic_array`` / ``to_enu_array`` for the fleet."""

__all__ = ["Origin"]
