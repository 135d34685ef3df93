"""Case 1 end to end in lockstep, the loops side by side: over UDP (the simulator as its
own process; a port per vehicle, as SITL autopilots have, then every vehicle on one
port, one link for the fleet; each also with the lockstep waits sleeping at once,
``--no-spin``; and on one port with each tick's telemetry sent at its tick, "by tick",
as with ``--faults``, rather than held for the frame's marker), over loopback
transports and in process. For each: the
real-time factor of the flight loop (first guidance step to last: what the issue's
targets measure) and of the whole command (with the simulator's start and discovery),
and the CPU seconds of the simulator and of the service for the UDP runs. The loops
take turns, round by round, so a slow spell of the host slows each of them.

Baselines (this 2-core machine, before the ground-station redesign, issue 8): Case 1
over UDP 20-29x whole command; the in-process loop did not exist.

    python benchmarks/run_speed.py [--repeat 5] [--scenario scenarios/paper_case1.yaml]

Prints the median flight and the best (shortest) of the runs: on a shared machine the
best is the steadier estimate of what the loop itself costs (other load only ever adds
time); no assertion (shared, noisy machines).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from bridge.runner import Loop, RunOptions, RunResult, run_scenario
from bridge.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_case1.yaml")
    ns = ap.parse_args()
    sc = load_scenario(ns.scenario)
    print(
        f"scenario {sc.name}: {sc.duration_s:g} s of flight, {len(sc.vehicles)} vehicles, "
        f"lockstep, {ns.repeat} runs each (medians; best of the runs)"
    )
    print(
        f"  {'loop':<15} {'flight (s)':>10} {'factor':>8} {'vs udp':>7}"
        f" {'best (s)':>9} {'factor':>8} {'command (s)':>12} {'factor':>8}"
    )
    # (row, loop, every vehicle on one port, lockstep waits spin, a frame's datagrams
    # held for its marker)
    runs = [
        ("udp", Loop.UDP, False, True, True),
        ("udp, 1 port", Loop.UDP, True, True, True),
        ("udp, no spin", Loop.UDP, False, False, True),
        ("1 port, no spin", Loop.UDP, True, False, True),
        ("1 port, by tick", Loop.UDP, True, True, False),
        ("by tick, no spin", Loop.UDP, True, False, False),
    ] + [(lp.value, lp, False, True, True) for lp in Loop if lp is not Loop.UDP]
    got: dict[str, list[RunResult]] = {run[0]: [] for run in runs}
    for _ in range(ns.repeat):  # round by round: a slow spell of the host slows every row
        for name, loop, one_port, spin, framed in runs:
            opts = RunOptions(
                loop=loop, quiet=True, single_port=one_port, spin=spin, frame_datagrams=framed
            )
            res = run_scenario(sc, opts)
            assert res.ok, res.results["problems"]
            got[name].append(res)
    udp_flight = None
    for name, loop, *_ in runs:
        results = got[name]
        wall = statistics.median(r.wall_s for r in results)
        flights = [r.flight_wall_s for r in results]
        flight = statistics.median(flights)
        best = min(flights)
        udp_flight = udp_flight or flight
        print(
            f"  {name:<15} {flight:10.3f} {sc.duration_s / flight:7.0f}x"
            f" {udp_flight / flight:6.1f}x {best:9.3f} {sc.duration_s / best:7.0f}x"
            f" {wall:12.3f} {sc.duration_s / wall:7.0f}x"
        )
        if loop is Loop.UDP:
            sim_cpu = statistics.median(r.sim_cpu_s for r in results)
            gcs_cpu = statistics.median(r.gcs_cpu_s for r in results)
            print(f"  {'':<15} simulator CPU {sim_cpu:.2f} s, service + runner CPU {gcs_cpu:.2f} s")


if __name__ == "__main__":
    main()
