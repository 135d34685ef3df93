"""MAVProxy in daemon mode against the simulator over real UDP."""

from __future__ import annotations

import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.mavclient import Gcs
from tests.simproc import running_sim

pytestmark = pytest.mark.slow


def mavproxy() -> str:
    exe = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    if not Path(exe).exists():
        pytest.fail("mavproxy.py is not installed: .ci/run installs it (pip install --no-deps)")
    return exe


def start_mavproxy(port: int, state_dir: Path, cmd: str) -> subprocess.Popen[str]:
    """MAVProxy in daemon mode on a vehicle's UDP port, running ``cmd`` at start."""
    return subprocess.Popen(
        [
            mavproxy(),
            f"--master=udpout:127.0.0.1:{port}",
            "--daemon",
            f"--state-basedir={state_dir}",
            f"--cmd={cmd}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def test_mavproxy_connects_reports_mode_and_setspeed_changes_speed(tmp_path: Path) -> None:
    args = ["--count", "1", "--base-port", "0", "--param", "SIM_SP_TIMEOUT=0"]
    with running_sim(args, count=1) as sim:
        # The simulator's failsafe is off (SIM_SP_TIMEOUT=0): it holds 25 m/s until told.
        port = sim.port(1)
        proc = start_mavproxy(port, tmp_path, "repeat add 2 setspeed 21")
        try:
            with Gcs(port) as gcs:
                gcs.connect()
                hud = None
                # MAVProxy's first start in a new environment compiles its modules.
                deadline = time.monotonic() + 90
                while time.monotonic() < deadline and proc.poll() is None:
                    hud = gcs.wait("VFR_HUD", timeout_s=10, fresh=True)
                    if abs(hud.airspeed - 21.0) < 0.01:
                        break
                if proc.poll() is not None:
                    pytest.fail(
                        f"mavproxy.py exited with {proc.returncode}: "
                        f"{proc.communicate()[0][-2000:]}"
                    )
                assert hud is not None and hud.airspeed == pytest.approx(21.0, abs=0.01)
        finally:
            proc.terminate()
            out, _ = proc.communicate(timeout=20)
    assert "Detected vehicle 1:1" in out
    assert "Mode GUIDED" in out
    assert "DO_CHANGE_SPEED: ACCEPTED" in out
    assert "fence breach" not in out


def test_run_out_forwards_the_fleet_to_mavproxy(tmp_path: Path) -> None:
    """``loiter-sitl run --out udp:HOST:PORT``: MAVProxy listening there sees every
    vehicle of the scenario (as QGroundControl would on 14550)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [mavproxy(), f"--master=udpin:127.0.0.1:{port}", "--daemon",
         f"--state-basedir={tmp_path}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )  # fmt: skip
    try:
        time.sleep(3.0)  # MAVProxy listening
        run = subprocess.run(
            [sys.executable, "-m", "bridge.cli", "run", "scenarios/paper_case1.yaml",
             "--speedup", "2", "--out", f"udp:127.0.0.1:{port}"],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=Path(__file__).resolve().parent.parent,
        )  # fmt: skip
        assert run.returncode == 0, run.stdout + run.stderr
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
    seen = {int(m) for m in re.findall(r"Detected vehicle (\d+):1", out)}
    assert seen == set(range(1, 8)), out[-2000:]
