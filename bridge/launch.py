"""A scenario's simulator: its parameters derived once, and the ways to start it.

Used by ``loiter-sitl run`` (a ``python -m sim`` process, or the simulator in this
process), ``loiter-sitl sim --scenario`` and the tests, so every path flies the same
vehicle limits. This is the top layer: it may import both ``sim`` and ``bridge``.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from bridge.scenario import Scenario


def sim_params(sc: Scenario) -> dict[str, float]:
    """The simulated vehicles' parameters for a scenario: the corridor's speed limits,
    its cruise speed, the planner's acceleration and the bank the transit links need."""
    p = sc.design.params
    return {
        "AIRSPEED_MIN": p.speed_min_m_s,
        "AIRSPEED_MAX": p.speed_max_m_s,
        "AIRSPEED_CRUISE": p.main_lane_speed_m_s,
        "SIM_ACCEL_MAX": sc.planner.accel_m_s2,
        "ROLL_LIMIT_DEG": sc.bank_limit_deg,
    }


def sim_args(sc: Scenario, fleet_file: Path) -> list[str]:
    """``sim`` command-line arguments for a scenario's vehicles and parameters."""
    args = ["--fleet", str(fleet_file)]
    for name, value in sim_params(sc).items():
        args += ["--param", f"{name}={value!r}"]
    return args


FREE_RUN_SLACK_S = 60.0
"""How long a free-running simulator may outlive its scenario (the runner stops it)."""


def start_process(
    sc: Scenario,
    work: Path,
    *,
    frame_s: float,
    lockstep: bool,
    speedup: float | None,
    truth: Path,
    tlog: Path | None = None,
    single_port: bool = False,
    signing_key: Path | None = None,
) -> subprocess.Popen[str]:
    """``python -m sim`` for the scenario's simulated vehicles, on free UDP ports (or
    all on one, ``single_port``)."""
    fleet = work / "fleet.yaml"
    fleet.write_text(sc.fleet_yaml())
    args = [
        sys.executable,
        "-m",
        "sim",
        *sim_args(sc, fleet),
        "--base-port",
        "0",
        "--duration",
        # Lockstep, the simulator's time is the run's. Free-running the two clocks start
        # apart and the runner stops the simulator itself: this is only a backstop.
        f"{sc.duration_s + frame_s + (0.0 if lockstep else FREE_RUN_SLACK_S):g}",
        "--frame",
        f"{frame_s:g}",
        "--truth",
        str(truth),
    ]
    if lockstep:
        args.append("--lockstep")
    elif speedup is not None:
        args += ["--speedup", f"{speedup:g}"]
    if tlog is not None:
        args += ["--tlog", str(tlog)]
    if single_port:
        args.append("--single-port")
    if signing_key is not None:
        args += ["--signing-key", str(signing_key)]
    return subprocess.Popen(
        args,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )


def read_connections(proc: subprocess.Popen[str], count: int) -> dict[int, str]:
    """The ``vehicle N: CONNECTION`` lines a simulator process prints at start."""
    conns: dict[int, str] = {}
    assert proc.stdout is not None
    while len(conns) < count:
        line = proc.stdout.readline()
        if not line:
            err = (proc.stderr.read() if proc.stderr else "").strip()
            code = proc.wait()
            how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
            raise RuntimeError(f"the simulator did not start ({how})" + (f": {err}" if err else ""))
        m = re.match(r"vehicle (\d+): (\S+)", line)
        if m:
            conns[int(m.group(1))] = m.group(2)
    return conns
