"""Simulated fleets on the calibrated ArduPlane airframe (``airframe: arduplane``): the
scenario must plan what the airframe can fly, the simulator flies its parameters, the
campaign's draws say so. (Its shipped scenario flies in ``tests/test_loops.py``. The
campaign on it is not yet safe in every draw: README, "airframe".)"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from bridge.in_process import fly_in_process
from bridge.launch import sim_params
from bridge.scenario import ScenarioError, load_scenario, parse_scenario
from bridge.sweep.families import SweepSpecError, draw, load_sweep, parse_sweep
from sim.profiles import ARDUPLANE_PROFILE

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
