"""Simulated fleets on the calibrated ArduPlane airframe (``airframe: arduplane``): the
scenario must plan what the airframe can fly, the simulator flies its parameters, the
campaign's draws say so, and its lanes are ones its course loop can turn (the loiter
circle held in its slot), and the campaign's draws that lost separation keep it. (Its
shipped scenario flies in ``tests/test_loops.py``; its whole campaign: README,
"airframe".)"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import yaml

from bridge.in_process import fly_in_process
from bridge.launch import sim_params
from bridge.scenario import (
    SLOT_HEADROOM_M_S,
    TURN_RATE_SHARE,
    ScenarioError,
    airframe_turn_rate_rad_s,
    load_scenario,
    parse_scenario,
)
from bridge.station import Station
from bridge.sweep.campaign import run_draw
from bridge.sweep.families import SweepSpecError, draw, load_sweep, parse_sweep
from sim.profiles import ARDUPLANE_PROFILE
from units import G_M_S2

ROOT = Path(__file__).resolve().parent.parent
FLEET = ROOT / "scenarios" / "arduplane_fleet.yaml"
SWEEP = ROOT / "scenarios" / "sweeps" / "arduplane.yaml"


def _with(**changes: object) -> str:
    doc = yaml.safe_load(FLEET.read_text())
    for key, value in changes.items():
        section, _, name = key.partition("__")
        if name:
            doc.setdefault(section, {})[name] = value
        elif value is None:
            doc.pop(section, None)
        else:
            doc[section] = value
    return yaml.safe_dump(doc, sort_keys=False)


@pytest.mark.parametrize(
    ("changes", "key", "words"),
    [
        ({"guidance": None}, "guidance.accel_m_s2", "3 m/s2 is faster than the arduplane"),
        (
            {"guidance__approach_accel_m_s2": 0.9},
            "guidance.approach_accel_m_s2",
            "at most 0.6",
        ),
        ({"corridor__speed_max_m_s": 34.5}, "corridor.speed_max_m_s", "top speed, 32.7 m/s"),
        ({"airframe": "cessna"}, "airframe", "expected one of sim, arduplane"),
    ],
)
def test_plans_the_airframe_cannot_fly_are_refused(
    changes: dict[str, object], key: str, words: str
) -> None:
    with pytest.raises(ScenarioError) as err:
        parse_scenario(_with(**changes), "fleet.yaml")
    assert err.value.path == key
    assert words in str(err.value) and "fleet.yaml" in str(err.value)


def test_the_simulator_is_given_the_airframe() -> None:
    plain = sim_params(load_scenario(ROOT / "scenarios" / "paper_case1.yaml"))
    assert plain["SIM_ACCEL_MAX"] == 3.0 and "SIM_LAT_RATIO" not in plain
    params = sim_params(load_scenario(FLEET))
    assert {k: params[k] for k in ARDUPLANE_PROFILE} == ARDUPLANE_PROFILE
    assert params["AIRSPEED_MAX"] == 32.0
    run = fly_in_process(load_scenario(FLEET))
    lim = run.simulator.fleet.limits
    assert set(lim.lat_ratio.tolist()) == {0.73}
    assert set(lim.accel_max_m_s2.tolist()) == {0.6}
    assert set(lim.throttle_speed_max_m_s.tolist()) == {32.7}
    # The reinsertion flies its plan: merged within the usual tolerance, separation held.
    events = [e for e in run.station.report.events if e.event == "merged"]
    decision = next(d for d in run.station.report.decisions if d.merge_t_s is not None)
    assert len(events) == 1 and abs(events[0].t_s - decision.merge_t_s) < 0.5


def test_a_family_names_a_known_airframe() -> None:
    with pytest.raises(SweepSpecError, match=r"families\[0\]\.airframe: expected one of"):
        parse_sweep(
            "name: x\nseed: 1\ndraws: 1\nfamilies:\n  - {name: a, airframe: glider}\n", "x.yaml"
        )


def test_the_campaigns_draws_plan_the_airframe() -> None:
    spec = load_sweep(SWEEP)
    for k in range(30):
        sc = parse_scenario(draw(spec, k).text, f"draw {k}")
        assert sc.airframe == "arduplane"
        assert sc.design.params.speed_max_m_s <= 32.0
        assert (sc.planner.accel_m_s2, sc.planner.approach_accel_m_s2) == (0.6, 0.48)
        p = sc.design.params
        w_max = TURN_RATE_SHARE * airframe_turn_rate_rad_s("arduplane")
        assert (p.slot_speed_m_s + SLOT_HEADROOM_M_S) / sc.design.loiter_radius_m <= w_max
        assert p.speed_max_m_s / p.transit_link_radius_m <= w_max


@pytest.mark.parametrize(
    ("corridor", "words"),
    [
        ({"slots": 4}, "its loiter circle needs 0.540 rad/s (R = 50.0 m at V_s + 2 = 27 m/s)"),
        ({"transit_link_radius_m": 60}, "its transit links need 0.533 rad/s (R = 60.0 m at V_max"),
    ],
)
def test_lanes_the_airframe_cannot_turn_are_refused(corridor: dict[str, float], words: str) -> None:
    doc = yaml.safe_load(FLEET.read_text())
    doc["corridor"].update(corridor)
    with pytest.raises(ScenarioError) as err:
        parse_scenario(yaml.safe_dump(doc, sort_keys=False), "fleet.yaml")
    assert err.value.path == "corridor"
    message = str(err.value)
    assert "fleet.yaml" in message and words in message, message
    assert "turns at most 0.573 rad/s" in message and "may need 0.8 (0.459 rad/s)" in message
    # The simulator's own airframe turns as fast as it is asked: the same lanes fly.
    doc["airframe"] = "sim"
    parse_scenario(yaml.safe_dump(doc, sort_keys=False), "fleet.yaml")


def test_the_bank_limit_allows_for_the_sideslip() -> None:
    """The bank the vehicles are given covers the lanes' lateral acceleration as the
    airframe flies it (0.73 of what its bank gives), not as a coordinated turn would."""
    sc = load_scenario(FLEET)
    p = sc.design.params
    need = max(
        p.speed_max_m_s**2 / p.transit_link_radius_m,
        (p.slot_speed_m_s + SLOT_HEADROOM_M_S) ** 2 / sc.design.loiter_radius_m,
    )
    flown = ARDUPLANE_PROFILE["SIM_LAT_RATIO"] * G_M_S2 * math.tan(math.radians(sc.bank_limit_deg))
    assert flown >= need
    assert sim_params(sc)["ROLL_LIMIT_DEG"] == sc.bank_limit_deg
    # Without the sideslip the same lanes would be given less bank than they need.
    coordinated = math.degrees(math.atan(need / G_M_S2))
    assert (
        ARDUPLANE_PROFILE["SIM_LAT_RATIO"]
        * G_M_S2
        * math.tan(math.radians(math.ceil(coordinated + 5.0)))
        < need
    )
    # The simulator's airframe is given what it was before (Case 1: 63 degrees).
    assert load_scenario(ROOT / "scenarios" / "paper_case1.yaml").bank_limit_deg == 63


def _loiter_pair(slot_speed_m_s: float, *, past_the_check: bool) -> tuple[float, float]:
    """Two UAVs in slots 0 and 2 of a 4-slot circle on the airframe, 60 s: the worst
    slot error and distance off the circle from 30 s on."""
    doc = yaml.safe_load(FLEET.read_text())
    doc["corridor"].update(slots=4, slot_speed_m_s=slot_speed_m_s)
    doc["vehicles"] = [
        {"id": 1, "lane": "main", "x_m": -458},
        {"id": 2, "lane": "loiter", "slot": 0},
        {"id": 3, "lane": "loiter", "slot": 2},
    ]
    doc.pop("requests", None)
    doc["duration_s"] = 60
    if past_the_check:  # a corridor the check refuses, flown anyway
        doc["airframe"] = "sim"
    sc = parse_scenario(yaml.safe_dump(doc, sort_keys=False), "pair.yaml")
    sc = dataclasses.replace(sc, airframe="arduplane")
    worst = [0.0, 0.0]

    def look(station: Station) -> None:
        t = station.t
        if t < 30.0:
            return
        for sid in (2, 3):
            est = station.fleet[sid]
            slot = station.guidance.plans[sid].slot
            assert slot is not None
            along = abs(sc.slots.along_track_error_m(slot, t, est.x_m, est.y_m))
            off = abs(math.hypot(est.x_m, est.y_m) - sc.design.loiter_radius_m)
            worst[0], worst[1] = max(worst[0], along), max(worst[1], off)

    fly_in_process(sc, on_step=look)
    return worst[0], worst[1]


def test_the_airframe_holds_its_slot_on_a_circle_it_can_turn() -> None:
    """At 0.77 of its fastest turn (V_s 20 m/s on R_L 50 m) the airframe holds its slot;
    at 0.94 (V_s 25 m/s, refused) it flies wide and behind its slot, at its top speed,
    which is the failure the check keeps out (campaign draw 159: 17 m at d_s 50)."""
    along, off = _loiter_pair(20.0, past_the_check=False)
    assert along < 3.0 and off < 2.0, (along, off)
    along, off = _loiter_pair(25.0, past_the_check=True)
    assert along > 10.0 and off > 4.0, (along, off)


@pytest.mark.parametrize(
    "index",
    [
        pytest.param(169, id="169-leaver-caught-up-on-its-link-merged-too-fast"),
        pytest.param(10, id="10-follower-of-a-room-led-leader-capped-at-the-floor"),
        pytest.param(115, id="115-follower-of-a-room-led-leader"),
        pytest.param(139, id="139-follower-of-a-room-led-leader"),
        pytest.param(15, id="15-room-maker-told-vm-plus-a-wound-up-trim"),
    ],
)
def test_campaign_draws_that_lost_separation_on_the_airframe_keep_it(index: int) -> None:
    """Draws of the airframe's campaign that lost separation (2026-12-19, before the
    plan keeping's correction was scaled to the airframe's rate and the room-led
    exemption was kept to the simulator's airframe): 7.6, 1.0, 1.1 and 1.0 m under d_s;
    and draw 15, 1.7 m under d_s before the speed trim stopped integrating a speed
    change's lag (2026-12-20). Flown as the campaign flies them; every leaver is
    reinserted too."""
    row = run_draw(load_sweep(SWEEP), index, paper=False)
    assert row["error"] == "" and not row["lost"], (row["margin_m"], row["pair"])
    assert row["never_merged"] == 0 and row["merged"] >= 1


def test_a_draw_whose_leader_slowed_with_its_follower_keeps_separation() -> None:
    """Draw 1 of the airframe's campaign with seed 1222: it started a pair 0.63 m over
    d_s closing at 0.79 m/s with the leader 0.6 m/s over V_m; both slowed to V_m at the
    airframe's rate and they came to 0.8 m under d_s. The draw now counts the leader's
    slowing (``tests/test_sweep.py``) and starts the follower slower."""
    text = SWEEP.read_text().replace("seed: 20261217", "seed: 1222")
    row = run_draw(parse_sweep(text, "arduplane-1222.yaml"), 1, paper=False)
    assert row["error"] == "" and not row["lost"], (row["margin_m"], row["pair"])
    assert row["never_merged"] == 0 and row["merged"] >= 1


def test_a_loiter_circle_the_simulators_own_airframe_cannot_turn_is_refused() -> None:
    """The simulator's own airframe has a course loop too (1 s: 1.571 rad/s at the arc
    law's largest lead): edge spec draw 161's 13.3 m circle at V_s 18.03 m/s needs 1.51
    rad/s at V_s + 2, over the 0.8 share its lanes may need, and is refused, as on the
    calibrated airframe (the campaign then draws another corridor)."""
    doc = {
        "name": "tight",
        "duration_s": 60,
        "corridor": {
            "origin": {"lat_deg": 9.41439, "lon_deg": -167.51131, "alt_m": 614.5},
            "main_lane_bearing_deg": 111.856,
            "slots": 3,
            "safety_distance_m": 19.924,
            "speed_min_m_s": 12.68,
            "speed_max_m_s": 20.44,
            "main_lane_speed_m_s": 17.36,
            "slot_speed_m_s": 18.03,
            "transit_link_radius_m": 99.698,
            "patch_length_m": 895.938,
        },
        "vehicles": [
            {"id": 1, "lane": "main", "x_m": -1300},
            {"id": 2, "lane": "loiter", "slot": 0},
        ],
    }
    assert abs(airframe_turn_rate_rad_s("sim") - math.pi / 2) < 1e-12
    with pytest.raises(ScenarioError) as err:
        parse_scenario(yaml.safe_dump(doc, sort_keys=False), "tight.yaml")
    message = str(err.value)
    assert "the sim airframe turns at most 1.571 rad/s" in message, message
    assert "its loiter circle needs 1.508 rad/s (R = 13.3 m at V_s + 2 = 20.03 m/s)" in message
    doc["corridor"]["slot_speed_m_s"] = 13.9  # 1.20 rad/s at V_s + 2: flown (test_fleet_step)
    parse_scenario(yaml.safe_dump(doc, sort_keys=False), "tight.yaml")
