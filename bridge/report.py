"""The results of a run (SPEC section 9): built once from the station's report and the
simulator's truth, whichever way the run was flown."""

from __future__ import annotations

from typing import Any

import numpy as np

from bridge.guidance.fleet import Phase
from bridge.scenario import Scenario
from bridge.separation import MinSeparation, min_separation
from bridge.station import Report

HELD_ALLOWANCE_M = 0.5
"""SPEC section 8: a truth minimum of at least d_s - 0.5 m counts as held."""
MERGE_TOLERANCE_S = 1.0


def truth_arrays(
    header: dict[str, Any], truth: Any, until_s: float | None = None
) -> tuple[np.ndarray, list[int], np.ndarray, np.ndarray]:
    """(t_s, ids, east_m, north_m) as (T,) and (T, n) arrays, up to ``until_s``."""
    ids: list[int] = list(header["sysids"])
    n = len(ids)
    if n == 0:
        empty = np.zeros((0, 0))
        return np.zeros(0), ids, empty, empty
    rows = truth[: (truth.size // n) * n].reshape(-1, n)
    if until_s is not None:
        rows = rows[rows["t_s"][:, 0] <= until_s + 1e-9]
    return rows["t_s"][:, 0], ids, rows["east_m"].astype(float), rows["north_m"].astype(float)


def truth_separation(
    header: dict[str, Any], truth: Any, until_s: float | None = None
) -> MinSeparation | None:
    t, ids, east, north = truth_arrays(header, truth, until_s)
    return min_separation(t, ids, east, north)


def _sep_json(sep: MinSeparation | None) -> dict[str, object] | None:
    return None if sep is None else sep.to_json()


def failure_results(sc: Scenario, reason: str) -> dict[str, Any]:
    """The results file of a run that never flew (the simulator did not start, the run
    was stopped during startup): not ok, with the reason."""
    return {
        "scenario": sc.name,
        "ok": False,
        "problems": [reason],
        "corridor": sc.design.corridor_json(),
        "decisions": [],
        "events": [],
        "min_separation": None,
        "min_separation_estimate": None,
        "buffer_used_m": None,
        "still_loitering": [r.vehicle for r in sc.requests],
        "refusals": [],
        "joins": [],
        "loiter_tracking": {},
        "commands_sent": 0,
        "interrupted": None,
    }


def build_results(
    sc: Scenario,
    report: Report,
    phases: dict[int, Phase],
    commands_sent: int,
    sep: MinSeparation | None,
    loiter_tracking: dict[int, dict[str, float | None]] | None = None,
) -> dict[str, Any]:
    d_s = sc.design.params.safety_distance_m
    problems: list[str] = []
    if sep is not None and sep.m < d_s - HELD_ALLOWANCE_M:
        problems.append(
            f"separation lost: {sep.m:.2f} m between {sep.pair[0]} and {sep.pair[1]} at "
            f"t = {sep.t_s:.2f} s (d_s = {d_s:g} m)"
        )
    merges = {e.vehicle: e for e in report.events if e.event == "merged"}
    for dec in report.decisions:
        if dec.merge_t_s is None:
            continue
        ev = merges.get(dec.vehicle)
        if ev is None:
            if dec.merge_t_s <= sc.duration_s:
                problems.append(
                    f"vehicle {dec.vehicle} never merged (planned {dec.merge_t_s:.2f} s)"
                )
        elif abs(ev.t_s - dec.merge_t_s) > MERGE_TOLERANCE_S:
            problems.append(
                f"vehicle {dec.vehicle} merged at {ev.t_s:.2f} s, planned {dec.merge_t_s:.2f} s"
            )
    est = report.min_separation_estimate
    if sc.external and est is not None and est.m < d_s - HELD_ALLOWANCE_M:
        problems.append(
            f"separation lost (estimate; external vehicles have no truth here): "
            f"{est.m:.2f} m between {est.pair[0]} and {est.pair[1]} at t = {est.t_s:.2f} s"
        )
    for v in sc.external:
        if phases[v.id] is Phase.JOIN:
            problems.append(f"vehicle {v.id} never settled on its lane")
    lost: dict[int, float] = {}
    for e in sorted(report.events, key=lambda e: e.t_s):
        if e.event == "link_lost":
            lost[e.vehicle] = e.t_s
        elif e.event == "link_recovered":
            lost.pop(e.vehicle, None)
        elif e.event == "decision_window_missed":
            problems.append(
                f"vehicle {e.vehicle}: the pass of D at {e.detail['pass_t_s']:.2f} s had no "
                f"decision (two steps {e.detail['gap_s']:.2f} s apart)"
            )
    for sid, t in sorted(lost.items()):
        problems.append(f"vehicle {sid}: link lost at {t:.2f} s and not recovered")
    if report.markers_refused:
        problems.append(f"{report.markers_refused} forged or out-of-order frame marker(s) refused")
    pending = [r.vehicle for r in sc.requests if phases[r.vehicle] in (Phase.LOITER, Phase.JOIN)]
    decided = {d.vehicle for d in report.decisions}
    lap = sc.design.lap_time_s
    for r in sc.requests:
        due = r.reinsert_after_s + lap + 1.0 < sc.duration_s
        if due and r.vehicle in pending and r.vehicle not in decided:
            problems.append(
                f"vehicle {r.vehicle}: requested at {r.reinsert_after_s:g} s, no decision "
                f"(neither reinserted nor deferred with a reason) by the end"
            )
    return {
        "scenario": sc.name,
        "ok": not problems,
        "problems": problems,
        "corridor": sc.design.corridor_json(),
        "decisions": [d.to_json() for d in report.decisions],
        "events": [e.to_json() for e in sorted(report.events, key=lambda e: (e.t_s, e.vehicle))],
        "min_separation": _sep_json(sep),
        "min_separation_estimate": _sep_json(est),
        "buffer_used_m": None
        if sep is None
        else round(max(0.0, d_s + sc.planner.buffer_m - sep.m), 3),
        "still_loitering": pending,
        "refusals": [str(r) for r in report.refusals],
        "joins": [e.to_json() for e in report.events if e.event == "joined"],
        "loiter_tracking": {str(k): v for k, v in (loiter_tracking or {}).items()},
        "commands_sent": commands_sent,
    }
