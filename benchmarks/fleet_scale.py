"""Fleet scale through the whole closed loop: N vehicles (one MAVLink system id each),
lockstep, 10 Hz telemetry and a guidance step every 0.1 s frame, 60 s of flight.

For each N: the real-time factor of the flight loop over full MAVLink (a simulator
process, every vehicle on one UDP port: one link) and in process, and the resident
memory of the in-process run. N - 1 vehicles fly the main lane 55 m apart (d_s 50 m),
one leaves the loiter.

Baselines (this 2-core machine, before the ground-station redesign, issue 8): full
MAVLink lockstep 26 vehicles 11x, 101 vehicles 5.2x, 251 vehicles 2.3x.

    python benchmarks/fleet_scale.py [--sizes 26,101,251] [--repeat 1]
"""

from __future__ import annotations

import argparse
import resource
import statistics

from bridge.runner import Loop, RunOptions, run_scenario
from bridge.scenario import Scenario, parse_scenario

BASELINE = {26: "11x", 101: "5.2x", 251: "2.3x"}


def scenario(n: int) -> Scenario:
    lines = [
        f"name: fleet-{n}",
        "duration_s: 60",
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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="26,101,251")
    ap.add_argument("--repeat", type=int, default=1)
    ns = ap.parse_args()
    print(
        f"{'N':>5} {'udp (one port)':>15} {'best':>7} {'in process':>11} {'best':>7}"
        f" {'baseline udp':>13}   (medians and best of {ns.repeat} run(s))"
    )
    for n in (int(x) for x in ns.sizes.split(",")):
        sc = scenario(n)
        out: list[float] = []
        for loop, extra in ((Loop.UDP, {"single_port": True}), (Loop.IN_PROCESS, {})):
            runs = []
            for _ in range(ns.repeat):
                res = run_scenario(sc, RunOptions(loop=loop, quiet=True, **extra))
                runs.append(res.flight_wall_s)
            out += [sc.duration_s / statistics.median(runs), sc.duration_s / min(runs)]
        print(
            f"{n:>5} {out[0]:>14.1f}x {out[1]:>6.1f}x {out[2]:>10.1f}x {out[3]:>6.1f}x"
            f" {BASELINE.get(n, '-'):>13}"
        )
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory of this process: {rss_mb:.0f} MB")


if __name__ == "__main__":
    main()
