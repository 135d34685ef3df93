"""Pure corridor geometry: design, lanes, frames and loiter slots (no I/O)."""

from bridge.corridor.design import CorridorDesign, CorridorParams, DesignError, design_corridor
from bridge.corridor.frames import GeoAnchor
from bridge.corridor.geometry import Arc, Line, Projection, Segment
from bridge.corridor.lanes import Corridor, Junction, Lane, Route
from bridge.corridor.slots import LoiterSlots, SlotPass
from units import course_to_heading_deg, heading_to_course_rad

__all__ = [
    "Arc",
    "Corridor",
    "CorridorDesign",
    "CorridorParams",
    "DesignError",
    "GeoAnchor",
    "Junction",
    "Lane",
    "Line",
    "LoiterSlots",
    "Projection",
    "Route",
    "Segment",
    "SlotPass",
    "course_to_heading_deg",
    "design_corridor",
    "heading_to_course_rad",
]
