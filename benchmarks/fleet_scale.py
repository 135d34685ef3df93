"""Fleet scale through the whole closed loop: N vehicles (one MAVLink system id each),
lockstep, 10 Hz telemetry and a guidance step every 0.1 s frame, 60 s of flight.

For each N: the real-time factor of the flight loop over full MAVLink (a simulator
process, every vehicle on one UDP port: one link; with the lockstep waits spinning,
the default, and sleeping at once, ``--no-spin``) and in process, flown round by
round, and the peak resident memory of this process. N - 1 vehicles fly the main lane
55 m apart (d_s 50 m), one leaves the loiter. ``--memory-s 600`` first flies each N
that long in process, in a process of its own, and prints its peak resident memory
(the issue's memory target: 250 vehicles for 600 s under 500 MB).

Baselines (this 2-core machine, before the ground-station redesign, issue 8): full
MAVLink lockstep 26 vehicles 11x, 101 vehicles 5.2x, 251 vehicles 2.3x.

    python benchmarks/fleet_scale.py [--sizes 26,101,251] [--repeat 1] [--memory-s 600]
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys

from bridge.runner import Loop, RunOptions, run_scenario
from bridge.scenario import Scenario, parse_scenario

BASELINE = {26: "11x", 101: "5.2x", 251: "2.3x"}


def scenario(n: int, duration_s: float = 60.0) -> Scenario:
    lines = [
        f"name: fleet-{n}",
        f"duration_s: {duration_s:g}",
        "corridor:",
        "  origin: {lat_deg: 21.25, lon_deg: 81.63, alt_m: 100}",
        "  main_lane_bearing_deg: 90",
        "  slots: 6",
        "  patch_length_m: 420",
        "vehicles:",
    ]
    for k in range(n - 1):
        lines.append(f"  - {{id: {k + 1}, lane: main, x_m: {400.0 - 55.0 * k:.1f}}}")
    lines += [f"  - {{id: {n}, lane: loiter, slot: 0}}", "requests:"]
    lines.append(f"  - {{vehicle: {n}, reinsert_after_s: 0}}")
    return parse_scenario("\n".join(lines) + "\n", f"fleet-{n}")


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def fly_for_memory(n: int, duration_s: float) -> None:
    """(In a process of its own.) Fly ``n`` vehicles for ``duration_s`` in process and
    print this process's peak resident memory in MB."""
    res = run_scenario(scenario(n, duration_s), RunOptions(loop=Loop.IN_PROCESS, quiet=True))
    assert res.ok, res.results["problems"]
    print(f"{peak_rss_mb():.0f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="26,101,251")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--memory-s", type=float, default=0.0)
    ap.add_argument("--fly-for-memory", nargs=2, type=float, help=argparse.SUPPRESS)
    ns = ap.parse_args()
    if ns.fly_for_memory:
        fly_for_memory(int(ns.fly_for_memory[0]), ns.fly_for_memory[1])
        return
    sizes = [int(x) for x in ns.sizes.split(",")]
    for n in sizes if ns.memory_s > 0 else []:
        child = subprocess.run(
            [sys.executable, __file__, "--fly-for-memory", str(n), str(ns.memory_s)],
            capture_output=True, text=True, check=True,
        )  # fmt: skip
        rss = child.stdout.split()[-1]
        print(
            f"{n} vehicles for {ns.memory_s:g} s in process (a process of its own): "
            f"peak resident memory {rss} MB"
        )
    print(
        f"{'N':>5} {'udp (one port)':>15} {'best':>7} {'no spin':>8} {'best':>7}"
        f" {'in process':>11} {'best':>7} {'baseline udp':>13}"
        f"   (medians and best of {ns.repeat} run(s))"
    )
    # (loop, lockstep waits spin): over UDP with the spin (the default) and without.
    loops = ((Loop.UDP, True), (Loop.UDP, False), (Loop.IN_PROCESS, True))
    for n in sizes:
        sc = scenario(n)
        flights: dict[tuple[Loop, bool], list[float]] = {run: [] for run in loops}
        for _ in range(ns.repeat):  # round by round: a slow spell falls on every loop
            for loop, spin in loops:
                opts = RunOptions(loop=loop, quiet=True, single_port=True, spin=spin)
                flights[loop, spin].append(run_scenario(sc, opts).flight_wall_s)
        out: list[float] = []
        for runs in flights.values():
            out += [sc.duration_s / statistics.median(runs), sc.duration_s / min(runs)]
        print(
            f"{n:>5} {out[0]:>14.1f}x {out[1]:>6.1f}x {out[2]:>7.1f}x {out[3]:>6.1f}x"
            f" {out[4]:>10.1f}x {out[5]:>6.1f}x {BASELINE.get(n, '-'):>13}"
        )
    print(f"peak resident memory of this process: {peak_rss_mb():.0f} MB")


if __name__ == "__main__":
    main()
