"""Network layout, logs, failsafe visibility and the simulator-only fast path."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from sim.logs import read_truth
from tests.mavclient import Gcs
from tests.simproc import running_sim

pytestmark = pytest.mark.slow


def test_single_port_serves_every_vehicle_and_filters_by_sysid() -> None:
    args = [
        "--count",
        "3",
        "--single-port",
        "--base-port",
        "0",
        "--speedup",
        "4",
        "--param",
        "SIM_SP_TIMEOUT=0",
    ]
    with running_sim(args, count=3) as sim, Gcs(sim.port(1)) as g:
        assert len({sim.port(s) for s in (1, 2, 3)}) == 1
        g.connect()
        msgs = g.collect(1.0)
        assert {m.get_srcSystem() for m in msgs if m.get_type() == "HEARTBEAT"} == {1, 2, 3}
        ack = g.command_long(3, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 31.0, 0)
        assert ack.get_srcSystem() == 3 and ack.result == M.MAV_RESULT_ACCEPTED
        others = [m for m in g.collect(0.5) if m.get_type() == "COMMAND_ACK"]
        assert not others  # only vehicle 3 answered
        speeds: dict[int, float] = {}
        for _ in range(300):
            m = g.wait("VFR_HUD")
            speeds[m.get_srcSystem()] = m.groundspeed
            if abs(speeds.get(3, 0) - 31.0) < 0.05 and len(speeds) == 3:
                break  # settled at its new speed (a sample on the way up may be 30.94)
        assert speeds[3] == pytest.approx(31.0, abs=0.05)
        assert speeds[1] == pytest.approx(25.0) and speeds[2] == pytest.approx(25.0)


def test_failsafe_is_visible_in_heartbeat_and_statustext() -> None:
    args = [
        "--count",
        "1",
        "--base-port",
        "0",
        "--speedup",
        "5",
        "--param",
        "SIM_SP_TIMEOUT=2",
        "--param",
        "SIM_SP_HOLD=2",
    ]
    with running_sim(args, count=1) as sim, Gcs(sim.port(1)) as g:
        g.connect()
        hb = g.wait("HEARTBEAT", timeout_s=10, system_status=M.MAV_STATE_CRITICAL)
        assert hb.custom_mode == 15
        st = g.wait("STATUSTEXT", timeout_s=10)
        assert "GUIDED: no setpoint 2.0 s, holding course" in st.text
        hb = g.wait("HEARTBEAT", timeout_s=10, custom_mode=12)  # LOITER
        ack = g.command_long(1, M.MAV_CMD_DO_SET_MODE, 1, 15)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        g.wait("HEARTBEAT", timeout_s=10, custom_mode=15, system_status=M.MAV_STATE_ACTIVE)


def test_velocity_fast_path_and_reposition_as_command_int() -> None:
    args = ["--count", "1", "--base-port", "0", "--speedup", "5", "--param", "SIM_SP_TIMEOUT=0"]
    with running_sim(args, count=1) as sim, Gcs(sim.port(1)) as g:
        g.connect()
        mask = (
            M.POSITION_TARGET_TYPEMASK_X_IGNORE
            | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
            | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
            | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | M.POSITION_TARGET_TYPEMASK_AY_IGNORE
            | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
            | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        )
        # 20 m/s towards the south-west.
        vn = ve = -20.0 / math.sqrt(2)
        for _ in range(300):
            g.send(
                M.MAVLink_set_position_target_local_ned_message(
                    0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, 0, 0, 0, vn, ve, 0, 0, 0, 0, 0, 0
                )
            )
            m = g.wait("GLOBAL_POSITION_INT")
            if abs(m.hdg - 22500) < 30 and abs(math.hypot(m.vx, m.vy) - 2000) < 5:
                break
        assert m.hdg == pytest.approx(22500, abs=30)
        # DO_REPOSITION as COMMAND_INT: GUIDED towards the point.
        lat, lon = int(21.26e7), int(81.63e7)
        g.send(
            M.MAVLink_command_int_message(
                1,
                1,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                M.MAV_CMD_DO_REPOSITION,
                0,
                0,
                -1,
                0,
                0,
                0,
                lat,
                lon,
                0.0,
            )
        )
        ack = g.wait("COMMAND_ACK", command=M.MAV_CMD_DO_REPOSITION)
        assert ack.result == M.MAV_RESULT_ACCEPTED


def test_truth_and_tlog_are_written_and_readable(tmp_path: Path) -> None:
    truth, tlog = tmp_path / "run.truth", tmp_path / "run.tlog"
    args = [
        "--count",
        "2",
        "--base-port",
        "0",
        "--speedup",
        "10",
        "--duration",
        "5",
        "--truth",
        str(truth),
        "--tlog",
        str(tlog),
    ]
    with running_sim(args, count=2) as sim, Gcs(sim.port(1)) as g:
        g.connect()
        g.command_long(1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 28.0, 0)
        assert sim.proc.wait(timeout=30) == 0
    header, rec = read_truth(truth)
    assert header["tick_s"] == 0.02 and header["sysids"] == [1, 2]
    assert rec.size == 2 * 250
    assert rec["t_s"][-1] == pytest.approx(5.0)
    dump = subprocess.run(
        [
            sys.executable,
            "-m",
            "pymavlink.tools.mavlogdump",
            "--types",
            "COMMAND_ACK,HEARTBEAT",
            str(tlog),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    if dump.returncode != 0:  # older pymavlink: the script, not the module
        dump = subprocess.run(
            [
                str(Path(sys.executable).parent / "mavlogdump.py"),
                "--types",
                "COMMAND_ACK,HEARTBEAT",
                str(tlog),
            ],
            capture_output=True,
            text=True,
            check=False,
        )
    assert dump.returncode == 0, dump.stderr
    assert "COMMAND_ACK" in dump.stdout and "HEARTBEAT" in dump.stdout


def test_bad_input_exits_2_with_the_reason(tmp_path: Path) -> None:
    fleet = tmp_path / "fleet.yaml"
    fleet.write_text(
        "origin: {lat_deg: 21, lon_deg: 81, alt_m: 0}\nvehicles:\n  - {sysid: 1, east: 3}\n"
    )
    proc = subprocess.run(
        [sys.executable, "-m", "sim", "--fleet", str(fleet)],
        capture_output=True,
        text=True,
        check=False,
        timeout=30,
    )
    assert proc.returncode == 2
    assert f"{fleet}: vehicles[0]: unknown key(s) ['east']" in proc.stderr
    proc = subprocess.run(
        [sys.executable, "-m", "sim", "--out", "nowhere"],
        capture_output=True,
        text=True,
        check=False,
        timeout=30,
    )
    assert proc.returncode == 2 and "expected HOST:PORT" in proc.stderr
