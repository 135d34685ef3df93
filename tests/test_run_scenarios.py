"""Whole scenarios over real UDP in lockstep: simulator process + ground-station service.

Safety is measured on the simulator's truth log, never on the service's estimate."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from bridge.guidance.limits import COMMAND_MARGIN_M_S
from bridge.runner import RunOptions, RunResult, run_scenario
from bridge.scenario import load_scenario

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent
# Scenarios that fly only simulated vehicles (sitl_arduplane.yaml needs an ArduPlane).
SCENARIOS = [
    p for p in sorted((ROOT / "scenarios").glob("*.yaml")) if not load_scenario(p).external
]
_cache: dict[str, RunResult] = {}


def run(name: str) -> RunResult:
    if name not in _cache:
        sc = load_scenario(ROOT / "scenarios" / f"{name}.yaml")
        _cache[name] = run_scenario(sc, RunOptions(quiet=True))
    return _cache[name]


def events(res: RunResult, vehicle: int) -> dict[str, float]:
    return {e["event"]: e["t_s"] for e in res.results["events"] if e["vehicle"] == vehicle}


def test_case1_timeline_matches_the_spec() -> None:
    res = run("paper_case1")
    assert res.ok, res.results["problems"]
    (dec,) = res.results["decisions"]
    assert dec["kind"] == "gap"
    assert dec["t_s"] == pytest.approx(12.32, abs=0.01)
    assert dec["t_out_s"] == pytest.approx(25.10, abs=0.01)
    assert dec["v_out_m_s"] == pytest.approx(17.57, abs=0.01)
    ev = events(res, 7)
    assert ev["left_loiter"] == pytest.approx(12.32, abs=0.3)
    assert ev["merged"] == pytest.approx(37.42, abs=0.3)
    # SPEC's 30.27 s at F is the paper's constant V_out, which passes UAV 5 at 51.6 m on
    # the transit link (< d_s + buffer): the same t_out with the blended profile, which
    # reaches F later (it cruises at 16.64 m/s, then speeds up to V_m before Q).
    assert dec["profile"] == "blend"
    assert ev["entered_transit_link"] == pytest.approx(30.58, abs=0.3)
    sep = res.results["min_separation"]
    assert sep["m"] >= 50.0


def test_case2_compresses_and_merges_on_time() -> None:
    res = run("paper_case2")
    assert res.ok, res.results["problems"]
    (dec,) = res.results["decisions"]
    assert dec["kind"] == "compress" and dec["h"] == 5
    assert dec["speed_up"] == [1, 2, 3, 4] and dec["slow_down"] == [5, 6]
    commanded: dict[int, set[float]] = {}
    for e in res.results["events"]:
        if e["event"] == "speed_command":
            commanded.setdefault(e["vehicle"], set()).add(e["speed_m_s"])
    # V_max and V_min, inset by the command margin that keeps them inside the
    # vehicles' AIRSPEED_MIN..MAX after rounding and float32.
    for vid in (1, 2, 3, 4):
        assert 35.0 - COMMAND_MARGIN_M_S in commanded[vid], vid
    for vid in (5, 6):
        assert 15.0 + COMMAND_MARGIN_M_S in commanded[vid], vid
    assert events(res, 7)["merged"] == pytest.approx(37.72, abs=0.3)
    assert res.results["min_separation"]["m"] >= 50.0


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_shipped_scenario_keeps_separation_and_ends_ok(path: Path) -> None:
    res = run(path.stem)
    assert res.ok, res.results["problems"]
    d_s = res.scenario.design.params.safety_distance_m
    assert res.results["min_separation"]["m"] >= d_s
    assert not res.results["still_loitering"]
    assert not res.results["refusals"]
    for dec in res.results["decisions"]:
        if dec["kind"] != "defer":
            assert dec["predicted_min_separation"]["m"] >= d_s - 0.05


def test_expected_decisions_of_the_special_scenarios() -> None:
    kinds = {
        n: [d["kind"] for d in run(n).results["decisions"]]
        for n in ("front", "end", "defer", "outside_neighbour", "two_leaving")
    }
    assert kinds["front"] == ["front"]
    assert kinds["end"] == ["end"]
    assert kinds["defer"][0] == "defer" and kinds["defer"][1] != "defer"
    assert len(kinds["two_leaving"]) == 2
    out = run("outside_neighbour").results["decisions"][0]
    # The paper would have inserted at d_Pmin = 315 m, 15 m behind UAV 1 (at 300 m).
    assert out["paper_kind"] == "front" and out["paper_t_out_s"] == pytest.approx(12.6)
    assert out["insert_at_m"] >= 300.0 + 50.0


def _cli_json(tmp: Path, tag: str) -> dict[str, Any]:
    out = tmp / f"{tag}.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "bridge.cli",
            "run",
            str(ROOT / "scenarios" / "paper_case1.yaml"),
            "--json",
            str(out),
            "--plots",
            str(tmp / f"plots-{tag}"),
        ],
        capture_output=True,
        text=True,
        check=False,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "decision gap" in proc.stdout and "result: ok" in proc.stdout
    return {"text": out.read_text(), "stdout": proc.stdout}


def test_two_lockstep_runs_give_identical_json_and_plots_are_written(tmp_path: Path) -> None:
    a = _cli_json(tmp_path, "a")
    b = _cli_json(tmp_path, "b")
    assert a["text"] == b["text"]
    doc = json.loads(a["text"])
    assert {"scenario", "ok", "corridor", "decisions", "events", "min_separation"} <= set(doc)
    assert doc["ok"] is True
    for name in ("trajectories.png", "analysis.png"):
        png = tmp_path / "plots-a" / name
        assert png.stat().st_size > 20_000
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_ctrl_c_and_sigterm_stop_the_simulator_and_keep_the_results(
    signame: str, tmp_path: Path
) -> None:
    import os
    import re
    import signal
    import threading
    import time

    out = tmp_path / "results.json"
    work = tmp_path / "tmp"
    work.mkdir()
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "bridge.cli",
            "run",
            str(ROOT / "scenarios" / "paper_case1.yaml"),
            "--realtime",
            "-v",
            "--json",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "TMPDIR": str(work)},
        # As from a terminal: a test runner started in the background inherits SIGINT
        # ignored, and so would the child, which then never sees the Ctrl-C.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    children: set[int] = set()
    deadline = time.monotonic() + 20
    while not children and time.monotonic() < deadline:
        time.sleep(0.2)
        path = f"/proc/{proc.pid}/task/{proc.pid}/children"
        if os.path.exists(path):
            children = {int(c) for c in Path(path).read_text().split()}
    assert children, "the runner started no simulator"
    # Signalled once the flight is a second in (the service's log, on stderr), not
    # after a fixed sleep: on a loaded machine the simulator's start can take longer.
    lines: list[str] = []
    flying = threading.Event()

    def read() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            m = re.match(r"\[gcs t=\s*([0-9.]+)s\]", line)
            if m and float(m.group(1)) >= 1.0:
                flying.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    assert flying.wait(60), "".join(lines)
    proc.send_signal(getattr(signal, signame))
    proc.wait(timeout=30)
    reader.join(timeout=30)
    err = "".join(lines)
    assert proc.returncode == 1, err
    assert f"interrupted by {signame}" in err and "the simulator was stopped" in err, err
    for pid in children:
        status = Path(f"/proc/{pid}/status")
        assert not status.exists() or "zombie" in status.read_text().lower(), pid
    results = json.loads(out.read_text())
    assert results["ok"] is False
    assert results["interrupted"].startswith(signame)
    assert "the run is incomplete" in results["problems"][0]
    assert list(work.iterdir()) == [], "a temporary directory was left behind"


def test_a_simulator_that_ignores_sigint_is_killed_not_waited_for(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import bridge.launch as launch

    monkeypatch.setattr(launch, "STOP_WAIT_S", 1.0)
    stubborn = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import signal, sys, time; signal.signal(signal.SIGINT, signal.SIG_IGN); "
            "print('up', flush=True); time.sleep(600)",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert stubborn.stdout is not None and stubborn.stdout.readline() == "up\n"
    code, _cpu = launch.stop_process(stubborn)
    assert code == -9  # killed once SIGINT had been ignored for STOP_WAIT_S
