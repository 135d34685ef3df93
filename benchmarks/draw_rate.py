"""A campaign's draws flown one after another in this process: the wall time of each
draw's service flight (in process, early stop) against the scenario seconds it flew,
and the draws per second one worker sustains with the paper rule's flight on one draw
in ``--paper-every``. What bounds a 10,000-draw campaign (issue 9) on this machine.

    python benchmarks/draw_rate.py [--sweep scenarios/sweeps/traffic.yaml]
        [--first 100] [--draws 24] [--paper-every 4] [--repeat 3]

Run it on two checkouts (``PYTHONPATH=other/checkout python benchmarks/draw_rate.py``)
to compare code: the draws are the same. Prints medians; no assertion (shared, noisy
machines).
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from bridge.sweep.campaign import run_draw
from bridge.sweep.families import load_sweep

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sweep", type=Path, default=ROOT / "scenarios" / "sweeps" / "traffic.yaml")
    ap.add_argument("--first", type=int, default=100)
    ap.add_argument("--draws", type=int, default=24)
    ap.add_argument("--paper-every", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=3)
    ns = ap.parse_args()
    spec = load_sweep(ns.sweep)
    run_draw(spec, ns.first, paper=False)  # imports and compiled kernels, once
    draws = range(ns.first, ns.first + ns.draws)
    rates, factors, vehicle_frames = [], [], []
    for _ in range(ns.repeat):
        started = time.perf_counter()
        rows = [run_draw(spec, k, paper_every=ns.paper_every) for k in draws]
        wall = time.perf_counter() - started
        service = sum(r["wall_s"] for r in rows)
        flown = sum(r["flown_s"] for r in rows)
        frames = sum(r["flown_s"] * 10.0 * r["vehicles"] for r in rows)
        rates.append(len(rows) / wall)
        factors.append(flown / service)
        vehicle_frames.append(service / frames * 1e6)
    vehicles = statistics.mean(r["vehicles"] for r in rows)
    print(
        f"{spec.name} draws {draws.start}-{draws.stop - 1} ({vehicles:.0f} vehicles on average, "
        f"{flown / len(rows):.0f} s flown each), paper rule on 1 in {ns.paper_every}, "
        f"{ns.repeat} runs (medians)"
    )
    print(f"  draws per second, one worker:         {statistics.median(rates):8.3f}")
    print(f"  service flight, times real time:      {statistics.median(factors):8.1f}")
    print(f"  service flight, us per vehicle-frame: {statistics.median(vehicle_frames):8.1f}")


if __name__ == "__main__":
    main()
