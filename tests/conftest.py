from __future__ import annotations

import pytest

from bridge.corridor import Corridor, CorridorParams, design_corridor
from bridge.guidance.prediction import Traffic

CASE1_UPSTREAM_M = (330.0, 383.0, 436.0, 489.0, 542.0, 713.0)
CASE2_UPSTREAM_M = (340.0, 420.0, 500.0, 580.0, 675.0, 730.0)
T_DECISION_S = 12.32
OUTGOING_ID = 99


@pytest.fixture(scope="session")
def corridor() -> Corridor:
    return Corridor(design_corridor(CorridorParams()))


def main_lane_traffic(upstream_m: tuple[float, ...], t_s: float = T_DECISION_S) -> Traffic:
    n = len(upstream_m)
    return Traffic(
        t_s=t_s,
        main_ids=tuple(range(1, n + 1)),
        main_upstream_m=upstream_m,
        main_speed_m_s=(25.0,) * n,
        outgoing_id=OUTGOING_ID,
        outgoing_speed_m_s=25.0,
    )
