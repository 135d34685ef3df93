"""What one lockstep frame costs, this checkout beside another, the two taking turns.

Each figure is the difference of two flights of one scenario that differ only in
length (``--short`` and ``--long`` seconds, after a first flight that warms the
process up), divided by the frames between them: the start (the simulator's launch,
discovery) cancels out, and
what is left is the cost of a frame in flight: its wall time, the simulator's CPU and
the station's (over UDP, every vehicle on one port), or the in-process loop's wall
time. The frames measured are the long flight's extra ones: for Case 1 the main lane
cruising after the merge, cheaper than the frames of a vehicle leaving and merging
(so not the 60 s flight's average, which ``run_speed.py`` gives). On this shared
2-core machine a whole run's speed moves by a third from one hour
to the next; two checkouts flown round by round, each round in fresh processes, see
the same hour, so their ratio is the figure to quote, not either one alone.

    python benchmarks/frame_cost.py --other ../other-checkout [--scenario case1|N]
        [--short 60 --long 360] [--rounds 3] [--loops udp,udp-nospin,in-process]

``--scenario case1`` (the default) is the paper's Case 1; a number N is
``fleet_scale.py``'s fleet of N vehicles (N - 1 in the main lane, one leaving).
Without ``--other`` it measures this checkout alone. Prints medians and ranges over
the rounds; no assertion (shared, noisy machines).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

LOOPS = ("udp", "udp-nospin", "in-process")

# Run in a fresh interpreter with the checkout first on sys.path (PYTHONPATH), so its
# ``bridge`` and ``sim`` (and the simulator process it starts) are the ones measured.
_CHILD = r"""
import dataclasses, json, sys
root, what, short_s, long_s, loop_name = sys.argv[1:6]
sys.path.insert(0, root + "/benchmarks")
from bridge.runner import Loop, RunOptions, run_scenario
from bridge.scenario import load_scenario

def scenario(duration_s):
    if what == "case1":
        sc = load_scenario(root + "/scenarios/paper_case1.yaml")
        return dataclasses.replace(sc, duration_s=duration_s)
    import fleet_scale
    return fleet_scale.scenario(int(what), duration_s=duration_s)

loop = Loop.IN_PROCESS if loop_name == "in-process" else Loop.UDP
opts = RunOptions(loop=loop, quiet=True, single_port=True, spin=loop_name != "udp-nospin")
run_scenario(scenario(float(short_s)), opts)  # this process's first flight: warming up
runs = []
for duration_s in (float(short_s), float(long_s)):
    res = run_scenario(scenario(duration_s), opts)
    assert res.ok, res.results["problems"]
    runs.append(res)
a, b = runs
frames = (float(long_s) - float(short_s)) / opts.frame_s
out = {"flight": (b.flight_wall_s - a.flight_wall_s) / frames * 1e6}
if loop is Loop.UDP:
    out["simulator CPU"] = (b.sim_cpu_s - a.sim_cpu_s) / frames * 1e6
    out["station CPU"] = (b.gcs_cpu_s - a.gcs_cpu_s) / frames * 1e6
out["factor"] = float(long_s) / b.flight_wall_s
print(json.dumps(out))
"""


def measure(tree: Path, what: str, short_s: float, long_s: float, loop: str) -> dict[str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(tree), what, str(short_s), str(long_s), loop],
        env=env,
        cwd=tree,
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        raise SystemExit(f"{tree} ({loop}) failed:\n{proc.stderr[-3000:]}")
    result: dict[str, float] = json.loads(proc.stdout.strip().splitlines()[-1])
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--other", type=Path, help="another checkout to measure beside this one")
    ap.add_argument("--scenario", default="case1", help="case1, or N vehicles (fleet_scale)")
    ap.add_argument("--short", type=float, default=None, metavar="S")
    ap.add_argument("--long", type=float, default=None, metavar="S")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--loops", default=",".join(LOOPS))
    ns = ap.parse_args()
    if ns.scenario != "case1" and not ns.scenario.isdigit():
        ap.error(f"--scenario: expected case1 or a number of vehicles, got {ns.scenario!r}")
    loops = ns.loops.split(",")
    unknown = [lp for lp in loops if lp not in LOOPS]
    if unknown:
        ap.error(f"--loops: unknown {', '.join(unknown)}; expected some of {', '.join(LOOPS)}")
    case1 = ns.scenario == "case1"
    short_s = ns.short if ns.short is not None else (60.0 if case1 else 10.0)
    long_s = ns.long if ns.long is not None else (360.0 if case1 else 40.0)
    if not 0 < short_s < long_s:
        ap.error("--short and --long: expected 0 < short < long")
    trees = {"this": ROOT}
    if ns.other is not None:
        if not (ns.other / "bridge" / "runner.py").is_file():
            ap.error(f"--other {ns.other}: not a checkout of this project (no bridge/runner.py)")
        trees["other"] = ns.other.resolve()
    got: dict[tuple[str, str], dict[str, list[float]]] = {}
    for _ in range(ns.rounds):  # round by round: a slow spell falls on both checkouts
        for loop in loops:
            for name, tree in trees.items():
                row = got.setdefault((loop, name), {})
                for key, value in measure(tree, ns.scenario, short_s, long_s, loop).items():
                    row.setdefault(key, []).append(value)
    frames = round((long_s - short_s) / 0.1)
    print(
        f"{ns.scenario}: the cost of a frame from flights of {short_s:g} s and {long_s:g} s "
        f"({frames} frames between them), medians (ranges) of {ns.rounds} rounds, in us; "
        f"factor: the {long_s:g} s flight's real-time factor"
    )
    for loop in loops:
        for name, tree in trees.items():
            parts = []
            for key, values in got[loop, name].items():
                med, lo, hi = statistics.median(values), min(values), max(values)
                unit = "x" if key == "factor" else ""
                parts.append(f"{key} {med:.0f}{unit} ({lo:.0f}-{hi:.0f})")
            print(f"  {loop:<11} {name:<6} {'  '.join(parts)}   [{tree}]")
        if len(trees) == 2:
            ours = statistics.median(got[loop, "this"]["flight"])
            theirs = statistics.median(got[loop, "other"]["flight"])
            print(f"  {loop:<11} flight, this / other: {ours / theirs:.2f}")


if __name__ == "__main__":
    main()
