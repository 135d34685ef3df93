"""Seeded two-vehicle joins, in process, held to the simulator's truth: two vehicles on
the calibrated ArduPlane airframe start where they happen to be (random positions,
headings and speeds) and join the loiter at once among the SITL scenario's main-lane
traffic, as two ArduPlane SITLs after take-off do. Before the join guard gave way by
course as well as by speed, 12 of 60 such draws near the SITL take-off circles came
under d_s (3.6 m the closest) and 9 of 60 from anywhere round the loiter."""

from __future__ import annotations

import math
import random
from pathlib import Path
from typing import Any

import pytest
import yaml

from bridge.runner import run_in_process
from bridge.scenario import parse_scenario

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parent.parent


def _draw(seed: int, near_homes: bool) -> dict[str, Any]:
    """The SITL scenario (``scenarios/two_joining.yaml``'s corridor and traffic) with two
    joining vehicles: near the two SITL homes (corridor y 0 and 300, x 0-400) or
    anywhere in a box round the loiter circle, at least 60 m apart."""
    rng = random.Random(seed)
    doc = yaml.safe_load((ROOT / "scenarios" / "two_joining.yaml").read_text())
    doc["vehicles"] = [v for v in doc["vehicles"] if "start" not in v]
    while True:
        starts = []
        for north in (0.0, 300.0):
            if near_homes:
                x, y = rng.uniform(0.0, 400.0), north + rng.uniform(-80.0, 80.0)
            else:
                x, y = rng.uniform(-400.0, 400.0), rng.uniform(-400.0, 300.0)
            starts.append((x, y, rng.uniform(0.0, 360.0), rng.uniform(20.0, 26.0)))
        if math.hypot(starts[0][0] - starts[1][0], starts[0][1] - starts[1][1]) >= 60.0:
            break
    for sid, (x, y, heading, speed) in enumerate(starts, start=1):
        doc["vehicles"].append(
            {
                "id": sid,
                "lane": "loiter",
                "slot": "auto",
                "speed_m_s": round(speed, 2),
                "start": {"x_m": round(x, 1), "y_m": round(y, 1), "heading_deg": round(heading, 1)},
            }
        )
    doc["name"] = f"two-joining-{seed}"
    return doc


@pytest.mark.parametrize(
    ("seed", "near_homes"),
    [(s, True) for s in range(100, 106)] + [(s, False) for s in range(200, 206)],
)
def test_two_vehicles_joining_at_once_keep_their_distance(seed: int, near_homes: bool) -> None:
    doc = _draw(seed, near_homes)
    sc = parse_scenario(yaml.safe_dump(doc, sort_keys=False), doc["name"])
    r = run_in_process(sc)
    d_s = sc.design.params.safety_distance_m
    assert r["min_separation"]["m"] >= d_s, (r["min_separation"], doc["vehicles"][-2:])
    joined = {j["vehicle"] for j in r["joins"]}
    assert joined == {1, 2}, (r["problems"], doc["vehicles"][-2:])
