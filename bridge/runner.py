"""``loiter-sitl run``: a whole scenario over real MAVLink on 127.0.0.1.

The top layer: it starts the simulator (its own process, ``python -m sim``) for the
scenario's vehicles, runs the ground-station service against it, then reads the
simulator's truth log for the separation check, and writes the timeline, the results
file and the plots. Every process it started is stopped on exit, Ctrl-C included.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from bridge.clock import cpu_process_s, wall_monotonic_s
from bridge.scenario import Scenario
from bridge.separation import MinSeparation, min_separation
from bridge.service import GroundStation, ServiceAbort
from sim.logs import TRUTH_DTYPE, read_truth

HELD_ALLOWANCE_M = 0.5
"""SPEC section 8: a truth minimum of at least d_s - 0.5 m counts as held."""
MERGE_TOLERANCE_S = 1.0


@dataclass
class RunOptions:
    lockstep: bool = True
    speedup: float | None = None
    json_path: Path | None = None
    plots_dir: Path | None = None
    tlog_path: Path | None = None
    truth_path: Path | None = None
    frame_s: float = 0.1
    quiet: bool = False


@dataclass
class RunResult:
    scenario: Scenario
    ok: bool
    results: dict[str, Any]
    truth: Any = None
    header: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    sim_cpu_s: float = 0.0
    gcs_cpu_s: float = 0.0


def _start_sim(sc: Scenario, work: Path, opts: RunOptions, truth: Path) -> subprocess.Popen[str]:
    fleet = work / "fleet.yaml"
    fleet.write_text(sc.fleet_yaml())
    p = sc.design.params
    args = [
        sys.executable,
        "-m",
        "sim",
        "--fleet",
        str(fleet),
        "--base-port",
        "0",
        "--duration",
        f"{sc.duration_s + opts.frame_s:g}",
        "--frame",
        f"{opts.frame_s:g}",
        "--truth",
        str(truth),
        "--param",
        f"AIRSPEED_MIN={p.speed_min_m_s:g}",
        "--param",
        f"AIRSPEED_MAX={p.speed_max_m_s:g}",
        "--param",
        f"AIRSPEED_CRUISE={p.main_lane_speed_m_s:g}",
        "--param",
        f"SIM_ACCEL_MAX={sc.planner.accel_m_s2:g}",
        "--param",
        f"ROLL_LIMIT_DEG={sc.bank_limit_deg:g}",
    ]
    if opts.lockstep:
        args.append("--lockstep")
    elif opts.speedup is not None:
        args += ["--speedup", f"{opts.speedup:g}"]
    if opts.tlog_path is not None:
        args += ["--tlog", str(opts.tlog_path)]
    return subprocess.Popen(
        args,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )


def _connections(proc: subprocess.Popen[str], count: int) -> dict[int, str]:
    conns: dict[int, str] = {}
    assert proc.stdout is not None
    while len(conns) < count:
        line = proc.stdout.readline()
        if not line:
            err = proc.stderr.read() if proc.stderr else ""
            raise RuntimeError(f"the simulator did not start: {err.strip()}")
        m = re.match(r"vehicle (\d+): (\S+)", line)
        if m:
            conns[int(m.group(1))] = m.group(2)
    return conns


def _stop(proc: subprocess.Popen[str]) -> tuple[int, float]:
    """Stop the simulator; its exit code and CPU seconds."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        _, status, usage = os.wait4(proc.pid, 0)
        code = os.waitstatus_to_exitcode(status)
        proc.returncode = code
        cpu = usage.ru_utime + usage.ru_stime
    except ChildProcessError:
        code, cpu = proc.wait(), 0.0
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()
    return code, cpu


def clock_note(sc: Scenario, opts: RunOptions) -> str | None:
    """Why the run cannot be in lockstep, when it cannot."""
    if sc.external and opts.lockstep:
        ids = ", ".join(str(v.id) for v in sc.external)
        return (
            f"vehicle(s) {ids} external: lockstep needs every vehicle simulated, so this run "
            f"is in real time (give --speedup X to run both faster)"
        )
    return None


def run_scenario(sc: Scenario, opts: RunOptions, log: TextIO | None = None) -> RunResult:
    log = log or sys.stderr
    if sc.external and opts.lockstep:
        opts = dataclasses.replace(opts, lockstep=False)
    wall0 = wall_monotonic_s()
    cpu0 = cpu_process_s()
    abort: str | None = None
    code, sim_cpu = 0, 0.0
    with tempfile.TemporaryDirectory(prefix="loiter-sitl-") as tmp:
        work = Path(tmp)
        truth_path = opts.truth_path or work / "run.truth"
        proc = _start_sim(sc, work, opts, truth_path) if sc.simulated else None
        gcs: GroundStation | None = None
        try:
            conns = _connections(proc, len(sc.simulated)) if proc is not None else {}
            conns.update({v.id: v.connection for v in sc.external if v.connection})
            gcs = GroundStation(
                sc,
                conns,
                frame_s=opts.frame_s,
                lockstep=opts.lockstep,
                speedup=opts.speedup or 1.0,
                log=open(os.devnull, "w") if opts.quiet else log,  # noqa: SIM115
            )
            try:
                gcs.run(sc.duration_s, alive=lambda: proc is None or proc.poll() is None)
            except ServiceAbort as exc:
                abort = str(exc)
                print(f"loiter-sitl run: {abort}", file=log)
        finally:
            if gcs is not None:
                gcs.close()
            if proc is not None:
                code, sim_cpu = _stop(proc)
        gcs_cpu = cpu_process_s() - cpu0
        if proc is not None:
            header, truth = read_truth(truth_path)
        else:
            header, truth = {"sysids": [], "tick_s": 0.0}, np.zeros(0, dtype=TRUTH_DTYPE)
    wall = wall_monotonic_s() - wall0
    assert gcs is not None
    results = _results(sc, gcs, header, truth)
    if abort is not None:
        results["problems"].insert(0, abort)
        results["ok"] = False
    results["run"] = {
        "clock": "lockstep"
        if opts.lockstep
        else (f"speedup {opts.speedup:g}" if opts.speedup else "realtime"),
        "wall_s": round(wall, 3),
        "simulator_exit_code": code,
    }
    res = RunResult(sc, bool(results["ok"]), results, truth, header, wall, sim_cpu, gcs_cpu)
    if opts.json_path is not None:
        opts.json_path.parent.mkdir(parents=True, exist_ok=True)
        stable = {k: v for k, v in results.items() if k != "run"}
        opts.json_path.write_text(json.dumps(stable, indent=2) + "\n")
    if opts.plots_dir is not None:
        from bridge.plots import write_plots

        write_plots(res, gcs, opts.plots_dir)
    return res


def truth_arrays(
    header: dict[str, Any], truth: Any
) -> tuple[np.ndarray, list[int], np.ndarray, np.ndarray]:
    ids: list[int] = list(header["sysids"])
    n = len(ids)
    if n == 0:
        empty = np.zeros((0, 0))
        return np.zeros(0), ids, empty, empty
    rows = truth[: (truth.size // n) * n].reshape(-1, n)
    return rows["t_s"][:, 0], ids, rows["east_m"].astype(float), rows["north_m"].astype(float)


def _results(
    sc: Scenario, gcs: GroundStation, header: dict[str, Any], truth: Any
) -> dict[str, Any]:
    d_s = sc.design.params.safety_distance_m
    t, ids, east, north = truth_arrays(header, truth)
    sep = min_separation(t, ids, east, north)
    problems: list[str] = []
    if sep is not None and sep.m < d_s - HELD_ALLOWANCE_M:
        problems.append(
            f"separation lost: {sep.m:.2f} m between {sep.pair[0]} and {sep.pair[1]} at "
            f"t = {sep.t_s:.2f} s (d_s = {d_s:g} m)"
        )
    merges = {e.vehicle: e for e in gcs.events if e.event == "merged"}
    for dec in gcs.decisions:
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
    est = gcs.min_estimate
    if sc.external and est is not None and est[0] < d_s - HELD_ALLOWANCE_M:
        problems.append(
            f"separation lost (estimate; external vehicles have no truth here): "
            f"{est[0]:.2f} m between {est[2][0]} and {est[2][1]} at t = {est[1]:.2f} s"
        )
    for tr in gcs.tracks.values():
        if tr.external and tr.phase.value == "join":
            problems.append(f"vehicle {tr.sysid} never settled on its lane")
    for e in gcs.events:
        if e.event == "link_lost":
            problems.append(f"vehicle {e.vehicle}: link lost at {e.t_s:.2f} s")
    pending = [
        r.vehicle for r in sc.requests if gcs.tracks[r.vehicle].phase.value in ("loiter", "join")
    ]
    return {
        "scenario": sc.name,
        "ok": not problems,
        "problems": problems,
        "corridor": sc.design.corridor_json(),
        "decisions": [d.to_json() for d in gcs.decisions],
        "events": [e.to_json() for e in sorted(gcs.events, key=lambda e: (e.t_s, e.vehicle))],
        "min_separation": None if sep is None else sep.to_json(),
        "min_separation_estimate": None
        if est is None
        else {"m": round(est[0], 3), "t_s": round(est[1], 3), "pair": list(est[2])},
        "buffer_used_m": None
        if sep is None
        else round(max(0.0, d_s + sc.planner.buffer_m - sep.m), 3),
        "still_loitering": pending,
        "refusals": [str(r) for r in gcs.refusals],
        "joins": [e.to_json() for e in gcs.events if e.event == "joined"],
        "commands_sent": sum(tr.commander.sent for tr in gcs.tracks.values()),
    }


def format_timeline(res: RunResult) -> str:
    r = res.results
    lines = [f"Scenario {r['scenario']}"]
    c = r["corridor"]
    lines.append(
        f"  corridor: R_L {c['loiter_radius_m']} m, d_L {c['loiter_separation_m']} m, "
        f"L {c['outgoing_path_m']} m, patch {c['patch_m'][0]}-{c['patch_m'][1]} m"
    )
    lines.append(f"  {'t (s)':>8}  {'vehicle':>7}  event")
    rows: list[tuple[float, int, str]] = []
    for d in r["decisions"]:
        text = f"decision {d['kind']}"
        if d["kind"] == "defer":
            text += f": {d['reason']}"
        else:
            text += f": t_out {d['t_out_s']:.2f} s, V_out {d['v_out_m_s']:.2f} m/s"
            if d["h"] is not None:
                text += f", h = {d['h']}"
            text += f", insert {d['insert_at_m']:.1f} m upstream of Q, {d['profile']} profile"
            if d["paper_kind"] != d["kind"]:
                text += f" (the paper: {d['paper_kind']})"
        rows.append((d["t_s"], d["vehicle"], text))
    for e in r["events"]:
        extra = ", ".join(f"{k} {v}" for k, v in e.items() if k not in ("t_s", "vehicle", "event"))
        rows.append(
            (
                e["t_s"],
                e["vehicle"],
                e["event"].replace("_", " ") + (f" ({extra})" if extra else ""),
            )
        )
    for t, v, text in sorted(rows, key=lambda x: (x[0], x[1])):
        lines.append(f"  {t:8.2f}  {v:>7}  {text}")
    sep = r["min_separation"]
    if sep is not None:
        lines.append(
            f"  min separation (truth): {sep['m']:.2f} m between {sep['pair'][0]} and "
            f"{sep['pair'][1]} at t = {sep['t_s']:.2f} s (d_s = "
            f"{res.scenario.design.params.safety_distance_m:g} m)"
        )
    for p in r["problems"]:
        lines.append(f"  PROBLEM: {p}")
    lines.append(f"  result: {'ok' if r['ok'] else 'NOT ok'}")
    return "\n".join(lines)


__all__ = ["MinSeparation", "RunOptions", "RunResult", "format_timeline", "run_scenario"]
