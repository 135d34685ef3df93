"""What the operator sees: the corridor, drawn once, and the fleet, every frame.

Plain values for JSON (corridor metres: x along the main lane, y towards it from the
loiter centre), built from the station between two guidance steps.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import numpy as np

from bridge.corridor.geometry import Line
from bridge.corridor.lanes import Lane
from bridge.guidance.fleet import Phase
from bridge.scenario import Scenario
from bridge.separation import MinSeparation, min_separation
from bridge.station import Station

MAIN_LANE_DRAWN_M = (-1500.0, 1500.0)
"""The stretch of the (unbounded) main lane the corridor drawing includes."""
ALERT_EVENTS = frozenset(
    {
        "command_refused",
        "link_lost",
        "link_recovered",
        "off_plan",
        "decision_window_missed",
        "mode_changed",
        "release_unacknowledged",
        "foreign_datagrams",
    }
)
"""Events shown as alerts (besides deferrals with a conflict and the hold)."""


def corridor_view(sc: Scenario) -> dict[str, Any]:
    """The corridor to scale: every lane as a polyline, the named points, the insertion
    patch on the main lane (upstream of Q), the slots and the safety distance."""
    c = sc.corridor
    lanes: dict[str, list[list[float]]] = {}
    for lane, seg in c.segments.items():
        if lane is Lane.MAIN:
            s = np.array(MAIN_LANE_DRAWN_M)
        else:
            s = np.linspace(0.0, seg.length_m, 2 if isinstance(seg, Line) else 120)
        pts = seg.points(s)
        lanes[lane.value] = [[round(float(x), 2), round(float(y), 2)] for x, y in pts]
    d = sc.design
    p = d.params
    qx = c.Q[0]
    return {
        "name": sc.name,
        "lanes": lanes,
        "points": {n: [round(v, 2) for v in getattr(c, n)] for n in ("D", "F", "Q", "E", "C", "I")},
        "main_lane_y_m": round(c.main_lane_y_m, 2),
        "patch_x_m": [round(qx - d.patch_max_m, 2), round(qx - d.patch_min_m, 2)],
        "loiter_radius_m": round(d.loiter_radius_m, 2),
        "slots": p.slots,
        "safety_distance_m": p.safety_distance_m,
        "speed_limits_m_s": [p.speed_min_m_s, p.speed_max_m_s],
        "vehicles": [{"id": v.id, "lane": v.lane, "external": v.external} for v in sc.vehicles],
    }


class FleetView:
    """The fleet's state for the page and the WebSocket: built after each step; keeps
    the last ``keep`` events, decisions and alerts (the audit log has them all)."""

    def __init__(self, station: Station, keep: int = 200) -> None:
        self.station = station
        self.events: deque[dict[str, Any]] = deque(maxlen=keep)
        self.alerts: deque[dict[str, Any]] = deque(maxlen=keep)
        self.seq = 0
        self.minimum: MinSeparation | None = None

    def record(self, type_: str, item: dict[str, Any]) -> dict[str, Any]:
        """An event, decision or command answer (``type``), numbered for the timeline."""
        self.seq += 1
        row = {**item, "seq": self.seq, "type": type_}
        self.events.append(row)
        deferred = type_ == "decision" and item.get("kind") == "defer"
        refused = type_ == "command" and not item.get("accepted", True)
        if item.get("event") in ALERT_EVENTS or deferred or refused:
            self.alerts.append(row)
        return row

    def state(self) -> dict[str, Any]:
        st = self.station
        g = st.guidance
        t = st.t
        ids: list[int] = []
        xs: list[float] = []
        ys: list[float] = []
        vehicles = []
        e_x = st.sc.corridor.E[0]
        for sid, plan in g.plans.items():
            link = st.links[sid]
            est = st.fleet.get(sid)
            row: dict[str, Any] = {
                "id": sid,
                "lane": plan.lane,
                "phase": plan.phase.value,
                "external": plan.external,
                "slot": plan.slot,
                "heard": est is not None,
                "lost": link.lost,
                "request_t_s": None if plan.request_t_s is None else round(plan.request_t_s, 2),
                "can_reinsert": plan.lane == "loiter"
                and plan.phase in (Phase.LOITER, Phase.JOIN)
                and not link.lost,
                "can_divert": plan.phase is Phase.MAIN
                and est is not None
                and not link.lost
                and est.at(t)[0] < e_x,
            }
            if plan.phase is Phase.JOIN and plan.request_after_s is not None:
                row["request_after_join_s"] = round(plan.request_after_s, 2)
            if est is not None:
                x, y = est.at(t)
                row.update(
                    x_m=round(x, 2),
                    y_m=round(y, 2),
                    course_deg=round(math.degrees(est.course_rad), 1),
                    speed_m_s=round(est.speed_m_s, 2),
                )
                if not link.lost:
                    ids.append(sid)
                    xs.append(x)
                    ys.append(y)
            inc = plan.incoming
            if plan.phase is Phase.INCOMING and inc is not None:
                row["plan"] = {
                    "kind": "divert",
                    "enter_loiter_t_s": round(inc.arrive_t_s, 2),
                    "insert_x_m": None,
                }
            d = plan.decision
            if plan.phase is Phase.OUTGOING and d is not None:
                row["plan"] = {
                    "kind": d.kind.value,
                    "merge_t_s": None if d.merge_t_s is None else round(d.merge_t_s, 2),
                    "insert_x_m": round(st.sc.corridor.Q[0] - d.insert_at_m, 1)
                    if d.insert_at_m is not None
                    else None,
                }
            vehicles.append(row)
        now: MinSeparation | None = None
        if len(ids) >= 2:
            now = min_separation(np.array([t]), ids, np.array([xs]), np.array([ys]))
            if now is not None and (self.minimum is None or now.m < self.minimum.m):
                self.minimum = now
        slots = g.slots
        return {
            "t_s": round(t, 2),
            "held": g.held,
            "vehicles": vehicles,
            "slots": [[round(v, 2) for v in slots.position(k, t)] for k in range(slots.count)],
            "separation_now": None if now is None else now.to_json(),
            "separation_min": None if self.minimum is None else self.minimum.to_json(),
            "safety_distance_m": st.sc.design.params.safety_distance_m,
            "last_seq": self.seq,
        }
