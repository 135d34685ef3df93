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
        if loop is Loop.UDP:  # stopped as the flight ends, it exits cleanly: its logs whole
            assert res.results["run"]["simulator_exit_code"] == 0, res.results["run"]
    assert results[Loop.LOOPBACK] == results[Loop.UDP]
    assert results[Loop.IN_PROCESS] == results[Loop.UDP]


@pytest.mark.slow
def test_a_station_stalled_for_seconds_flies_the_same_lockstep_run(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Lockstep results do not depend on wall time: a station that stalls 3 s in its
    step at Case 1's first decision (what a cold numba compile does in a fresh clone)
    gives the results of one that does not. The simulator asks for the frame's answer
    again every 0.5 s meanwhile; those repeats, read with the next frame's marker, were
    once answered with that next frame's value, before its step, and the simulator ran
    on without the frame's commands (merged at 37.449 s, not 37.448 s)."""
    import time

    from bridge.guidance.fleet import FleetGuidance

    sc = load_scenario(ROOT / "scenarios" / "paper_case1.yaml")
    steady = run_scenario(sc, RunOptions(loop=Loop.UDP, quiet=True)).results
    step = FleetGuidance.step
    stalled: list[float] = []

    def stalling(self: FleetGuidance, t_s: float, fleet: dict) -> object:
        if not stalled and t_s >= 12.3 - 1e-9:
            stalled.append(t_s)
            time.sleep(3.0)
        return step(self, t_s, fleet)

    monkeypatch.setattr(FleetGuidance, "step", stalling)
    late = run_scenario(sc, RunOptions(loop=Loop.UDP, quiet=True)).results
    assert stalled
    assert {k: v for k, v in late.items() if k != "run"} == {
        k: v for k, v in steady.items() if k != "run"
    }


@pytest.mark.parametrize("single_port", [False, True], ids=["port-per-vehicle", "one-port"])
def test_spinning_waits_fly_the_same_lockstep_run(single_port: bool) -> None:
    """Both sides' lockstep waits spin before they sleep (``transport.poller``), the
    station's on the frame marker's link alone; without the spin (``--no-spin``), the
    same results."""
    sc = load_scenario(ROOT / "scenarios" / "paper_case1.yaml")
    runs = [
        run_scenario(sc, RunOptions(loop=Loop.UDP, quiet=True, single_port=single_port, spin=s))
        for s in (True, False)
    ]
    spun, slept = ({k: v for k, v in r.results.items() if k != "run"} for r in runs)
    assert spun == slept
    assert spun["min_separation"]["m"] >= sc.design.params.safety_distance_m


@pytest.mark.parametrize("single_port", [False, True], ids=["port-per-vehicle", "one-port"])
def test_a_frames_datagrams_held_for_its_marker_fly_the_same_lockstep_run(
    single_port: bool,
) -> None:
    """Without a fault layer, each frame's telemetry leaves with its marker in one
    datagram or a few (``SimConfig.frame_datagrams``, the default); sent tick by tick,
    as with ``--faults``, the same results, over one port and a port per vehicle."""
    sc = load_scenario(ROOT / "scenarios" / "paper_case2.yaml")
    runs = [
        run_scenario(
            sc, RunOptions(loop=Loop.UDP, quiet=True, single_port=single_port, frame_datagrams=f)
        )
        for f in (True, False)
    ]
    held, ticked = ({k: v for k, v in r.results.items() if k != "run"} for r in runs)
    assert held == ticked
    assert held["min_separation"]["m"] >= sc.design.params.safety_distance_m - 0.5
