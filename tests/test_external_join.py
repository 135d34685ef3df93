"""Mixed fleets: an external vehicle (the simulator in its ArduPlane-compatible profile, in
its own process, as an ArduPlane SITL would be) joins its loiter slot from 500 m off the
corridor, over TCP and over UDP, and is then reinserted among simulated traffic."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from bridge.runner import RunOptions, RunResult, run_scenario
from bridge.scenario import Scenario, load_scenario
from tests.simproc import running_sim

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parent.parent
SPEEDUP = 6


def scenario_with(
    connection: str,
    tmp: Path,
    profile: str = "arduplane",
    lane: str = "loiter",
    slot: int | str | None = None,
    stay_s: float | None = None,
) -> Path:
    """``stay_s``: the request that long after the join (the scenario's 20 s else)."""
    doc = yaml.safe_load((ROOT / "scenarios" / "sitl_arduplane.yaml").read_text())
    doc["duration_s"] = 180
    if stay_s is not None:
        for r in doc["requests"]:
            r["reinsert_after_s"] = stay_s
        doc["duration_s"] = round(stay_s + 160)
    for v in doc["vehicles"]:
        if v.get("source") == "external":
            v["connection"] = connection
            v["profile"] = profile
            if slot is not None:
                v["slot"] = slot
            if lane == "main":  # join the main lane 250 m behind the last UAV, no request
                del v["slot"]
                v["lane"], v["x_m"] = "main", -3600.0
                doc["requests"] = []
    path = tmp / "mixed.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def external_fleet(
    tmp: Path, north_m: float = -600.0, heading_deg: float = 90.0, name: str = "external"
) -> Path:
    """One vehicle, by default 500 m below the loiter circle (corridor y = -600; the
    circle's bottom is at -100), flying east: the main-lane bearing is 90, so corridor
    x/y are east/north here."""
    fleet = tmp / f"{name}.yaml"
    fleet.write_text(
        yaml.safe_dump(
            {
                "origin": {"lat_deg": 21.25, "lon_deg": 81.63, "alt_m": 100},
                "vehicles": [
                    {
                        "sysid": 1,
                        "east_m": 0.0,
                        "north_m": north_m,
                        "speed_m_s": 25.0,
                        "heading_deg": heading_deg,
                    }
                ],
            }
        )
    )
    return fleet


FITTING = ("AIRSPEED_MIN=14", "AIRSPEED_MAX=36", "ROLL_LIMIT_DEG=65")
"""Parameters that fit the corridor (15..35 m/s, 80 m links at 35 m/s)."""


def external_sim_args(
    tmp: Path, *, tcp: bool, params: tuple[str, ...] = FITTING, fleet: Path | None = None
) -> list[str]:
    """The external vehicle (``fleet``, else ``external_fleet``): the simulator's
    ArduPlane profile in its own process."""
    args = [
        "--fleet",
        str(fleet or external_fleet(tmp)),
        "--profile",
        "arduplane",
        "--base-port",
        "0",
        "--speedup",
        str(SPEEDUP),
    ]
    if tcp:
        args.append("--tcp")
    for param in params:
        args += ["--param", param]
    return args


def fly_against(
    args: list[str],
    tmp: Path,
    profile: str = "arduplane",
    lane: str = "loiter",
    slot: int | str | None = None,
    stay_s: float | None = None,
) -> tuple[Scenario, RunResult]:
    """Start the external vehicle (``external_sim_args``) and fly the SITL scenario
    against it in real time at ``SPEEDUP``."""
    with running_sim(args, count=1) as ext:
        sc = load_scenario(scenario_with(ext.connections[1], tmp, profile, lane, slot, stay_s))
        res = run_scenario(sc, RunOptions(lockstep=False, speedup=SPEEDUP, quiet=True))
    return sc, res


@pytest.mark.parametrize("transport", ["tcp", "udp"])
def test_external_vehicle_joins_its_slot_and_is_reinserted(tmp_path: Path, transport: str) -> None:
    args = external_sim_args(tmp_path, tcp=transport == "tcp")
    # Over UDP the profile is left to detection from the HEARTBEAT.
    sc, res = fly_against(args, tmp_path, "arduplane" if transport == "tcp" else "auto")
    r = res.results
    assert r["ok"], r["problems"]
    (join,) = r["joins"]
    assert join["vehicle"] == 1 and join["lane"] == "loiter"
    # The scenario's slot: auto, chosen as it starts joining 500 m off the corridor.
    chosen = [e for e in r["events"] if e["event"] == "slot_chosen"]
    assert chosen and chosen[0]["vehicle"] == 1 and chosen[0]["near"] is False
    assert 10.0 < join["took_s"] < 60.0  # the ArduPlane bar
    assert abs(join["along_error_m"]) < 10.0 and abs(join["cross_track_m"]) < 10.0
    decisions = [d for d in r["decisions"] if d["vehicle"] == 1]
    assert decisions and decisions[-1]["kind"] != "defer"
    # The request clock started when the vehicle had settled in its slot.
    assert decisions[0]["t_s"] >= join["t_s"]
    _held_to_the_arduplane_bar(r, sc.design.params.safety_distance_m)
    assert r["min_separation"]["m"] >= sc.design.params.safety_distance_m  # the traffic


def _held_to_the_arduplane_bar(r: dict[str, Any], d_s: float) -> None:
    """Merged within 1 s of plan and 5 m of the lane; in its slot within 3 m across and
    5 m along; the separation estimate at least d_s; no refusals; released at the end."""
    assert r["ok"], r["problems"]
    (merged,) = [e for e in r["events"] if e["vehicle"] == 1 and e["event"] == "merged"]
    assert abs(merged["t_s"] - merged["planned_t_s"]) < 1.0 and abs(merged["cross_track_m"]) < 5.0
    track = r["loiter_tracking"]["1"]
    assert track["cross_track_max_m"] < 3.0 and track["slot_error_max_m"] < 5.0, track
    start, end = track["from_t_s"], track["from_t_s"] + track["seconds"]
    assert start - 0.1 <= track["cross_track_max_t_s"] <= end + 0.1, track
    assert start - 0.1 <= track["slot_error_max_t_s"] <= end + 0.1, track
    assert r["min_separation_estimate"]["m"] >= d_s
    assert not r["refusals"]
    assert not [e for e in r["events"] if e["event"] == "release_unacknowledged"]


def test_the_loiter_bar_holds_over_two_minutes_in_the_slot(tmp_path: Path) -> None:
    """The issue's loiter bar is for the steady state: held two minutes in its slot
    before its request, the calibrated profile (a sideslipping, bank-lagged airframe
    with ArduPlane's slow speed loop) stays within 3 m across and 5 m along."""
    args = external_sim_args(tmp_path, tcp=True)
    sc, res = fly_against(args, tmp_path, stay_s=120.0)
    r = res.results
    track = r["loiter_tracking"]["1"]
    assert track["seconds"] > 110.0, track
    _held_to_the_arduplane_bar(r, sc.design.params.safety_distance_m)


def test_a_fixed_slot_is_joined_as_given(tmp_path: Path) -> None:
    """``slot: 3`` instead of the scenario's auto: that slot, however far round the circle,
    and no other."""
    args = external_sim_args(tmp_path, tcp=True)
    sc, res = fly_against(args, tmp_path, slot=3)
    r = res.results
    assert not [e for e in r["events"] if e["event"] == "slot_chosen"]
    (join,) = r["joins"]
    assert join["took_s"] < 120.0, join
    assert sc.external[0].slot == 3
    _held_to_the_arduplane_bar(r, sc.design.params.safety_distance_m)


def test_external_vehicle_joins_the_main_lane_at_its_position(tmp_path: Path) -> None:
    args = external_sim_args(tmp_path, tcp=False)
    sc, res = fly_against(args, tmp_path, lane="main")
    r = res.results
    assert r["ok"], r["problems"]
    (join,) = r["joins"]
    assert join["lane"] == "main" and join["took_s"] > 10.0
    assert abs(join["along_error_m"]) < 10.0 and abs(join["cross_track_m"]) < 10.0
    assert r["min_separation_estimate"]["m"] >= sc.design.params.safety_distance_m - 0.5


def test_limits_that_do_not_fit_the_corridor_stop_the_run(tmp_path: Path) -> None:
    # ArduPlane's defaults
    args = external_sim_args(tmp_path, tcp=True, params=("AIRSPEED_MIN=10", "AIRSPEED_MAX=30"))
    _, res = fly_against(args, tmp_path)
    assert not res.ok
    assert (
        "vehicle 1: the corridor's speeds [15, 35] m/s do not fit its "
        "AIRSPEED_MIN..AIRSPEED_MAX = 10..30 m/s"
    ) in res.results["problems"][0]


def test_a_vehicle_circling_the_wrong_way_at_the_centre_joins_without_speed_flips(
    tmp_path: Path,
) -> None:
    """ArduPlane entering GUIDED circles clockwise where it is; here that is the loiter
    centre. The join turns it to the corridor's direction and into its slot (the slot
    error kept continuous, so the speed does not flip between the limits as it wraps),
    and it is reinserted."""
    fleet = external_fleet(tmp_path, north_m=0.0, heading_deg=0.0, name="centre")
    args = external_sim_args(tmp_path, tcp=True, fleet=fleet)
    sc, res = fly_against(args, tmp_path)
    r = res.results
    assert r["ok"], r["problems"]
    (join,) = r["joins"]
    # From the centre it crosses the circle to the holding ring and waits there for its
    # slot: 37-63 s on this profile (the ArduPlane bar of 60 s is met from 500 m off, and
    # by ArduPlane SITL from its take-off circle at the centre: tests/test_arduplane_sitl).
    assert join["took_s"] < 90.0
    assert abs(join["along_error_m"]) < 10.0 and abs(join["cross_track_m"]) < 10.0
    _held_to_the_arduplane_bar(r, sc.design.params.safety_distance_m)


def test_a_bank_limit_that_does_not_fit_the_corridor_stops_the_run(tmp_path: Path) -> None:
    params = ("AIRSPEED_MIN=14", "AIRSPEED_MAX=36", "ROLL_LIMIT_DEG=45")  # ArduPlane's default
    args = external_sim_args(tmp_path, tcp=True, params=params)
    _, res = fly_against(args, tmp_path)
    assert not res.ok
    assert (
        "vehicle 1: the corridor's lanes need 57.4 deg of bank (the 80 m transit links at "
        "35 m/s, the loiter circle at the slot speed + 2 m/s); its ROLL_LIMIT_DEG is 45; set "
        "ROLL_LIMIT_DEG >= 58 on the vehicle"
    ) in res.results["problems"][0]
