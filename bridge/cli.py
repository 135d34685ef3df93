"""The ``loiter-sitl`` command line.

Subcommands: ``design`` prints the derived corridor; ``sim`` starts the simulator (it
lives in the ``sim`` package, imported only when asked for); ``run`` flies a scenario;
``sweep`` flies a Monte Carlo campaign of them.
Exit codes: 0 success, 1 a run that failed its checks, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from bridge.corridor.design import CorridorDesign, CorridorParams, DesignError, design_corridor
from inputs import finite, positive, whole
from mavcodec.signing import SigningError, SigningKey
from transport import AddressError, parse_address
from transport.faults import FaultSpec, FaultSpecError, parse_faults

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2


def _add_design_args(p: argparse.ArgumentParser) -> None:
    d = CorridorParams()
    p.add_argument(
        "--slots", type=whole(1, 1000), default=d.slots, help="N, loiter slots (default 6)"
    )
    p.add_argument(
        "--safety-distance",
        type=finite(),
        default=d.safety_distance_m,
        metavar="M",
        help="d_s in metres (default 50)",
    )
    p.add_argument(
        "--speed-min",
        type=finite(),
        default=d.speed_min_m_s,
        metavar="M_S",
        help="V_min in m/s (default 15)",
    )
    p.add_argument(
        "--speed-max",
        type=finite(),
        default=d.speed_max_m_s,
        metavar="M_S",
        help="V_max in m/s (default 35)",
    )
    p.add_argument(
        "--main-lane-speed",
        type=finite(),
        default=d.main_lane_speed_m_s,
        metavar="M_S",
        help="V_m in m/s (default 25)",
    )
    p.add_argument(
        "--slot-speed",
        type=finite(),
        default=d.slot_speed_m_s,
        metavar="M_S",
        help="V_s in m/s (default 25)",
    )
    p.add_argument(
        "--transit-link-radius",
        type=finite(),
        default=d.transit_link_radius_m,
        metavar="M",
        help="R_T in metres (default 80)",
    )
    p.add_argument(
        "--patch-length",
        type=finite(),
        default=None,
        metavar="M",
        help=f"dP in metres (default {d.patch_length_m:g} unless --loiter-separation "
        "is given); d_L follows from Proposition 2",
    )
    p.add_argument(
        "--loiter-radius",
        type=finite(),
        default=None,
        metavar="M",
        help="explicit R_L instead of Proposition 1's",
    )
    p.add_argument(
        "--loiter-separation",
        type=finite(),
        default=None,
        metavar="M",
        help="explicit d_L instead of Proposition 2's (the patch then follows)",
    )
    p.add_argument("--json", action="store_true", help="print the corridor as JSON")


def _params(ns: argparse.Namespace) -> CorridorParams:
    return CorridorParams(
        slots=ns.slots,
        safety_distance_m=ns.safety_distance,
        speed_min_m_s=ns.speed_min,
        speed_max_m_s=ns.speed_max,
        main_lane_speed_m_s=ns.main_lane_speed,
        slot_speed_m_s=ns.slot_speed,
        transit_link_radius_m=ns.transit_link_radius,
        patch_length_m=(
            ns.patch_length
            if ns.patch_length is not None or ns.loiter_separation is not None
            else CorridorParams().patch_length_m
        ),
        loiter_radius_m=ns.loiter_radius,
        loiter_separation_m=ns.loiter_separation,
    )


def format_design(design: CorridorDesign) -> str:
    p = design.params
    r1 = design.prop1_loiter_radius_m
    lines = [
        "Corridor design",
        f"  slots N                  {p.slots}",
        f"  safety distance d_s      {p.safety_distance_m:g} m",
        f"  speed limits             [{p.speed_min_m_s:g}, {p.speed_max_m_s:g}] m/s",
        f"  main-lane speed V_m      {p.main_lane_speed_m_s:g} m/s",
        f"  slot speed V_s           {p.slot_speed_m_s:g} m/s",
        f"  transit-link radius R_T  {p.transit_link_radius_m:g} m",
        "Derived",
        f"  loiter radius R_L        {design.loiter_radius_m:.3f} m   (Proposition 1: {r1:.3f} m)",
        f"  loiter separation d_L    {design.loiter_separation_m:.3f} m"
        + (
            f"   (Proposition 2: {design.prop2_loiter_separation_m:.3f} m)"
            if design.prop2_loiter_separation_m is not None
            else ""
        ),
        f"  outgoing path L (D->Q)   {design.outgoing_path_m:.3f} m",
        f"  insertion patch          [{design.patch_min_m:.3f}, {design.patch_max_m:.3f}] m"
        f" upstream of Q (dP = {design.patch_length_m:.3f} m)",
        f"  slot spacing             {360.0 / p.slots:g} deg, chord {design.slot_chord_m:.3f} m",
        f"  loiter lap               {design.lap_time_s:.2f} s at V_s",
    ]
    lines += [f"Note: {n}" for n in design.notes]
    return "\n".join(lines)


def cmd_design(ns: argparse.Namespace) -> int:
    try:
        design = design_corridor(_params(ns))
    except DesignError as exc:
        print(f"loiter-sitl design: impossible corridor: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if ns.json:
        print(json.dumps(design.corridor_json(), indent=2))
    else:
        print(format_design(design))
    return EXIT_OK


def cmd_sim(ns: argparse.Namespace) -> int:
    # The simulator is its own package; the command line is the top layer, which may
    # start it. ``sim`` never imports ``bridge``: a scenario's vehicles (corridor terms)
    # are laid out here and handed over as a fleet file (east/north terms).
    import tempfile

    from sim.cli import main as sim_main

    rest = list(ns.rest)
    if "--scenario" not in rest:
        code: int = sim_main(rest)
        return code
    k = rest.index("--scenario")
    if k + 1 >= len(rest):
        print("loiter-sitl sim: --scenario needs a file", file=sys.stderr)
        return EXIT_BAD_INPUT
    from bridge.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(rest[k + 1])
    except ScenarioError as exc:
        print(f"loiter-sitl sim: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    del rest[k : k + 2]
    from bridge.launch import sim_args

    with tempfile.TemporaryDirectory(prefix="loiter-sitl-") as tmp:
        fleet = Path(tmp) / "fleet.yaml"
        fleet.write_text(scenario.fleet_yaml())
        args = sim_args(scenario, fleet)
        code = sim_main(args + rest)
    return code


def cmd_run(ns: argparse.Namespace) -> int:
    from bridge.runner import RunOptions, format_timeline, run_scenario
    from bridge.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(ns.scenario)
    except ScenarioError as exc:
        print(f"loiter-sitl run: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    from bridge.runner import Loop

    loop = Loop(ns.loop or "udp")
    if ns.signing_key is not None:
        try:
            SigningKey.from_file(ns.signing_key)
        except SigningError as exc:
            print(f"loiter-sitl run: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        if loop is Loop.IN_PROCESS:
            print(
                "loiter-sitl run: --signing-key signs MAVLink bytes; --in-process has none",
                file=sys.stderr,
            )
            return EXIT_BAD_INPUT
    if loop is Loop.IN_PROCESS and ns.faults is not None:
        print(
            "loiter-sitl run: --faults acts on MAVLink bytes; --in-process has none "
            "(use --loopback or the default UDP loop)",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    if loop is not Loop.UDP and (ns.realtime or ns.speedup is not None or ns.tlog or ns.out):
        print(
            f"loiter-sitl run: --{loop.value} runs in lockstep and has no MAVLink frames to "
            "log or forward; drop --speedup, --realtime, --tlog and --out",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    opts = RunOptions(
        loop=loop,
        lockstep=not (ns.realtime or ns.speedup is not None),
        speedup=ns.speedup,
        json_path=ns.json,
        plots_dir=ns.plots,
        tlog_path=ns.tlog,
        truth_path=ns.truth,
        single_port=ns.single_port,
        spin=not ns.no_spin,
        quiet=not ns.verbose,
        faults=ns.faults,
        signing_key=ns.signing_key,
        out=tuple(ns.out),
    )
    from bridge.runner import clock_note

    note = clock_note(scenario, opts)
    if note:
        print(f"clock: {note}")
    elif not opts.lockstep:
        print(f"clock: {'real time' if ns.realtime else f'speedup x{ns.speedup:g}'}")
    from bridge.runner import interrupt_name, terminate_on_sigterm, write_failure

    terminate_on_sigterm()
    try:
        result = run_scenario(scenario, opts)
    except KeyboardInterrupt as exc:
        reason = f"interrupted by {interrupt_name(exc)} before the flight started"
        print(f"loiter-sitl run: {reason}; the simulator was stopped", file=sys.stderr)
        write_failure(scenario, opts, reason, interrupted=interrupt_name(exc))
        return EXIT_FAILED
    except (RuntimeError, OSError, ValueError) as exc:
        print(f"loiter-sitl run: {exc}", file=sys.stderr)
        write_failure(scenario, opts, str(exc))
        return EXIT_FAILED
    print(format_timeline(result))
    if result.results.get("interrupted"):
        print(
            f"loiter-sitl run: interrupted by {result.results['interrupted']}; the simulator "
            "was stopped" + (f"; partial results in {ns.json}" if ns.json else ""),
            file=sys.stderr,
        )
    run = result.results["run"]
    print(
        f"  wall time {run['wall_s']:.2f} s for {scenario.duration_s:g} s of flight "
        f"({run['clock']}" + ("" if run["loop"] == "udp" else f", {run['loop']}") + ")"
    )
    faults = run.get("faults")
    if faults:
        counts = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in faults.items() if k != "spec")
        print(f"  faults {faults['spec']}: {counts}")
    if ns.json:
        print(f"  results: {ns.json}")
    if ns.plots:
        print(f"  plots: {ns.plots / 'trajectories.png'}, {ns.plots / 'analysis.png'}")
    return EXIT_OK if result.ok else EXIT_FAILED


def cmd_serve(ns: argparse.Namespace) -> int:
    """The operator service: until SIGINT or SIGTERM."""
    from bridge.scenario import ScenarioError, load_scenario
    from bridge.serve.service import Service, ServiceOptions, read_or_make_token

    try:
        scenario = load_scenario(ns.config, service=True)
    except ScenarioError as exc:
        print(f"loiter-sitl serve: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        token, made = read_or_make_token(ns.token_file)
    except (OSError, ValueError) as exc:
        print(f"loiter-sitl serve: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if made:
        print(f"wrote a new token to {ns.token_file} (mode 600)")
    import uvicorn

    from bridge.serve.app import create_app

    opts = ServiceOptions(speedup=ns.speedup, audit_path=ns.audit, out=tuple(ns.out))
    service = Service(scenario, opts, sys.stderr if ns.verbose else open(os.devnull, "w"))  # noqa: SIM115
    try:
        service.start()
    except (RuntimeError, OSError, ValueError) as exc:
        service.stop(f"failed to start: {exc}")
        print(f"loiter-sitl serve: {exc}", file=sys.stderr)
        return EXIT_FAILED
    from bridge.runner import interrupt_name, terminate_on_sigterm

    terminate_on_sigterm()
    server = uvicorn.Server(
        uvicorn.Config(create_app(service, token), host=ns.host, port=ns.port, log_level="warning")
    )
    service.on_stopped = lambda: setattr(server, "should_exit", True)
    # uvicorn in a thread of its own (it then leaves the signals alone): SIGINT and
    # SIGTERM reach this thread, which stops the HTTP side, then the service (releasing
    # the external vehicles, stopping the simulator, closing the audit log).
    http = threading.Thread(target=server.run, name="http", daemon=True)
    http.start()
    why = "stopped"
    try:
        while http.is_alive() and not server.started:
            http.join(0.05)
        if not server.started:
            service.stop("the HTTP server did not start")
            print(
                f"loiter-sitl serve: could not serve on {ns.host}:{ns.port} (in use, or not an "
                f"address of this machine?)",
                file=sys.stderr,
            )
            return EXIT_FAILED
        host = f"[{ns.host}]" if ":" in ns.host else ns.host
        print(
            f"serving {scenario.name} ({len(scenario.vehicles)} vehicles, speedup "
            f"x{ns.speedup:g}) on http://{host}:{ns.port}/#token={token}\n"
            f"  API docs http://{host}:{ns.port}/docs; audit log {ns.audit}; Ctrl-C stops",
            flush=True,
        )
        while http.is_alive():
            http.join(0.5)
    except KeyboardInterrupt as exc:
        why = interrupt_name(exc)
    finally:
        server.should_exit = True
        http.join(10.0)
        service.stop(why if service.stopped_reason is None else "failed")
    if service.stopped_reason is not None:
        print(f"loiter-sitl serve: {service.stopped_reason}", file=sys.stderr)
        return EXIT_FAILED
    print(f"stopped; the audit log is {ns.audit}")
    return EXIT_OK


def _faults(text: str) -> FaultSpec:
    try:
        return parse_faults(text)
    except FaultSpecError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 0 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port number 0..65535, got {value}")
    return value


def _int_at_least(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected a whole number >= {low}, got {value}")
    return value


def _whole_int(text: str) -> int:
    return _int_at_least(text, 0)


def _positive_int(text: str) -> int:
    return _int_at_least(text, 1)


def cmd_sweep(ns: argparse.Namespace) -> int:
    from bridge.runner import interrupt_name, terminate_on_sigterm
    from bridge.sweep.campaign import CampaignError, run_campaign, summarize
    from bridge.sweep.families import SweepSpecError, load_sweep

    terminate_on_sigterm()

    try:
        spec = load_sweep(ns.spec)
    except SweepSpecError as exc:
        print(f"loiter-sitl sweep: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if ns.scheduler is not None and not ns.scheduler.startswith(("tcp://", "tls://")):
        print(
            f"loiter-sitl sweep: --scheduler: expected tcp://HOST:PORT, got {ns.scheduler!r}",
            file=sys.stderr,
        )
        return EXIT_BAD_INPUT
    out = ns.out or Path("sweeps") / spec.name
    draws = ns.draws or spec.draws
    where = ns.scheduler or f"a local cluster of {ns.workers} worker process(es)"
    loop = "full MAVLink lockstep" if ns.mavlink else "in process"
    if not ns.mavlink and any(f.faults is not None for f in spec.families):
        loop += " (families with faults over loopback transports)"
    which = f"{draws} draws" if ns.first == 0 else f"draws {ns.first}-{draws - 1} of {draws}"
    print(f"sweep {spec.name}: {which} {loop} on {where}; results in {out}/")
    try:
        rows = run_campaign(
            spec,
            out,
            draws=draws,
            mavlink=ns.mavlink,
            paper=not ns.no_paper,
            paper_every=ns.paper_every,
            early=not ns.full_duration,
            resume=ns.resume,
            first=ns.first,
            scheduler=ns.scheduler,
            workers=ns.workers,
        )
    except CampaignError as exc:
        print(f"loiter-sitl sweep: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        print(
            f"loiter-sitl sweep: interrupted by {interrupt_name(exc)}; the draws done are "
            f"in {out}/ (--resume continues)",
            file=sys.stderr,
        )
        return EXIT_FAILED
    except OSError as exc:
        print(f"loiter-sitl sweep: {exc}", file=sys.stderr)
        return EXIT_FAILED
    s = summarize(rows)
    print(json.dumps(s, indent=2))
    print(f"  table: {out / 'results.parquet'}, plot: {out / 'summary.png'}")
    bad = s["lost"] + s["errors"] + (1 if s["refusals"] else 0)
    if bad:
        if any(r.get("faults") for r in rows):
            how = "the command in each file's header, through its faults"
        else:
            how = "loiter-sitl run FILE" + ("" if ns.mavlink else " --in-process")
        print(f"  failing draws: {out / 'failures'}/ (replay: {how})")
    return EXIT_OK if not bad else EXIT_FAILED


def cmd_sweep_report(ns: argparse.Namespace) -> int:
    from bridge.sweep.campaign import (
        ROWS_FILE,
        CampaignError,
        draw_ranges,
        failed,
        merge_slices,
        summarize,
        write_summary_plot,
        write_table,
    )

    paths = [d / ROWS_FILE if d.is_dir() else d for d in ns.dirs]
    try:
        header, rows = merge_slices(paths)
    except CampaignError as exc:
        print(f"loiter-sitl sweep-report: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    runs = ", ".join(
        f"{a}-{b}" if a != b else f"{a}" for a, b in draw_ranges([r["draw"] for r in rows])
    )
    print(
        f"campaign {header['campaign']} (seed {header['seed']}, {header['loop']}, code "
        f"{header['code_sha256']}): {len(rows)} draws from {len(paths)} file(s): {runs}"
    )
    s = summarize(rows)
    print(json.dumps(s, indent=2))
    if ns.out is not None and rows:
        ns.out.mkdir(parents=True, exist_ok=True)
        write_table(rows, ns.out / "results.parquet")
        write_summary_plot(rows, ns.out / "summary.png")
        print(f"  table: {ns.out / 'results.parquet'}, plot: {ns.out / 'summary.png'}")
    bad = [r["draw"] for r in rows if failed(r)]
    if bad:
        print(f"  failing draws: {', '.join(str(k) for k in bad)}")
    return EXIT_OK if not bad else EXIT_FAILED


def cmd_takeoff(ns: argparse.Namespace) -> int:
    from bridge.links import Link, LinkError
    from bridge.takeoff import Takeoff, TakeoffError

    try:
        key = SigningKey.from_file(ns.signing_key) if ns.signing_key is not None else None
        link = Link(ns.connection, signing=key)
    except (LinkError, ValueError) as exc:
        print(f"loiter-sitl takeoff: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        params = {}
        for item in ns.param:
            name, sep, value = item.partition("=")
            try:
                params[name] = finite()(value)
            except argparse.ArgumentTypeError:
                sep = ""
            if not sep or not name:
                print(
                    f"loiter-sitl takeoff: --param expects NAME=VALUE, got {item!r}",
                    file=sys.stderr,
                )
                return EXIT_BAD_INPUT
        Takeoff(link, timeout_s=ns.timeout).run(ns.alt, params)
    except TakeoffError as exc:
        print(f"loiter-sitl takeoff: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        return EXIT_FAILED
    finally:
        link.close()
    return EXIT_OK


def _udp_address(text: str) -> str:
    try:
        parse_address(text)
    except AddressError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


_OUT: dict[str, Any] = {
    "action": "append",
    "default": [],
    "type": _udp_address,
    "metavar": "udp:HOST:PORT",
    "help": "forward every vehicle's MAVLink frames there too (QGroundControl, MAVProxy); "
    "repeatable",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="loiter-sitl",
        description="Loiter-lane reinsertion guidance for fixed-wing UAV corridors over MAVLink.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    p_design = sub.add_parser("design", help="print the derived corridor for given parameters")
    _add_design_args(p_design)
    p_design.set_defaults(func=cmd_design)
    p_sim = sub.add_parser("sim", help="start simulated fixed-wing vehicles (MAVLink over UDP)")
    p_sim.set_defaults(func=cmd_sim)
    p_run = sub.add_parser(
        "run", help="fly a scenario over MAVLink: simulator + ground-station service"
    )
    p_run.add_argument("scenario", type=Path, help="scenario file (YAML)")
    clock = p_run.add_mutually_exclusive_group()
    clock.add_argument(
        "--lockstep", action="store_true", help="deterministic, as fast as possible (the default)"
    )
    clock.add_argument("--speedup", type=positive, metavar="X", help="X times real time")
    clock.add_argument("--realtime", action="store_true", help="real time")
    loop = p_run.add_mutually_exclusive_group()
    loop.add_argument(
        "--in-process",
        action="store_const",
        const="in-process",
        dest="loop",
        help="simulator and station in this process, no sockets and no MAVLink bytes "
        "(lockstep; the same decisions and events as over UDP, far faster)",
    )
    loop.add_argument(
        "--loopback",
        action="store_const",
        const="loopback",
        dest="loop",
        help="simulator in this process, MAVLink bytes over in-memory links (lockstep)",
    )
    p_run.add_argument("--json", type=Path, metavar="FILE", help="write the results file")
    p_run.add_argument("--plots", type=Path, metavar="DIR", help="write the plots there")
    p_run.add_argument("--tlog", type=Path, metavar="FILE", help="MAVLink log of the run")
    p_run.add_argument(
        "--single-port",
        action="store_true",
        help="every simulated vehicle on one UDP port: one MAVLink link for the fleet",
    )
    p_run.add_argument(
        "--no-spin",
        action="store_true",
        help="lockstep over UDP: the station and the simulator sleep at once while "
        "waiting for each other (default: each spins briefly first, adaptively)",
    )
    p_run.add_argument("--truth", type=Path, metavar="FILE", help="keep the truth log")
    p_run.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing of the simulated vehicles' links, both ways (a passphrase "
        "or 64 hex digits; mode 600); external vehicles take theirs from the scenario",
    )
    p_run.add_argument(
        "--faults",
        type=_faults,
        metavar="SPEC",
        help="a seeded fault layer on the station's links, e.g. "
        "loss=0.3,jitter_ms=200,blackout=5:20-25,seed=7 (README: Faults)",
    )
    p_run.add_argument("--out", **_OUT)
    p_run.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        help="print the service's log (discoveries, events, refusals)",
    )
    p_run.set_defaults(func=cmd_run)
    p_sw = sub.add_parser(
        "sweep", help="a seeded Monte Carlo campaign of closed-loop draws on dask.distributed"
    )
    p_sw.add_argument("spec", type=Path, help="sweep spec (YAML: families and draws)")
    p_sw.add_argument("--out", type=Path, metavar="DIR", help="default sweeps/NAME")
    p_sw.add_argument("--draws", type=_positive_int, metavar="N", help="override the spec's")
    p_sw.add_argument(
        "--mavlink",
        action="store_true",
        help="fly each draw over full MAVLink lockstep (a simulator process each)",
    )
    p_sw.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT", help="an existing dask scheduler to use"
    )
    p_sw.add_argument(
        "--workers",
        type=_positive_int,
        default=2,
        metavar="N",
        help="local cluster worker processes (default 2)",
    )
    p_sw.add_argument(
        "--no-paper", action="store_true", help="skip the paper-rule comparison flight"
    )
    p_sw.add_argument(
        "--paper-every",
        type=_positive_int,
        default=1,
        metavar="N",
        help="fly the paper-rule comparison on one draw in N (draws 0, N, 2N, ...; "
        "default every draw)",
    )
    p_sw.add_argument(
        "--resume",
        action="store_true",
        help="keep the draws already in DIR/rows.jsonl (the same campaign) and fly the rest",
    )
    p_sw.add_argument(
        "--full-duration",
        action="store_true",
        help="fly every in-process draw to its duration (default: stop once settled, "
        "and the paper rule's flight at its first loss)",
    )
    p_sw.add_argument(
        "--first",
        type=_whole_int,
        default=0,
        metavar="K",
        help="fly draws K to N-1 only: a slice of the campaign, flown on another machine "
        "or another day (sweep-report merges slices; default 0)",
    )
    p_sw.set_defaults(func=cmd_sweep)
    p_sr = sub.add_parser(
        "sweep-report",
        help="the summary of a campaign flown in slices: their rows merged and checked",
    )
    p_sr.add_argument(
        "dirs",
        type=Path,
        nargs="+",
        metavar="DIR",
        help="a sweep's output directory (or its rows.jsonl), one per slice",
    )
    p_sr.add_argument(
        "--out", type=Path, metavar="DIR", help="write the merged results.parquet and summary.png"
    )
    p_sr.set_defaults(func=cmd_sweep_report)
    p_sv = sub.add_parser(
        "serve",
        help="the ground station as an operator service: web view, HTTP API, until stopped",
    )
    p_sv.add_argument("config", type=Path, help="service configuration (YAML: corridor, vehicles)")
    p_sv.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p_sv.add_argument("--port", type=_port, default=8800, help="HTTP port (default 8800)")
    p_sv.add_argument(
        "--token-file",
        type=Path,
        default=Path("loiter-token"),
        metavar="FILE",
        help="the bearer token commands need (made, mode 600, if absent; default loiter-token)",
    )
    p_sv.add_argument(
        "--audit",
        type=Path,
        default=Path("loiter-audit.jsonl"),
        metavar="FILE",
        help="append-only audit log, JSON lines (default loiter-audit.jsonl)",
    )
    p_sv.add_argument(
        "--speedup", type=positive, default=1.0, metavar="X", help="X times real time (default 1)"
    )
    p_sv.add_argument("--out", **_OUT)
    p_sv.add_argument("-v", "--verbose", action="store_true", help="print the service's log")
    p_sv.set_defaults(func=cmd_serve)
    p_to = sub.add_parser(
        "takeoff", help="take an ArduPlane (SITL) vehicle from boot to GUIDED flight"
    )
    p_to.add_argument("connection", help="for example tcp:127.0.0.1:5760")
    p_to.add_argument(
        "--alt",
        type=positive,
        default=50.0,
        metavar="M",
        help="TKOFF_ALT, metres above home (default 50)",
    )
    p_to.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing key of the vehicle's link (a passphrase or 64 hex digits)",
    )
    p_to.add_argument("--timeout", type=positive, default=180.0, metavar="S")
    p_to.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set a parameter first (confirmed), e.g. AIRSPEED_MAX=36",
    )
    p_to.set_defaults(func=cmd_takeoff)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ["sim"]:
        return cmd_sim(argparse.Namespace(rest=args[1:]))
    ns = parser.parse_args(args)
    code: int = ns.func(ns)
    return code


if __name__ == "__main__":
    sys.exit(main())
