"""Case 1 end to end in lockstep: wall time, real-time factor, and the CPU seconds of
the simulator process and of the ground-station service (the runner's process).

    python benchmarks/run_speed.py [--repeat 5] [--scenario scenarios/paper_case1.yaml]

Prints medians; no assertion (shared, noisy machines).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from bridge.runner import RunOptions, run_scenario
from bridge.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "paper_case1.yaml")
    ns = ap.parse_args()
    sc = load_scenario(ns.scenario)
    walls, sims, gcss = [], [], []
    for _ in range(ns.repeat):
        res = run_scenario(sc, RunOptions(quiet=True))
        assert res.ok, res.results["problems"]
        walls.append(res.wall_s)
        sims.append(res.sim_cpu_s)
        gcss.append(res.gcs_cpu_s)
    wall = statistics.median(walls)
    print(
        f"scenario {sc.name}: {sc.duration_s:g} s of flight, {len(sc.vehicles)} vehicles, "
        f"lockstep, {ns.repeat} runs (medians)"
    )
    print(f"  wall time            {wall:8.2f} s   (min {min(walls):.2f}, max {max(walls):.2f})")
    print(f"  real-time factor     {sc.duration_s / wall:8.1f} x")
    print(f"  simulator CPU        {statistics.median(sims):8.2f} s")
    print(f"  service + runner CPU {statistics.median(gcss):8.2f} s")


if __name__ == "__main__":
    main()
