"""The main lane's laws in one pass (``bridge.guidance.main_lane``, through
``FleetGuidance._main_batch``) against the methods they stand for, vehicle by vehicle
(``_follow_main``, ``_longitudinal_accel``, ``_lateral_ratio``), to the bit: on seeded
random lanes whose states reach every branch, compiled and in Python, and on whole
flights in process."""

from __future__ import annotations

import io
import json
import math
from typing import Any

import numpy as np
import pytest

import bridge.guidance.fleet as fleet_mod
from bridge.corridor.lanes import Lane
from bridge.guidance.fleet import Estimate, FleetGuidance, Phase, Setpoint
from bridge.guidance.main_lane import main_pass, main_pass_py
from bridge.runner import run_in_process
from bridge.scenario import Scenario, parse_scenario
from bridge.station import Station
from transport import SteppedClock

STATE = (
    "_cross_int",
    "_lat_ratio",
    "_accel",
    "_top_speed",
    "_faster_since",
    "_last_speed",
    "_last_setpoint",
)


class _Sink:
    def send(self, sysid: int, msg: Any) -> None:
        pass


def _fleet_yaml(n: int, airframe: str | None = None, speeds: list[float] | None = None) -> str:
    lines = [
        f"name: lane-{n}",
        "duration_s: 40",
        "corridor:",
        "  origin: {lat_deg: 21.25, lon_deg: 81.63, alt_m: 100}",
        "  main_lane_bearing_deg: 73",
        "  slots: 6",
        "  patch_length_m: 420",
    ]
    if airframe:  # within its top speed and its rates (scenarios/arduplane_fleet.yaml)
        lines[2:2] = [f"airframe: {airframe}"]
        lines += ["  speed_max_m_s: 32", "  transit_link_radius_m: 80"]
    lines.append("vehicles:")
    for k in range(n - 1):
        v = "" if speeds is None else f", speed_m_s: {speeds[k]:.2f}"
        lines.append(f"  - {{id: {k + 1}, lane: main, x_m: {400.0 - 57.3 * k:.1f}{v}}}")
    lines += [f"  - {{id: {n}, lane: loiter, slot: 0}}", "requests:"]
    lines.append(f"  - {{vehicle: {n}, reinsert_after_s: 1.3}}")
    if airframe:
        lines += ["guidance:", "  accel_m_s2: 0.6", "  approach_accel_m_s2: 0.48"]
    return "\n".join(lines) + "\n"


def _guidance(n: int) -> FleetGuidance:
    sc = parse_scenario(_fleet_yaml(n), "lane")
    return Station(sc, _Sink(), clock=SteppedClock(), log=io.StringIO()).guidance


def _random_state(g: FleetGuidance, rng: np.random.Generator, t_s: float) -> dict[int, Estimate]:
    """A frame's main-lane fleet and the guidance's state for it, drawn so that each
    branch of the laws is taken by some vehicles: no state yet, a fix already sampled,
    a fix too old, a speed well off its command (speeding up or at its top speed), a
    course error at the lateral limit and not, turn rates zero and not, estimates of
    the frame's time and older."""
    line = g._main_line[0]
    lane_y = g.corridor.main_lane_y_m
    fleet: dict[int, Estimate] = {}
    for sid in g.plans:
        g.plans[sid].phase = Phase.MAIN
        fix_t = t_s if rng.random() < 0.2 else t_s - rng.uniform(0.0, 0.3)
        w = 0.0 if rng.random() < 0.3 else rng.normal(0.0, 0.15)
        fleet[sid] = Estimate(
            fix_t,
            rng.uniform(-600.0, 600.0),
            lane_y + (rng.normal(0.0, 4.0) if rng.random() < 0.8 else rng.normal(0.0, 30.0)),
            rng.uniform(3.0, 40.0),
            rng.uniform(-math.pi, math.pi) if rng.random() < 0.3 else rng.normal(0.0, 0.2),
            turn_rate_rad_s=w,
        )
        est = fleet[sid]
        if rng.random() < 0.8:
            seg = line if rng.random() < 0.85 else g.corridor.segments[Lane.LOITER]
            cap = g.gains.cross_int_cap_m_s  # at its cap, near it (either side), or not
            held = rng.choice([cap, -cap, rng.normal(0.0, 20.0)]) + rng.normal(0.0, 0.3)
            g._cross_int[sid] = (seg, float(held))
        if rng.random() < 0.7:
            g._lat_ratio[sid] = rng.uniform(0.4, 1.2)
        if rng.random() < 0.7:
            g._accel[sid] = rng.uniform(0.2, 3.0)
        if rng.random() < 0.3:
            g._top_speed[sid] = rng.uniform(20.0, 40.0)
        if rng.random() < 0.7:  # told to go faster since (TOP_SPEED_HOLD_S either side)
            g._faster_since[sid] = est.t_s - rng.uniform(0.0, 10.0)
        else:
            g._faster_since.pop(sid, None)
        u = rng.random()
        if u < 0.2:
            g._last_speed[sid] = (est.t_s, est.speed_m_s)  # this fix already taken
        elif u < 0.85:
            age = rng.uniform(0.05, 0.45) if rng.random() < 0.8 else rng.uniform(0.5, 2.0)
            g._last_speed[sid] = (est.t_s - age, est.speed_m_s - rng.normal(0.0, 1.0) * age)
        if rng.random() < 0.85:
            g._last_setpoint[sid] = Setpoint(
                rng.uniform(-math.pi, math.pi) if rng.random() < 0.5 else rng.normal(0, 0.2),
                rng.uniform(0.0, 8.0),
                est.speed_m_s + (rng.normal(0.0, 4.0) if rng.random() < 0.5 else 0.0),
            )
    return fleet


def _by_methods(g: FleetGuidance, t_s: float, fleet: dict[int, Estimate], speeds: dict) -> dict:
    out = {}
    v_m = g.design.params.main_lane_speed_m_s
    for sid, raw in fleet.items():
        est = raw.advanced(t_s)
        course, lat = g._follow_main(sid, est.x_m, est.y_m, est.speed_m_s)
        g._longitudinal_accel(sid, raw)
        ratio = g._lateral_ratio(sid, est)
        if ratio < fleet_mod.LAT_RATIO_DEADBAND:
            lat = min(lat / ratio, g.gains.accel_max_m_s2)
        out[sid] = Setpoint(course, lat, speeds.get(sid, v_m), 0.0)
    return out


def _state(g: FleetGuidance) -> dict[str, Any]:
    return {name: dict(getattr(g, name)) for name in STATE}


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_the_pass_gives_the_methods_setpoints_and_state_to_the_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    g = _guidance(61)
    taken = {"sample": 0, "ratio": 0, "accel": 0, "top": 0, "since": 0}
    for frame in range(6):
        t_s = 10.0 + 0.1 * frame + rng.uniform(0.0, 0.01)
        fleet = _random_state(g, rng, t_s)
        speeds = {sid: float(rng.uniform(18.0, 30.0)) for sid in fleet if rng.random() < 0.9}
        before = _state(g)  # copies of the dicts (their values are not changed in place)
        want = _by_methods(g, t_s, fleet, speeds)
        want_state = _state(g)
        for name, value in before.items():
            setattr(g, name, dict(value))
        for sid in fleet:
            fleet[sid]._at_t_s = math.nan  # as a fresh estimate: nothing cached
        got = g._main_batch(t_s, fleet, speeds)
        assert got is not None
        assert list(got) == list(want)
        for sid, sp in want.items():
            assert (got[sid].course_rad, got[sid].lat_accel_m_s2) == (
                sp.course_rad,
                sp.lat_accel_m_s2,
            ), sid
            assert got[sid] == sp, sid
        assert _state(g) == want_state
        changed = [k for k in STATE if want_state[k] != before[k]]
        assert "_cross_int" in changed
        taken["sample"] += sum(
            want_state["_last_speed"].get(s) != before["_last_speed"].get(s) for s in fleet
        )
        for key, name in (
            ("ratio", "_lat_ratio"),
            ("accel", "_accel"),
            ("top", "_top_speed"),
            ("since", "_faster_since"),
        ):
            taken[key] += sum(want_state[name].get(s) != before[name].get(s) for s in fleet)
    assert all(n > 0 for n in taken.values()), taken  # every branch was taken


def test_the_compiled_pass_is_the_python_pass_to_the_bit() -> None:
    rng = np.random.default_rng(7)
    g = _guidance(20)
    n = 500
    t_s = 12.3
    est = np.column_stack(
        [
            t_s - rng.uniform(0.0, 0.3, n) * (rng.random(n) < 0.8),
            rng.uniform(3.0, 40.0, n),
            rng.uniform(-math.pi, math.pi, n),
            rng.normal(0.0, 0.2, n) * (rng.random(n) < 0.7),
        ]
    )
    pos = np.column_stack([rng.uniform(-600, 600, n), rng.normal(0.0, 12.0, n)])
    pos[:, 1] += g.corridor.main_lane_y_m
    prev = np.column_stack(
        [rng.uniform(-math.pi, math.pi, n), rng.uniform(0, 8, n), rng.uniform(3, 40, n)]
    )
    prev[rng.random(n) < 0.15] = math.nan
    last = np.column_stack([est[:, 0] - rng.uniform(0.0, 0.8, n), rng.uniform(3, 40, n)])
    last[rng.random(n) < 0.15] = math.nan
    same = rng.random(n) < 0.2
    last[same, 0] = est[same, 0]
    args_in = (
        rng.choice([-1.0, 1.0, 0.1], n) * g.gains.cross_int_cap_m_s + rng.normal(0.0, 0.3, n),
        rng.uniform(0.4, 1.2, n),
        rng.uniform(0.2, 3.0, n),
        np.where(rng.random(n) < 0.5, est[:, 0] - rng.uniform(0.0, 6.0, n), math.nan),
    )
    results = []
    for fn in (main_pass, main_pass_py):
        integral, ratio, accel, since = (a.copy() for a in args_in)
        course, lat, flags = np.empty(n), np.empty(n), np.empty(n, dtype=np.int64)
        fn(
            t_s, est, pos, prev, last, integral, ratio, accel, since, g._main_pass_line,
            g._main_pass_rates, course, lat, flags,
        )  # fmt: skip
        results.append([integral, ratio, accel, since, course, lat, flags])
    for a, b in zip(*results, strict=True):
        assert a.tobytes() == b.tobytes()
    assert {f & 30 for f in results[0][6].tolist()} >= {0, 2, 4, 8, 6, 16}


def _flight(sc: Scenario, at_least: int) -> str:
    saved = fleet_mod.MAIN_COMPILED_MIN
    fleet_mod.MAIN_COMPILED_MIN = at_least
    try:
        return json.dumps(run_in_process(sc), sort_keys=True, default=str)
    finally:
        fleet_mod.MAIN_COMPILED_MIN = saved


@pytest.mark.parametrize("airframe", [None, "arduplane"])
def test_a_flight_is_the_same_with_the_pass_and_with_the_methods(airframe: str | None) -> None:
    """A 24-vehicle lane at speeds off V_m (25 m/s) on a bearing off the axes, and a
    UAV leaving the loiter into it (room made, speeds changed, the guard at work),
    flown with the pass and without: the same results, to the bit."""
    rng = np.random.default_rng(11)
    speeds = [float(v) for v in 25.0 + rng.uniform(-2.5, 2.5, 23)]
    sc = parse_scenario(_fleet_yaml(24, airframe, speeds), "lane")
    with_pass, without = _flight(sc, 2), _flight(sc, 10**9)
    assert with_pass == without
    assert '"decisions": [{' in with_pass  # the leaver was decided for
