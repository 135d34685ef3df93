"""The simulator's ArduPlane-compatible profile over TCP, and the takeoff helper."""

from __future__ import annotations

import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.links import Link
from tests.simproc import running_sim

pytestmark = pytest.mark.slow


def _recv(link: Link, kind: str, timeout_s: float = 10.0, **match: object) -> object:
    import select
    import time

    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        select.select(link.transport.sockets(), [], [], 0.05)
        for msg in link.receive():
            if msg.get_type() == kind and all(getattr(msg, k) == v for k, v in match.items()):
                return msg
    raise TimeoutError(f"no {kind} {match}")


def test_takeoff_helper_from_boot_to_guided_over_tcp() -> None:
    args = [
        "--count",
        "1",
        "--tcp",
        "--base-port",
        "0",
        "--on-ground",
        "--speedup",
        "4",
        "--param",
        "SIM_EKF_DELAY=20",
    ]
    with running_sim(args, count=1) as sim:
        conn = sim.connections[1]
        assert conn.startswith("tcp:")
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "bridge.cli",
                "takeoff",
                conn,
                "--alt",
                "40",
                "--param",
                "AIRSPEED_MAX=36",
                "--param",
                "ROLL_LIMIT_DEG=65",
            ],
            capture_output=True,
            text=True,
            check=False,
            timeout=120,
        )
    out = proc.stdout
    assert proc.returncode == 0, out + proc.stderr
    assert "Arm: waiting for EKF to be ready" in out  # refused until the EKF is ready
    assert "arm: MAV_RESULT_FAILED" in out and "arm: MAV_RESULT_ACCEPTED" in out
    assert "AIRSPEED_MAX = 36" in out and "ROLL_LIMIT_DEG = 65" in out
    assert "Takeoff complete at 40 m" in out
    assert "is flying in GUIDED at" in out


def test_arduplane_profile_circles_in_guided_and_refuses_what_arduplane_refuses() -> None:
    args = ["--count", "1", "--tcp", "--base-port", "0", "--profile", "arduplane", "--speedup", "4"]
    with running_sim(args, count=1) as sim:
        link = Link(sim.connections[1])
        try:
            link.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, 8, 0, 0, 0, 3))
            hb = _recv(link, "HEARTBEAT", custom_mode=15)
            assert hb is not None
            # Circling in GUIDED: a turn at the loiter radius, no failsafe mode change.
            att = _recv(link, "ATTITUDE")
            assert abs(att.roll) > 0.2  # type: ignore[attr-defined]
            link.send(
                M.MAVLink_command_long_message(
                    1, 1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 1, 20, 0, 0, 0, 0, 0
                )
            )
            ack = _recv(link, "COMMAND_ACK", command=M.MAV_CMD_GUIDED_CHANGE_SPEED)
            assert ack.result == M.MAV_RESULT_DENIED  # type: ignore[attr-defined]
            link.send(
                M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 12, 0, 0, 0, 0, 0)
            )
            _recv(link, "HEARTBEAT", custom_mode=12)
            link.send(
                M.MAVLink_command_long_message(
                    1, 1, M.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 0, 90, 5, 0, 0, 0, 0
                )
            )
            ack = _recv(link, "COMMAND_ACK", command=M.MAV_CMD_GUIDED_CHANGE_HEADING)
            assert ack.result == M.MAV_RESULT_FAILED  # type: ignore[attr-defined]
        finally:
            link.close()
