"""Lockstep: the simulator advances only when the ground station answers, so the same
scripted command sequence gives byte-identical truth logs."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from sim.logs import read_truth
from tests.mavclient import Gcs
from tests.simproc import running_sim

pytestmark = pytest.mark.slow

SCRIPT = [  # (simulated time, vehicle, command, params)
    (2.0, 1, M.MAV_CMD_GUIDED_CHANGE_SPEED, (0, 30.0, 2.0)),
    (5.0, 2, M.MAV_CMD_GUIDED_CHANGE_HEADING, (0, 180.0, 6.0)),
    (12.3, 1, M.MAV_CMD_GUIDED_CHANGE_HEADING, (0, 10.0, 0.0)),
    (20.0, 2, M.MAV_CMD_GUIDED_CHANGE_SPEED, (0, 16.0, 0.0)),
    (31.7, 1, M.MAV_CMD_DO_SET_MODE, (1, 12)),
    (40.0, 2, M.MAV_CMD_GUIDED_CHANGE_HEADING, (2, 0.0, 0.0)),
    (45.0, 1, M.MAV_CMD_DO_SET_MODE, (1, 15)),
    (50.0, 1, M.MAV_CMD_GUIDED_CHANGE_HEADING, (0, 270.0, 3.0)),
]


def scripted_run(tmp: Path, tag: str) -> tuple[Path, int]:
    truth = tmp / f"{tag}.truth"
    args = [
        "--count",
        "2",
        "--base-port",
        "0",
        "--lockstep",
        "--duration",
        "60",
        "--truth",
        str(truth),
        "--param",
        "SIM_SP_TIMEOUT=0",
    ]
    frames = 0
    with running_sim(args, count=2) as sim, Gcs(sim.port(1)) as g1, Gcs(sim.port(2)) as g2:
        links = {1: g1, 2: g2}
        g2.heartbeat()
        pending = list(SCRIPT)
        end = time.monotonic() + 120
        while sim.proc.poll() is None and time.monotonic() < end:
            g1.heartbeat()
            for m in g1.recv(0.02):
                if m.get_type() != "TIMESYNC" or m.tc1 != 0:
                    continue
                t = m.ts1 / 1e9
                while pending and pending[0][0] <= t + 1e-9:
                    _, vid, cmd, params = pending.pop(0)
                    p = [*params, 0, 0, 0, 0, 0, 0, 0][:7]
                    links[vid].send(M.MAVLink_command_long_message(vid, 1, cmd, 0, *p))
                g1.send(M.MAVLink_timesync_message(1, m.ts1))
                frames += 1
        assert sim.proc.wait(timeout=30) == 0
        assert not pending
    return truth, frames


def test_two_lockstep_runs_give_identical_truth_logs(tmp_path: Path) -> None:
    a, frames_a = scripted_run(tmp_path, "a")
    b, frames_b = scripted_run(tmp_path, "b")
    assert frames_a >= 600 and frames_b >= 600
    assert a.read_bytes() == b.read_bytes()
    header, rec = read_truth(a)
    assert header["sysids"] == [1, 2]
    assert rec["t_s"][-1] == pytest.approx(60.0)
    v1 = rec[rec["sysid"] == 1]
    v2 = rec[rec["sysid"] == 2]
    # The commands took effect at their simulated times.
    assert v1["speed_m_s"][np.searchsorted(v1["t_s"], 10.0)] == pytest.approx(30.0)
    assert v2["speed_m_s"][np.searchsorted(v2["t_s"], 30.0)] == pytest.approx(16.0)
    assert set(v1["mode"][(v1["t_s"] > 32) & (v1["t_s"] < 44)]) == {12}


def test_a_silent_lockstep_peer_gets_a_warning_not_a_hang(tmp_path: Path) -> None:
    args = [
        "--count",
        "1",
        "--base-port",
        "0",
        "--lockstep",
        "--lockstep-timeout",
        "3",
        "--truth",
        str(tmp_path / "t.truth"),
    ]
    with running_sim(args, count=1) as sim, Gcs(sim.port(1)) as g:
        answered = 0
        end = time.monotonic() + 10
        while answered < 20 and time.monotonic() < end:
            g.heartbeat()
            for m in g.recv(0.02):
                if m.get_type() == "TIMESYNC" and m.tc1 == 0:
                    g.send(M.MAVLink_timesync_message(1, m.ts1))
                    answered += 1
        assert answered >= 20
        # Now fall silent: the simulator warns, then stops with exit code 1.
        code = sim.proc.wait(timeout=20)
        err = sim.stderr()
    assert code == 1
    assert "lockstep: waiting" in err and "sysid 255" in err
    assert "silent for" in err
    _, rec = read_truth(tmp_path / "t.truth")
    assert rec.size > 0  # flushed before exit
