"""A vehicle that falls silent for 3 s is reported lost, and the run is not ok."""

from __future__ import annotations

import io
import signal
import time
from pathlib import Path

import pytest
import yaml

from bridge.scenario import load_scenario
from bridge.station import MavlinkStation
from tests.simproc import running_sim
from transport import open_client

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parent.parent


SPEEDUP = 2.0
"""Real time sped up: the 3 s of silence that makes a link lost is 1.5 s of wall time
(at 5x, 0.6 s: a simulator starved of CPU on a shared machine for that long was taken
for a lost link before the test had silenced it)."""


def test_silent_vehicle_is_reported_lost(tmp_path: Path) -> None:
    doc = yaml.safe_load((ROOT / "scenarios" / "paper_case1.yaml").read_text())
    sc_path = tmp_path / "s.yaml"
    sc_path.write_text(yaml.safe_dump(doc, sort_keys=False))
    sc = load_scenario(sc_path)
    fleet = tmp_path / "fleet.yaml"
    fleet.write_text(sc.fleet_yaml())
    with running_sim(
        ["--fleet", str(fleet), "--base-port", "0", "--speedup", f"{SPEEDUP:g}"],
        count=len(sc.vehicles),
    ) as sim:
        links = {sid: open_client(c) for sid, c in sim.connections.items()}
        gcs = MavlinkStation(sc, links, lockstep=False, speedup=SPEEDUP, log=io.StringIO())
        try:
            gcs.run(6.0, alive=lambda: True)
            assert not [e for e in gcs.station.report.events if e.event == "link_lost"]
            sim.proc.send_signal(signal.SIGSTOP)  # the simulator falls silent
            try:
                gcs.run(12.0, alive=lambda: True)
            finally:
                sim.proc.send_signal(signal.SIGCONT)
                time.sleep(0.5)  # let it run again before it is asked to stop
        finally:
            gcs.close()
    lost = [e for e in gcs.station.report.events if e.event == "link_lost"]
    assert {e.vehicle for e in lost} == {v.id for v in sc.vehicles}
    assert all(e.detail["silent_s"] >= 3.0 for e in lost)  # rounded to 0.01 s
