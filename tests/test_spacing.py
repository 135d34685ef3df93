"""The spacing guard's pass (``bridge.guidance.spacing``), in Python on lists and
compiled on arrays, against the guard's loop as it was before (on dicts, its helpers
called), to the bit, on seeded random lanes."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from bridge.guidance.spacing import guard_pass, guard_pass_py

LATENCY_S, DECEL_SHARE, GAIN_1_S, SLACK_M_S = 0.2, 0.7, 0.5, 0.5


def _slowed(v: float, aim: float, decel: float, dt: float) -> tuple[float, float]:
    if aim >= v or dt <= 0.0:
        return v, 0.0
    t = min(dt, (v - aim) / decel)
    v2 = v - decel * t
    return v2, 0.5 * decel * t * t + (v - v2) * (dt - t)


def _sped_up(v: float, aim: float, accel: float, dt: float) -> tuple[float, float]:
    if aim <= v or dt <= 0.0:
        return v, 0.0
    t = min(dt, (aim - v) / accel)
    v2 = v + accel * t
    return v2, 0.5 * accel * t * t + (v2 - v) * (dt - t)


def _reference(lane: dict, t_s: float, floor: float, v_m: float, a_max: float, v_lo: float):
    """The guard's loop as it was in ``FleetGuidance._spacing_guard``, on dicts."""
    ahead, out, cmds = lane["ahead"], dict(lane["out"]), dict(lane["cmds"])
    guarded, held_to, gaps = set(), {}, {}
    for leader, sid in itertools.pairwise(ahead):
        if sid not in out:
            continue
        told = lane["told"].get(leader)
        aim = min(cmds[leader], told if told is not None else cmds[leader])
        age_l = max(t_s - lane["fix_t"][leader], 0.0)
        v_l, lost_m = _slowed(lane["v"][leader], aim, a_max, age_l)
        tau = LATENCY_S + max(t_s - lane["fix_t"][sid], 0.0)
        v_l_tau, lost_tau_m = _slowed(v_l, aim, a_max, tau)
        told_me = lane["told"].get(sid)
        v_me = lane["v"][sid]
        v_me_tau, gained_tau_m = _sped_up(v_me, told_me if told_me is not None else 0.0, a_max, tau)
        gap = lane["x"][leader] - lost_m - lane["x"][sid] + (v_l - v_me) * tau - lost_tau_m
        gap -= gained_tau_m
        v_end = min(v_l_tau, cmds[leader])
        if v_end > v_m:
            v_end = v_m
        v_end = min(v_end, held_to.get(leader, v_end))
        gap += (v_l_tau - v_end) ** 2 / (2.0 * a_max)
        decel = DECEL_SHARE * min(a_max, lane["accel"].get(sid, 1e9))
        if (
            leader in lane["room_led"]
            and leader not in guarded
            and not lane["lost"][leader]
            and out[sid] <= v_m
            and gap >= floor
        ):
            continue
        if gap >= floor:
            allowed = v_end + math.sqrt(2.0 * decel * (gap - floor))
        else:
            allowed = v_end - GAIN_1_S * (floor - gap)
        if out[sid] > allowed and v_me_tau > allowed - SLACK_M_S:
            out[sid] = cmds[sid] = max(allowed, v_lo)
            held_to[sid] = min(v_end, out[sid])
            guarded.add(sid)
            gaps[sid] = gap
    return out, guarded, gaps


def _lane(rng: np.random.Generator, n: int, d_s: float) -> dict:
    ids = [int(i) for i in rng.permutation(np.arange(1, 400))[:n]]
    spacing = rng.uniform(0.6, 1.6, n) * d_s
    x = {sid: float(v) for sid, v in zip(ids, 900.0 - np.cumsum(spacing), strict=True)}
    v = {sid: float(rng.uniform(15.0, 35.0)) for sid in ids}
    leavers = {sid for sid in ids if rng.random() < 0.1}
    cmds = {sid: float(rng.choice([25.0, rng.uniform(15.0, 36.0)])) for sid in ids}
    return {
        "ahead": ids,
        "x": x,
        "v": v,
        "fix_t": {
            sid: float(10.0 - rng.choice([0.0, 0.02, 0.1, rng.uniform(0, 1.5)])) for sid in ids
        },
        "lost": {sid: bool(rng.random() < 0.05) for sid in ids},
        "cmds": cmds,
        "out": {sid: cmds[sid] for sid in ids if sid not in leavers},
        "told": {sid: float(rng.uniform(15.0, 36.0)) for sid in ids if rng.random() < 0.8},
        "accel": {sid: float(rng.uniform(0.5, 4.0)) for sid in ids if rng.random() < 0.7},
        "room_led": {sid for sid in ids if rng.random() < 0.15},
    }


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_pass_gives_the_python_loops_caps_to_the_bit(seed: int) -> None:
    rng = np.random.default_rng(seed)
    hits = 0
    for _ in range(150):
        n = int(rng.integers(2, 40))
        d_s = float(rng.uniform(35.0, 70.0))
        lane = _lane(rng, n, d_s)
        t_s, floor, v_m, a_max, v_lo = 10.0, d_s + 0.25, 25.0, float(rng.uniform(1.0, 4.0)), 15.0
        want_out, want_guarded, want_gaps = _reference(lane, t_s, floor, v_m, a_max, v_lo)
        ahead = lane["ahead"]
        columns = (
            [lane["x"][s] for s in ahead],
            [lane["fix_t"][s] for s in ahead],
            [lane["v"][s] for s in ahead],
            [lane["lost"][s] for s in ahead],
            [lane["cmds"][s] for s in ahead],
            [lane["out"].get(s, math.nan) for s in ahead],
            [s in lane["out"] for s in ahead],
            [lane["told"].get(s, math.nan) for s in ahead],
            [lane["accel"].get(s, 1e9) for s in ahead],
            [s in lane["room_led"] for s in ahead],
        )
        scalars = (t_s, floor, v_m, a_max, LATENCY_S, DECEL_SHARE, GAIN_1_S, SLACK_M_S, v_lo, 2.0)
        # In Python, on lists:
        py_cols = [list(c) for c in columns]
        py_guarded, py_gaps = [False] * n, [0.0] * n
        guard_pass_py(*py_cols, *scalars, [math.nan] * n, py_guarded, py_gaps)
        # Compiled, on arrays:
        arrays = [np.array(c) for c in columns]
        guarded, gaps = np.zeros(n, dtype=np.bool_), np.zeros(n)
        guard_pass(*arrays, *scalars, np.full(n, math.nan), guarded, gaps)
        for out, flags, gap in ((py_cols[5], py_guarded, py_gaps), (arrays[5], guarded, gaps)):
            got_guarded = {s for s, g in zip(ahead, list(flags), strict=True) if g}
            assert got_guarded == want_guarded
            for k, s in enumerate(ahead):
                if s in lane["out"]:
                    assert np.float64(out[k]).tobytes() == np.float64(want_out[s]).tobytes()
                if s in want_guarded:
                    assert np.float64(gap[k]).tobytes() == np.float64(want_gaps[s]).tobytes()
        hits += len(want_guarded)
    assert hits > 100  # the draws do cap vehicles, on both sides of the floor
