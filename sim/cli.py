"""``loiter-sitl sim`` (also ``python -m sim``): start N simulated fixed-wing vehicles.

Vehicles come from a fleet file (YAML: an ``origin`` and a ``vehicles`` list in local
east/north metres) or from flags (``--count`` vehicles in a row). Exit codes: 0 after a
clean stop (duration reached or Ctrl-C), 1 on a lockstep timeout, 2 on bad input.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

from inputs import InputFileError, finite, load, port, positive, read_text, sysid, whole
from mavcodec.signing import SigningError, SigningKey
from sim.autopilot import PARAMS, VehicleInit
from sim.clock import ClockMode
from sim.geo import Origin
from sim.network import open_ports, parse_address
from sim.profiles import ARDUPLANE_PROFILE
from sim.server import LockstepTimeout, SimConfig, Simulator


class FleetFileError(ValueError):
    pass


VEHICLE_KEYS = {"sysid", "east_m", "north_m", "up_m", "speed_m_s", "heading_deg"}


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise FleetFileError(f"{where}: expected a number, got {value!r}")
    return float(value)


def load_fleet(path: Path) -> tuple[Origin, list[VehicleInit]]:
    """Read a fleet file; every error names the file and the key."""
    try:
        doc = load(read_text(path), str(path))
    except InputFileError as exc:
        raise FleetFileError(str(exc)) from None
    if not isinstance(doc, dict):
        raise FleetFileError(f"{path}: expected a mapping with 'origin' and 'vehicles'")
    unknown = set(doc) - {"origin", "vehicles"}
    if unknown:
        raise FleetFileError(f"{path}: unknown key(s) {sorted(unknown)}")
    o = doc.get("origin")
    if not isinstance(o, dict) or set(o) != {"lat_deg", "lon_deg", "alt_m"}:
        raise FleetFileError(f"{path}: origin: expected {{lat_deg, lon_deg, alt_m}}, got {o!r}")
    try:
        origin = Origin(
            _number(f"{path}: origin.lat_deg", o["lat_deg"]),
            _number(f"{path}: origin.lon_deg", o["lon_deg"]),
            _number(f"{path}: origin.alt_m", o["alt_m"]),
        )
    except ValueError as exc:
        raise FleetFileError(f"{path}: origin: {exc}") from exc
    vs = doc.get("vehicles")
    if not isinstance(vs, list) or not vs:
        raise FleetFileError(f"{path}: vehicles: expected a non-empty list")
    out: list[VehicleInit] = []
    for k, v in enumerate(vs):
        where = f"{path}: vehicles[{k}]"
        if not isinstance(v, dict):
            raise FleetFileError(f"{where}: expected a mapping, got {v!r}")
        bad = set(v) - VEHICLE_KEYS
        if bad:
            raise FleetFileError(
                f"{where}: unknown key(s) {sorted(bad)}; known: {sorted(VEHICLE_KEYS)}"
            )
        sid = v.get("sysid")
        if not isinstance(sid, int) or isinstance(sid, bool) or not 1 <= sid <= 254:
            raise FleetFileError(f"{where}.sysid: expected an integer in 1..254")
        out.append(
            VehicleInit(
                sysid=sid,
                east_m=_number(f"{where}.east_m", v.get("east_m", 0.0)),
                north_m=_number(f"{where}.north_m", v.get("north_m", 0.0)),
                up_m=_number(f"{where}.up_m", v.get("up_m", 0.0)),
                speed_m_s=_number(f"{where}.speed_m_s", v.get("speed_m_s", 25.0)),
                heading_deg=_number(f"{where}.heading_deg", v.get("heading_deg", 0.0)) % 360.0,
            )
        )
    return origin, out


def _row(
    count: int, sysid0: int, spacing: float, speed: float, heading: float
) -> list[VehicleInit]:
    """``count`` vehicles in a row behind each other along ``heading``; past 254 the
    system ids start again at 1 (each vehicle has its own port)."""
    h = math.radians(heading)
    return [
        VehicleInit(
            sysid=(sysid0 - 1 + k) % 254 + 1,
            east_m=-k * spacing * math.sin(h),
            north_m=-k * spacing * math.cos(h),
            up_m=0.0,
            speed_m_s=speed,
            heading_deg=heading,
        )
        for k in range(count)
    ]


def _param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or name not in PARAMS:
        raise argparse.ArgumentTypeError(
            f"expected NAME=VALUE with NAME one of {', '.join(PARAMS)}, got {text!r}"
        )
    try:
        return name, finite()(value)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{name}: {exc}") from None


def _origin(text: str) -> Origin:
    try:
        lat, lon, alt = (finite()(x) for x in text.split(","))
        return Origin(lat, lon, alt)
    except (ValueError, argparse.ArgumentTypeError) as exc:
        raise argparse.ArgumentTypeError(
            f"expected LAT,LON,ALT in degrees and metres: {exc}"
        ) from exc


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_argument_group("vehicles")
    src.add_argument("--fleet", type=Path, help="fleet file (YAML: origin, vehicles)")
    src.add_argument(
        "--count", type=whole(1, 10_000), default=1, help="vehicles in a row (default 1)"
    )
    src.add_argument("--sysid", type=sysid, default=1, help="first system id (default 1)")
    src.add_argument(
        "--spacing",
        type=finite(0.0),
        default=100.0,
        metavar="M",
        help="distance between vehicles in the row (default 100 m)",
    )
    src.add_argument("--speed", type=positive, default=25.0, metavar="M_S")
    src.add_argument("--heading", type=finite(), default=90.0, metavar="DEG")
    src.add_argument(
        "--origin",
        type=_origin,
        default=Origin(21.25, 81.63, 100.0),
        metavar="LAT,LON,ALT",
        help="local frame origin (default 21.25,81.63,100)",
    )
    src.add_argument(
        "--profile",
        choices=("sim", "arduplane"),
        default="sim",
        help="arduplane: start in GUIDED circling, no setpoint failsafe, no "
        "simulator-only velocity setpoint, and ArduPlane SITL's measured dynamics "
        "(sideslip 0.73, roll 0.3 s, 0.6 m/s2, 32.7 m/s top speed; --param overrides)",
    )
    src.add_argument(
        "--on-ground",
        action="store_true",
        help="start landed and disarmed in MANUAL (for a takeoff sequence)",
    )
    src.add_argument(
        "--param",
        type=_param,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help=f"parameter for every vehicle; one of {', '.join(PARAMS)}",
    )
    clk = p.add_argument_group("clock")
    mode = clk.add_mutually_exclusive_group()
    mode.add_argument(
        "--lockstep",
        action="store_true",
        help="advance a frame only when the ground station has answered",
    )
    mode.add_argument(
        "--speedup",
        type=positive,
        default=None,
        metavar="X",
        help="run X times faster than real time",
    )
    clk.add_argument(
        "--tick", type=finite(1e-4, 1.0), default=0.02, metavar="S", help="physics step"
    )
    clk.add_argument(
        "--frame", type=finite(1e-3, 10.0), default=0.1, metavar="S", help="lockstep frame"
    )
    clk.add_argument("--peer-sysid", type=whole(1, 255), default=255, help="lockstep peer's sysid")
    clk.add_argument("--lockstep-timeout", type=positive, default=30.0, metavar="S")
    clk.add_argument(
        "--no-spin",
        action="store_true",
        help="lockstep: sleep at once while waiting for the ground station's answer "
        "(default: spin briefly first, adaptively)",
    )
    clk.add_argument(
        "--frame-datagrams",
        action="store_true",
        help="lockstep: hold what each port sends in a frame (ACKs, every tick's "
        "telemetry) until it fills a datagram, and send the rest with the frame's "
        "marker: for a ground station over a link without losses",
    )
    clk.add_argument(
        "--duration",
        type=positive,
        default=None,
        metavar="S",
        help="stop after this much simulated time",
    )
    net = p.add_argument_group("network")
    net.add_argument("--bind", default="127.0.0.1", metavar="HOST")
    net.add_argument(
        "--base-port",
        type=port,
        default=5760,
        help="vehicle k listens on base + 10 k (default 5760; 0: any free port)",
    )
    net.add_argument("--single-port", action="store_true", help="all vehicles on the base port")
    net.add_argument(
        "--tcp", action="store_true", help="serve TCP instead of UDP (like ArduPilot SITL's 5760)"
    )
    net.add_argument(
        "--out",
        action="append",
        default=[],
        metavar="HOST:PORT",
        help="also send every vehicle's traffic there (e.g. 127.0.0.1:14550)",
    )
    net.add_argument(
        "--signing-key",
        type=Path,
        metavar="FILE",
        help="MAVLink 2 signing: sign everything sent, take only frames signed with this "
        "key (a passphrase, as MAVProxy's 'signing key', or 64 hex digits; mode 600)",
    )
    net.add_argument("--telemetry-hz", type=finite(0.1, 1000.0), default=10.0)
    logs = p.add_argument_group("logs")
    logs.add_argument("--truth", type=Path, help="ground-truth log file")
    logs.add_argument("--tlog", type=Path, help="MAVLink telemetry log (mavlogdump.py reads it)")


def config_from(ns: argparse.Namespace) -> SimConfig:
    if ns.fleet is not None:
        origin, vehicles = load_fleet(ns.fleet)
    else:
        if ns.count < 1:
            raise FleetFileError(f"--count must be >= 1, got {ns.count}")
        origin = ns.origin
        vehicles = _row(ns.count, ns.sysid, ns.spacing, ns.speed, ns.heading)
    mode = ClockMode.REALTIME
    if ns.lockstep:
        mode = ClockMode.LOCKSTEP
    elif ns.speedup is not None:
        mode = ClockMode.SPEEDUP
    if ns.tick > ns.frame + 1e-12:
        raise FleetFileError(f"--tick {ns.tick:g} s is longer than --frame {ns.frame:g} s")
    if not ns.single_port and ns.base_port:
        top = ns.base_port + 10 * (len(vehicles) - 1)
        if top > 65535:
            raise FleetFileError(
                f"--base-port {ns.base_port}: {len(vehicles)} vehicles on base + 10 k need "
                f"ports up to {top}, past 65535 (lower the base port or use --single-port)"
            )
    try:
        outs = [parse_address(o) for o in ns.out]
    except ValueError as exc:
        raise FleetFileError(f"--out: {exc}") from exc
    key = None
    if ns.signing_key is not None:
        try:
            key = SigningKey.from_file(ns.signing_key)
        except SigningError as exc:
            raise FleetFileError(str(exc)) from None
    return SimConfig(
        signing_key=key,
        vehicles=vehicles,
        origin=origin,
        tick_s=ns.tick,
        mode=mode,
        speedup=ns.speedup or 1.0,
        frame_s=ns.frame,
        host=ns.bind,
        base_port=ns.base_port,
        single_port=ns.single_port,
        tcp=ns.tcp,
        outs=outs,
        telemetry_hz=ns.telemetry_hz,
        params=(
            dict(ARDUPLANE_PROFILE)
            if ns.profile == "arduplane"
            else {"SIM_SP_TIMEOUT": 0.0}
            if ns.on_ground
            else {}
        )
        | dict(ns.param),
        arduplane=ns.profile == "arduplane",
        on_ground=ns.on_ground,
        truth_path=ns.truth,
        tlog_path=ns.tlog,
        peer_sysid=ns.peer_sysid,
        timeout_s=ns.lockstep_timeout,
        spin=not ns.no_spin,
        frame_datagrams=ns.frame_datagrams,
    )


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def _allow_sockets(count: int) -> None:
    """One socket per vehicle: raise the open-file limit as far as the system allows."""
    try:
        import resource
    except ImportError:  # not on this platform
        return
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    want = count + 64
    if soft != resource.RLIM_INFINITY and soft < want:
        top = want if hard == resource.RLIM_INFINITY else min(want, hard)
        resource.setrlimit(resource.RLIMIT_NOFILE, (top, hard))


def run(ns: argparse.Namespace) -> int:
    try:
        cfg = config_from(ns)
        if not cfg.single_port:
            _allow_sockets(len(cfg.vehicles))
        ids = [v.sysid for v in cfg.vehicles]
        if len(set(ids)) != len(ids) and cfg.outs:
            print(
                "loiter-sitl sim: warning: system ids repeat, so the --out ground station "
                "cannot tell those vehicles apart",
                file=sys.stderr,
            )
        ports = open_ports(
            len(cfg.vehicles),
            cfg.host,
            cfg.base_port,
            cfg.port_step,
            single_port=cfg.single_port,
            tcp=cfg.tcp,
            outs=cfg.outs,
        )
        sim = Simulator(cfg, ports)
    except (FleetFileError, ValueError, KeyError, OSError) as exc:
        print(f"loiter-sitl sim: {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, _terminate)
    # Ctrl-C (and the runner's stop) even when started from a shell that ignores
    # SIGINT for background jobs: Python keeps an inherited SIG_IGN otherwise.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    with sim:
        for sid, conn in sim.connection_strings():
            print(f"vehicle {sid}: {conn}", flush=True)
        print(
            f"clock: {cfg.mode.value}"
            + (f" x{cfg.speedup:g}" if cfg.mode is ClockMode.SPEEDUP else ""),
            flush=True,
        )
        try:
            sim.run(ns.duration)
        except KeyboardInterrupt:
            print("loiter-sitl sim: stopped", file=sys.stderr)
        except LockstepTimeout as exc:
            print(f"loiter-sitl sim: {exc}", file=sys.stderr)
            return 1
        finally:
            # The run is over: a stop that comes now (the runner's, as the flight ends)
            # must not cut the truth and telemetry logs' flush short (it made the
            # process die of the signal, exit code -2, mid-teardown).
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="loiter-sitl sim", description=__doc__.splitlines()[0])
    add_arguments(p)
    return run(p.parse_args(argv))
