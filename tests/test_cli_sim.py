"""``loiter-sitl sim --scenario``: the scenario's vehicles, laid out by the corridor."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from bridge.scenario import load_scenario
from sim.logs import read_truth

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.slow


def test_sim_from_a_scenario_places_every_vehicle_on_its_lane(tmp_path: Path) -> None:
    truth = tmp_path / "t.truth"
    scenario = ROOT / "scenarios" / "paper_case1.yaml"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bridge.cli",
            "sim",
            "--scenario",
            str(scenario),
            "--base-port",
            "0",
            "--speedup",
            "20",
            "--duration",
            "1",
            "--truth",
            str(truth),
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("vehicle ") == 7
    sc = load_scenario(scenario)
    header, rec = read_truth(truth)
    assert header["sysids"] == [1, 2, 3, 4, 5, 6, 7]
    first = rec[: len(header["sysids"])]
    for row in first:
        x, y = sc.anchor.en_to_corridor(float(row["east_m"]), float(row["north_m"]))
        spec = next(v for v in sc.vehicles if v.id == row["sysid"])
        x0, y0, _, speed = sc.initial_pose(spec)
        assert math.hypot(x - x0, y - y0) < speed * 0.021 + 1e-6  # one tick of flight
    # The loiter UAV starts on its circle heading along it (the simulator knows no
    # corridor: without a ground station it holds that course).
    v7 = next(v for v in sc.vehicles if v.id == 7)
    course0 = sc.initial_pose(v7)[2]
    heading = sc.anchor.course_to_heading_deg(course0)
    got = (90.0 - math.degrees(float(rec[rec["sysid"] == 7]["course_rad"][0]))) % 360.0
    assert got == pytest.approx(heading, abs=1e-3)
