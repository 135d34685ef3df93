"""Scenario files: the shipped ones load; bad ones are refused with the key and line."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

from bridge.scenario import ScenarioError, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted((ROOT / "scenarios").glob("*.yaml"))

GOOD = """\
name: t
duration_s: 30
corridor:
  origin: {lat_deg: 21.25, lon_deg: 81.63, alt_m: 100}
  main_lane_bearing_deg: 90
  slots: 6
  safety_distance_m: 50
  speed_min_m_s: 15
  speed_max_m_s: 35
  main_lane_speed_m_s: 25
  slot_speed_m_s: 25
  transit_link_radius_m: 80
  patch_length_m: 420
  slot_phase_deg: 183.53
vehicles:
  - {id: 1, lane: main, x_m: -458}
  - {id: 7, lane: loiter, slot: 0}
requests:
  - {vehicle: 7, reinsert_after_s: 0}
"""


def test_shipped_scenarios_load() -> None:
    names = {p.stem for p in SHIPPED}
    assert {
        "paper_case1",
        "paper_case2",
        "front",
        "end",
        "defer",
        "outside_neighbour",
        "two_leaving",
    } <= names
    for path in SHIPPED:
        sc = load_scenario(path)
        assert sc.requests, path


def test_case1_layout() -> None:
    sc = load_scenario(ROOT / "scenarios" / "paper_case1.yaml")
    assert sc.design.loiter_radius_m == pytest.approx(100.0)
    v7 = next(v for v in sc.vehicles if v.id == 7)
    x, y, _course, speed = sc.initial_pose(v7)
    assert math.degrees(math.atan2(y, x)) % 360 == pytest.approx(183.53)
    assert sc.slots.next_pass_of_d(0, 0.0) == pytest.approx(12.32, abs=0.005)
    assert speed == 25.0
    fleet = sc.fleet_yaml()
    assert "sysid: 7" in fleet and "heading_deg" in fleet


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("duration_s: 30", "duration_s: -3", "t:2: duration_s: expected a number > 0, got -3"),
        ("duration_s: 30", "duration: 30", "t:2: duration: unknown key; expected one of"),
        ("  slots: 6", "  slots: six", "t:6: corridor.slots: expected an integer in 2..360"),
        (
            "  speed_min_m_s: 15",
            "  speed_min_m_s: 40",
            "t:8: corridor.speed_min_m_s: impossible corridor: speed_min_m_s (V_min = 40 m/s)",
        ),
        (
            "  patch_length_m: 420",
            "  patch_length_m: 100",
            "t:13: corridor.patch_length_m: impossible corridor: patch_length_m (dP) = 100 m gives",
        ),
        (
            "  slot_phase_deg: 183.53",
            "  slot_phase: 183.53",
            "t:14: corridor.slot_phase: unknown key; expected one of",
        ),
        (
            "{id: 7, lane: loiter, slot: 0}",
            "{id: 1, lane: loiter, slot: 0}",
            "t:17: vehicles[1].id: duplicate vehicle id 1 (also vehicles[0])",
        ),
        (
            "  - {id: 7, lane: loiter, slot: 0}",
            "  - {id: 7, lane: loiter, slot: 0}\n  - {id: 2, lane: main, x_m: -430}",
            "t:18: vehicles[2]: vehicle 2 starts 28.0 m from vehicle 1 (vehicles[0]), closer "
            "than safety_distance_m = 50 m",
        ),
        (
            "{id: 1, lane: main, x_m: -458}",
            "{id: 1, lane: road, x_m: -458}",
            "t:16: vehicles[0].lane: expected 'main' or 'loiter', got 'road'",
        ),
        (
            "{id: 7, lane: loiter, slot: 0}",
            "{id: 7, lane: loiter, slot: 6}",
            "t:17: vehicles[1].slot: expected an integer in 0..5, got 6",
        ),
        (
            "{id: 1, lane: main, x_m: -458}",
            "{id: 1, lane: main}",
            "t:16: vehicles[0]: missing key 'x_m'",
        ),
        (
            "{vehicle: 7, reinsert_after_s: 0}",
            "{vehicle: 1, reinsert_after_s: 0}",
            "t:19: requests[0].vehicle: vehicle 1 is on the main lane; only loiter vehicles",
        ),
        (
            "{vehicle: 7, reinsert_after_s: 0}",
            "{vehicle: 9, reinsert_after_s: 0}",
            "t:19: requests[0].vehicle: no vehicle 9 in 'vehicles'",
        ),
        (
            "{vehicle: 7, reinsert_after_s: 0}",
            "{vehicle: 7, reinsert_after_s: soon}",
            "t:19: requests[0].reinsert_after_s: expected a number, got 'soon'",
        ),
        (
            "  origin: {lat_deg: 21.25, lon_deg: 81.63, alt_m: 100}",
            "  origin: {lat_deg: 95, lon_deg: 81.63, alt_m: 100}",
            "t:4: corridor.origin: origin latitude must be in [-85, 85] degrees",
        ),
        (
            "{id: 1, lane: main, x_m: -458}",
            "{id: 1, lane: main, x_m: -458, speed_m_s: 50}",
            "t:16: vehicles[0].speed_m_s: expected a speed in [15, 35] m/s, got 50",
        ),
        ("name: t", "name: t\nname: u", "t:2: name: duplicate key"),
        (
            "{id: 1, lane: main, x_m: -458}",
            "{id: 1, lane: main, x_m: -458, start: {x_m: 0, y_m: -300}}",
            "t:16: vehicles[0].start: missing key 'heading_deg'",
        ),
        (
            "{id: 1, lane: main, x_m: -458}",
            "{id: 1, lane: main, x_m: -458, start: {x_m: 0, y_m: -300, heading_deg: north}}",
            "t:16: vehicles[0].start.heading_deg: expected a number, got 'north'",
        ),
    ],
)
def test_bad_scenarios_name_the_key_and_line(old: str, new: str, message: str) -> None:
    assert old in GOOD
    with pytest.raises(ScenarioError) as err:
        parse_scenario(GOOD.replace(old, new, 1), "t")
    assert message in str(err.value)


def test_a_simulated_vehicle_with_a_start_joins_from_there() -> None:
    start = "{id: 1, lane: main, x_m: -458, start: {x_m: 120, y_m: -300, heading_deg: 45}}"
    sc = parse_scenario(GOOD.replace("{id: 1, lane: main, x_m: -458}", start, 1), "t")
    v1 = next(v for v in sc.vehicles if v.id == 1)
    assert v1.joins and not v1.external and v1.x_m == -458
    x, y, course, speed = sc.initial_pose(v1)
    assert (x, y, speed) == (120.0, -300.0, sc.design.params.main_lane_speed_m_s)
    assert sc.anchor.course_to_heading_deg(course) == pytest.approx(45.0)
    external = GOOD.replace(
        "{id: 1, lane: main, x_m: -458}",
        "{id: 1, lane: main, x_m: -458, source: external, connection: 'udpin:0.0.0.0:14550', "
        "start: {x_m: 0, y_m: 0, heading_deg: 0}}",
        1,
    )
    with pytest.raises(ScenarioError, match="an external vehicle starts wherever it is"):
        parse_scenario(external, "t")


def test_not_yaml_and_not_a_mapping() -> None:
    with pytest.raises(ScenarioError, match=r"t:3: not valid YAML"):
        parse_scenario("name: [\n  x: y\n", "t")
    with pytest.raises(ScenarioError, match="expected a mapping"):
        parse_scenario("- 1\n- 2\n", "t")


def test_cli_exits_2_on_a_bad_scenario(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(GOOD.replace("  slots: 6", "  slotz: 6"))
    proc = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "run", str(bad)],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    assert proc.returncode == 2
    assert f"{bad}:6: corridor.slotz: unknown key" in proc.stderr
    missing = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "run", str(tmp_path / "nope.yaml")],
        capture_output=True,
        text=True,
        check=False,
        timeout=60,
    )
    assert missing.returncode == 2 and "cannot read" in missing.stderr
