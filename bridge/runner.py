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
import signal
import struct
import sys
import tempfile
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from bridge.clock import cpu_process_s, wall_monotonic_s
from bridge.guidance.planner import warm_up
from bridge.in_process import fly_in_process, sim_config
from bridge.launch import SIM_LOG, log_tail, read_connections, start_process, stop_process
from bridge.report import build_results, failure_results, truth_separation
from bridge.scenario import Scenario
from bridge.separation import MinSeparation
from bridge.station import MavlinkStation, Report, ServiceAbort, SettledWatch, Station
from mavcodec.signing import SigningKey
from sim.logs import TRUTH_DTYPE, read_truth
from sim.network import Port
from sim.server import Simulator
from transport import SteppedClock, Transport, loopback_pair, open_client, parse_address
from transport.faults import FaultSpec


class Loop(StrEnum):
    """How the station and the simulator are connected."""

    UDP = "udp"
    """The simulator as its own process (``python -m sim``), MAVLink over UDP."""
    LOOPBACK = "loopback"
    """The simulator in this process, MAVLink bytes over in-memory loopback links."""
    IN_PROCESS = "in-process"
    """The simulator in this process, no MAVLink bytes (``bridge.in_process``)."""


@dataclass
class RunOptions:
    lockstep: bool = True
    speedup: float | None = None
    loop: Loop = Loop.UDP
    json_path: Path | None = None
    plots_dir: Path | None = None
    tlog_path: Path | None = None
    single_port: bool = False
    """Every simulated vehicle on one UDP port (one link for the fleet)."""
    truth_path: Path | None = None
    frame_s: float = 0.1
    quiet: bool = False
    faults: FaultSpec | None = None
    """A seeded fault layer on the station's links (UDP and loopback loops)."""
    signing_key: Path | None = None
    """MAVLink 2 signing of the simulated vehicles' links (both ends)."""
    out: tuple[str, ...] = ()
    """Forward every vehicle's frames to these UDP addresses (``udp:HOST:PORT``)."""
    stop_when_settled_s: float | None = None
    """In process and over UDP, every vehicle simulated: end the flight once the
    guidance has been settled this long (``FleetGuidance.settled``), before the
    scenario's duration (campaigns)."""
    stop_under_m: float | None = None
    """In process: end the flight at the first tick with two vehicles closer than this."""
    spin: bool = True
    """Over UDP in lockstep: each side's wait for the other spins briefly before it
    sleeps (adaptive, ``transport.poller.Poller``); False: both sleep at once."""
    frame_datagrams: bool = True
    """Over UDP and loopback in lockstep, without ``faults``: each frame's telemetry
    leaves with its marker, in one datagram or a few (``SimConfig.frame_datagrams``);
    False, or with ``faults``: a tick's at each tick, as a free-running simulator
    sends it."""

    @property
    def holds_frames(self) -> bool:
        """Whether the simulator holds each frame's datagrams (``frame_datagrams``,
        and no fault layer to lose a whole frame's)."""
        return self.frame_datagrams and self.faults is None


@dataclass
class RunResult:
    scenario: Scenario
    ok: bool
    results: dict[str, Any]
    report: Report = field(default_factory=Report)
    truth: Any = None
    header: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    sim_cpu_s: float = 0.0
    gcs_cpu_s: float = 0.0
    flight_wall_s: float = 0.0
    """Wall time of the flight loop alone: first guidance step to last over UDP, the
    whole fly for the loops in this process (no subprocess start, no discovery)."""


def clock_note(sc: Scenario, opts: RunOptions) -> str | None:
    """Why the run cannot be in lockstep, when it cannot."""
    if sc.external and opts.lockstep:
        ids = ", ".join(str(v.id) for v in sc.external)
        return (
            f"vehicle(s) {ids} external: lockstep needs every vehicle simulated, so this run "
            f"is in real time (give --speedup X to run both faster)"
        )
    return None


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C's KeyboardInterrupt would be: a run stopped either
    way stops its simulator and writes its results, marked incomplete."""


def terminate_on_sigterm() -> None:
    """Handle SIGTERM as SIGINT in this process (the command line's top layer), and
    SIGINT as Ctrl-C even when started from a shell that ignores it for background
    jobs (Python keeps an inherited SIG_IGN otherwise)."""

    def handler(signum: int, frame: object) -> None:
        raise Terminated

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, signal.default_int_handler)


def interrupt_name(exc: BaseException) -> str:
    return "SIGTERM" if isinstance(exc, Terminated) else "SIGINT (Ctrl-C)"


@dataclass
class _Flown:
    station: Station
    sim_exit_code: int = 0
    sim_cpu_s: float = 0.0
    abort: str | None = None
    flight_wall_s: float = 0.0
    interrupted: str | None = None
    """The signal that stopped the flight early."""
    faults: dict[str, int] | None = None
    stopped: tuple[float, str] | None = None
    """(scenario time, why) of an early stop (``RunOptions.stop_when_settled_s``)."""


def _keys(sc: Scenario, opts: RunOptions) -> dict[int, SigningKey]:
    """Each vehicle's signing key: the run's for the simulated ones, its own for an
    external one that has one."""
    keys = {v.id: v.signing_key for v in sc.external if v.signing_key is not None}
    if opts.signing_key is not None:
        key = SigningKey.from_file(opts.signing_key)
        keys.update({v.id: key for v in sc.simulated})
    return keys


def _fly_udp(sc: Scenario, opts: RunOptions, truth_path: Path, work: Path, log: TextIO) -> _Flown:
    if not opts.lockstep:
        warm_up()  # before the vehicles start flying: compiled kernels, no stall later
    sim_log = work / SIM_LOG  # its diagnostics (a file: a pipe nobody reads fills up)
    proc = (
        start_process(
            sc,
            work,
            frame_s=opts.frame_s,
            lockstep=opts.lockstep,
            speedup=opts.speedup,
            truth=truth_path,
            tlog=opts.tlog_path,
            single_port=opts.single_port,
            signing_key=opts.signing_key,
            stderr_path=sim_log,
            spin=opts.spin,
            frame_datagrams=opts.holds_frames,
        )
        if sc.simulated
        else None
    )
    if opts.lockstep:
        warm_up()  # while the simulator starts: the first decision's kernels, before the flight
    gcs: MavlinkStation | None = None
    flown: _Flown | None = None
    try:
        conns = read_connections(proc, len(sc.simulated), sim_log) if proc is not None else {}
        conns.update({v.id: v.connection for v in sc.external if v.connection})
        transports = open_transports(conns)
        gcs = MavlinkStation(
            sc,
            transports,
            frame_s=opts.frame_s,
            lockstep=opts.lockstep,
            speedup=opts.speedup or 1.0,
            log=log,
            trim_telemetry=opts.tlog_path is None,
            warm=False,  # warmed up before the simulator started
            faults=opts.faults,
            signing=_keys(sc, opts),
            forward=open_forwards(opts.out),
            spin=opts.spin,
        )
        flown = _Flown(gcs.station)
        hold = opts.stop_when_settled_s
        watch = None if hold is None else SettledWatch(hold)
        station = gcs.station
        if watch is not None:

            def after_step() -> None:
                assert watch is not None
                watch.update(station)  # sets watch.stopped: ``alive`` ends the run

            gcs.on_step = after_step

        def alive() -> bool:
            settled = watch is not None and watch.stopped is not None
            return (proc is None or proc.poll() is None) and not settled

        try:
            gcs.run(sc.duration_s, alive=alive)
        except ServiceAbort as exc:
            flown.abort = str(exc)
        except KeyboardInterrupt as exc:
            flown.interrupted = interrupt_name(exc)
        flown.flight_wall_s = gcs.flight_wall_s
        if watch is not None:
            flown.stopped = watch.stopped
        running = proc is None or proc.poll() is None
        code = None if proc is None else proc.returncode
        if not running and flown.abort is None and flown.interrupted is None:
            end = sc.duration_s - opts.frame_s - 1e-6
            if gcs.station.t < end:
                tail = log_tail(sim_log)
                flown.abort = (
                    f"the simulator process exited (code {code}) at scenario time "
                    f"{gcs.station.t:.2f} s of {sc.duration_s:g} s: the run is incomplete"
                    + (f"; its log ends:\n{tail}" if tail else "")
                )
    finally:
        if gcs is not None:
            if flown is not None and opts.faults is not None:
                flown.faults = gcs.fault_counts()
            gcs.close()
        if proc is not None:
            code, cpu = stop_process(proc)
            if flown is not None:
                flown.sim_exit_code, flown.sim_cpu_s = code, cpu
    assert flown is not None
    return flown


def _fly_loopback(sc: Scenario, opts: RunOptions, truth_path: Path, log: TextIO) -> _Flown:
    """The station and the simulator in this process over loopback transports: every
    byte, the lockstep handshake included, as over UDP."""
    cfg = sim_config(
        sc,
        frame_s=opts.frame_s,
        truth=truth_path,
        frame_datagrams=opts.holds_frames,
    )
    keys = _keys(sc, opts)
    if keys:
        cfg = dataclasses.replace(cfg, signing_key=next(iter(keys.values())))
    ports: list[Port] = []
    transports: dict[int, Transport] = {}
    for i, v in enumerate(cfg.vehicles):
        station_end, sim_end = loopback_pair(f"loopback:{v.sysid}")
        ports.append(Port(sim_end, [i]))
        transports[v.sysid] = station_end
    clock = SteppedClock()
    warm_up()  # the first decision's kernels, before the flight
    sim = Simulator(cfg, ports, log=log, wall=clock)
    gcs = MavlinkStation(
        sc,
        transports,
        frame_s=opts.frame_s,
        clock=clock,
        log=log,
        trim_telemetry=True,
        faults=opts.faults,
        signing=keys,
    )
    flown = _Flown(gcs.station)
    end_ticks = sim.clock.ticks_for(sc.duration_s + opts.frame_s)
    try:
        with sim:
            sim.begin()
            while sim.clock.ticks < end_ticks:
                if gcs.station.t < sc.duration_s - 1e-9 or gcs.station.steps == 0:
                    sim.send_marker()
                    gcs.heartbeat()
                    gcs.poll(-1.0)
                    if gcs.station.marker is not None:
                        ts, gcs.station.marker = gcs.station.marker, None
                        gcs.step_frame(ts)
                sim.advance_frame()
            sim.flush()
    except ServiceAbort as exc:
        flown.abort = str(exc)
    except KeyboardInterrupt as exc:
        flown.interrupted = interrupt_name(exc)
    finally:
        if opts.faults is not None:
            flown.faults = gcs.fault_counts()
        gcs.close()
    return flown


def open_transports(
    conns: dict[int, str], reconnecting: frozenset[int] = frozenset()
) -> dict[int, Transport]:
    """Each vehicle's link by its connection string; vehicles that share a connection (a
    simulator on one port) share one link. A TCP link of a vehicle in ``reconnecting``
    waits for it to come up, and comes back when it restarts."""
    by_connection: dict[str, Transport] = {}
    transports: dict[int, Transport] = {}
    for sid, c in conns.items():
        if c not in by_connection:
            by_connection[c] = open_client(c, reconnect=sid in reconnecting)
        transports[sid] = by_connection[c]
    return transports


def open_forwards(addresses: tuple[str, ...]) -> list[Transport]:
    """A UDP link to each ``--out`` address (``udp:HOST:PORT`` or ``HOST:PORT``), to
    send the vehicles' frames on to (QGroundControl listens on 14550)."""
    out: list[Transport] = []
    for text in addresses:
        host, port = parse_address(text)
        out.append(open_client(f"udpout:{host}:{port}"))
    return out


def run_scenario(sc: Scenario, opts: RunOptions, log: TextIO | None = None) -> RunResult:
    log = log or sys.stderr
    if sc.external and opts.lockstep:
        opts = dataclasses.replace(opts, lockstep=False)
    if opts.signing_key is not None and opts.loop is Loop.IN_PROCESS:
        raise ValueError("--signing-key signs MAVLink bytes: the in-process loop has none")
    if opts.faults is not None and opts.loop is Loop.IN_PROCESS:
        raise ValueError("--faults needs MAVLink bytes to act on: use the UDP or loopback loop")
    if opts.out and opts.loop is not Loop.UDP:
        raise ValueError("--out forwards MAVLink frames: only the UDP loop has them")
    if sc.external and opts.loop is not Loop.UDP:
        ids = ", ".join(str(v.id) for v in sc.external)
        raise ValueError(f"vehicle(s) {ids} external: only the UDP loop can reach them")
    if opts.stop_under_m is not None and opts.loop is not Loop.IN_PROCESS:
        raise ValueError("stop_under_m is for the in-process loop only")
    if opts.stop_when_settled_s is not None and opts.loop is Loop.LOOPBACK:
        raise ValueError("stop_when_settled_s: the in-process and UDP loops only")
    if opts.stop_when_settled_s is not None and sc.external:
        raise ValueError("stop_when_settled_s: every vehicle simulated only")
    wall0 = wall_monotonic_s()
    cpu0 = cpu_process_s()
    svc_log: TextIO = open(os.devnull, "w") if opts.quiet else log  # noqa: SIM115
    with tempfile.TemporaryDirectory(prefix="loiter-sitl-") as tmp:
        work = Path(tmp)
        truth_path = opts.truth_path or work / "run.truth"
        closest: MinSeparation | None = None
        online = opts.loop is Loop.IN_PROCESS and opts.truth_path is None and not opts.plots_dir
        if opts.stop_under_m is not None and not online:
            raise ValueError("stop_under_m needs the online closest approach: no truth, no plots")
        if opts.loop is Loop.IN_PROCESS:
            # Without a truth log to keep or plot, the closest approach is kept online:
            # no file, and memory that does not grow with the run.
            run = fly_in_process(
                sc,
                frame_s=opts.frame_s,
                truth=None if online else truth_path,
                log=svc_log,
                stop_when_settled_s=opts.stop_when_settled_s,
                stop_under_m=opts.stop_under_m,
            )
            flown = _Flown(run.station, flight_wall_s=wall_monotonic_s() - wall0)
            flown.interrupted = run.interrupted
            flown.stopped = run.stopped
            if online and run.simulator.closest is not None:
                m, t, a, b = run.simulator.closest
                closest = MinSeparation(m, t, (a, b))
        elif opts.loop is Loop.LOOPBACK:
            flown = _fly_loopback(sc, opts, truth_path, svc_log)
            flown.flight_wall_s = wall_monotonic_s() - wall0
        else:
            flown = _fly_udp(sc, opts, truth_path, work, svc_log)
        if flown.interrupted is not None:
            flown.abort = (
                f"interrupted by {flown.interrupted} at scenario time {flown.station.t:.2f} s "
                f"of {sc.duration_s:g} s: the run is incomplete"
            )
        if flown.abort is not None:
            print(f"loiter-sitl run: {flown.abort}", file=log)
        gcs_cpu = cpu_process_s() - cpu0
        if online:
            header, truth = {"sysids": [], "tick_s": 0.0}, np.zeros(0, dtype=TRUTH_DTYPE)
        elif sc.simulated:
            try:
                header, truth = read_truth(truth_path)
            except (OSError, ValueError, KeyError, struct.error) as exc:
                flown.abort = flown.abort or f"no truth log from the simulator ({exc})"
                header, truth = {"sysids": [], "tick_s": 0.0}, np.zeros(0, dtype=TRUTH_DTYPE)
        else:
            header, truth = {"sysids": [], "tick_s": 0.0}, np.zeros(0, dtype=TRUTH_DTYPE)
    wall = wall_monotonic_s() - wall0
    station = flown.station
    results = build_results(
        sc,
        station.report,
        station.phases,
        station.commands_sent(),
        closest if online else truth_separation(header, truth, sc.duration_s),
        station.loiter_tracking(),
    )
    if flown.abort is not None:
        results["problems"].insert(0, flown.abort)
        results["ok"] = False
    results["interrupted"] = flown.interrupted
    results["run"] = {
        "clock": "lockstep"
        if opts.lockstep
        else (f"speedup {opts.speedup:g}" if opts.speedup else "realtime"),
        "loop": opts.loop.value,
        "wall_s": round(wall, 3),
        "simulator_exit_code": flown.sim_exit_code,
    }
    if flown.stopped is not None:
        t_s, why = flown.stopped
        results["run"]["stopped"] = {"t_s": round(t_s, 2), "why": why}
    if opts.faults is not None:
        results["run"]["faults"] = {"spec": str(opts.faults), **(flown.faults or {})}
    res = RunResult(
        sc,
        bool(results["ok"]),
        results,
        station.report,
        truth,
        header,
        wall,
        flown.sim_cpu_s,
        gcs_cpu,
        flown.flight_wall_s,
    )
    if opts.json_path is not None:
        opts.json_path.parent.mkdir(parents=True, exist_ok=True)
        stable = {k: v for k, v in results.items() if k != "run"}
        opts.json_path.write_text(json.dumps(stable, indent=2) + "\n")
    if opts.plots_dir is not None:
        from bridge.plots import write_plots

        write_plots(res, opts.plots_dir)
    return res


def write_failure(
    sc: Scenario, opts: RunOptions, reason: str, interrupted: str | None = None
) -> None:
    """The results file of a run that never flew, when one was asked for."""
    if opts.json_path is None:
        return
    results = failure_results(sc, reason)
    results["interrupted"] = interrupted
    opts.json_path.parent.mkdir(parents=True, exist_ok=True)
    opts.json_path.write_text(json.dumps(results, indent=2) + "\n")


def run_in_process(sc: Scenario) -> dict[str, Any]:
    """A scenario in process (no sockets, no subprocess): its results dictionary, as the
    results file holds it (without the run's wall time)."""
    res = run_scenario(sc, RunOptions(loop=Loop.IN_PROCESS, quiet=True))
    return {k: v for k, v in res.results.items() if k != "run"}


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
    external = {v.id for v in res.scenario.external}
    for sid, tr in r.get("loiter_tracking", {}).items():
        if int(sid) in external:
            lines.append(
                f"  vehicle {sid} in its slot ({tr['seconds']:g} s): cross-track "
                f"{tr['cross_track_rms_m']:.2f} m RMS, {tr['cross_track_max_m']:.2f} m max; "
                f"slot error {tr['slot_error_rms_m']:.2f} m RMS, {tr['slot_error_max_m']:.2f} m max"
            )
    for p in r["problems"]:
        lines.append(f"  PROBLEM: {p}")
    lines.append(f"  result: {'ok' if r['ok'] else 'NOT ok'}")
    return "\n".join(lines)


__all__ = [
    "Loop",
    "RunOptions",
    "RunResult",
    "Terminated",
    "format_timeline",
    "interrupt_name",
    "run_in_process",
    "run_scenario",
    "terminate_on_sigterm",
    "write_failure",
]
