"""Time of one reinsertion decision (Algorithm 1 candidates + verification by prediction).

For m = 6 and m = 50 main-lane vehicles in the patch, in a case where a gap fits (the
first candidate is accepted) and one where the planner must compress (several
candidates are predicted). Prints medians over repeated runs; no assertion.

Baselines (this 2-core machine, before the fleet plan, issue 8): 6 UAVs 3-4 ms (gap)
and 8-11 ms (compress); 50 UAVs 25 ms (gap) and 195-220 ms (compress). That planner
checked only the outgoing vehicle against a main lane at V_m; this one predicts the
whole fleet plan (every pair that can meet) and is still faster.

    python benchmarks/decision_speed.py
"""

from __future__ import annotations

import statistics
import timeit

import numpy as np

from bridge.corridor import Corridor, CorridorParams, design_corridor
from bridge.guidance.planner import plan_reinsertion
from bridge.guidance.prediction import Traffic


def traffic_for(corridor: Corridor, m: int, spread: str) -> Traffic:
    lo, hi = corridor.design.patch_min_m, corridor.design.patch_max_m
    idx = np.arange(m)
    if spread == "gap":  # 1.1 d_s apart, with one 3.1 d_s gap in the middle of the row
        upstream = lo + 10.0 + 55.0 * idx + 100.0 * (idx >= m // 2)
    else:  # packed at 1.5 d_s: no gap fits, compression needed
        upstream = lo + 20.0 + 75.0 * idx
    assert upstream[-1] < hi, (m, upstream[-1], hi)
    return Traffic(
        t_s=0.0,
        main_ids=tuple(range(1, m + 1)),
        main_upstream_m=tuple(float(u) for u in upstream),
        main_speed_m_s=(25.0,) * m,
        outgoing_id=1000,
        outgoing_speed_m_s=25.0,
    )


def main() -> None:
    print(
        f"{'m':>4} {'case':>9} {'kind':>9} {'candidates tried':>17} {'median ms':>10} "
        f"{'min ms':>8} {'baseline ms':>12}"
    )
    baseline = {(6, "gap"): "3-4", (6, "compress"): "8-11", (50, "gap"): "25",
                (50, "compress"): "195-220"}  # fmt: skip
    for m, patch in ((6, 420.0), (50, 3725.0)):
        corridor = Corridor(design_corridor(CorridorParams(patch_length_m=patch)))
        for spread in ("gap", "compress"):
            traffic = traffic_for(corridor, m, spread)
            decision = plan_reinsertion(corridor, traffic)
            runs = timeit.repeat(
                lambda c=corridor, t=traffic: plan_reinsertion(c, t), number=1, repeat=15
            )
            print(
                f"{m:>4} {spread:>9} {decision.kind.value:>9} {len(decision.rejected) + 1:>17} "
                f"{statistics.median(runs) * 1e3:>10.1f} {min(runs) * 1e3:>8.1f} "
                f"{baseline[(m, spread)]:>12}"
            )


if __name__ == "__main__":
    main()
