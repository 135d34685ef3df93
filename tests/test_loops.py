"""Every shipped scenario gives the same results file over UDP in lockstep (simulator
process), over loopback transports and in process: decisions, events, separation."""

from __future__ import annotations

from pathlib import Path

import pytest

from bridge.runner import Loop, RunOptions, run_scenario
from bridge.scenario import load_scenario

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted(p for p in (ROOT / "scenarios").glob("*.yaml") if "sitl" not in p.name)


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_identical_results_over_every_loop(path: Path) -> None:
    sc = load_scenario(path)
    results = {}
    for loop in Loop:
        res = run_scenario(sc, RunOptions(loop=loop, quiet=True))
        results[loop] = {k: v for k, v in res.results.items() if k != "run"}
        d_s = sc.design.params.safety_distance_m
        assert res.results["min_separation"]["m"] >= d_s - 0.5, (loop, res.results["problems"])
    assert results[Loop.LOOPBACK] == results[Loop.UDP]
    assert results[Loop.IN_PROCESS] == results[Loop.UDP]
