"""A scenario's simulator: its parameters derived once, and the ways to start it.

Used by ``loiter-sitl run`` (a ``python -m sim`` process, or the simulator in this
process), ``loiter-sitl sim --scenario`` and the tests, so every path flies the same
vehicle limits. This is the top layer: it may import both ``sim`` and ``bridge``.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

from bridge.clock import WallClock
from bridge.scenario import AIRFRAMES, Scenario


def sim_params(sc: Scenario) -> dict[str, float]:
    """The simulated vehicles' parameters for a scenario: the corridor's speed limits,
    its cruise speed, the planner's acceleration and the bank the transit links need,
    then its airframe's (``AIRFRAMES``: the calibrated ArduPlane's own speed-change
    rate, top speed and turn response)."""
    p = sc.design.params
    return {
        "AIRSPEED_MIN": p.speed_min_m_s,
        "AIRSPEED_MAX": p.speed_max_m_s,
        "AIRSPEED_CRUISE": p.main_lane_speed_m_s,
        "SIM_ACCEL_MAX": sc.planner.accel_m_s2,
        "ROLL_LIMIT_DEG": sc.bank_limit_deg,
        **AIRFRAMES[sc.airframe],
    }


def sim_args(sc: Scenario, fleet_file: Path) -> list[str]:
    """``sim`` command-line arguments for a scenario's vehicles and parameters."""
    args = ["--fleet", str(fleet_file)]
    for name, value in sim_params(sc).items():
        args += ["--param", f"{name}={value!r}"]
    return args


SIM_LOG = "simulator.log"
"""The simulator's diagnostics, in the run's work folder (``start_process``)."""
LOG_TAIL_LINES = 20
"""How much of them a failed run shows."""

FREE_RUN_SLACK_S = 60.0
"""How long a free-running simulator may outlive its scenario (the runner stops it)."""


def start_process(
    sc: Scenario,
    work: Path,
    *,
    frame_s: float,
    lockstep: bool,
    speedup: float | None,
    truth: Path | None,
    tlog: Path | None = None,
    single_port: bool = False,
    signing_key: Path | None = None,
    stderr_path: Path | None = None,
    spin: bool = True,
    frame_datagrams: bool = False,
) -> subprocess.Popen[str]:
    """``python -m sim`` for the scenario's simulated vehicles, on free UDP ports (or
    all on one, ``single_port``). A scenario without an end (a service configuration)
    runs the simulator until it is stopped; ``truth`` None keeps no truth log;
    ``stderr_path`` (default ``work / SIM_LOG``) takes its diagnostics: a file, never a
    pipe, which a simulator fills in a run nobody reads it during (a write to a full
    pipe blocks it, and a lockstep run with it: 251 vehicles through three short
    blackouts write 97 kB, the pipe holds 64); ``spin`` False: its lockstep wait
    sleeps at once (``SimConfig.spin``); ``frame_datagrams``: in lockstep each frame's
    telemetry leaves with its marker (``SimConfig.frame_datagrams``)."""
    fleet = work / "fleet.yaml"
    fleet.write_text(sc.fleet_yaml())
    args = [sys.executable, "-m", "sim", *sim_args(sc, fleet), "--base-port", "0"]
    if math.isfinite(sc.duration_s):
        # Lockstep, the simulator's time is the run's. Free-running the two clocks start
        # apart and the runner stops the simulator itself: this is only a backstop.
        end = sc.duration_s + frame_s + (0.0 if lockstep else FREE_RUN_SLACK_S)
        args += ["--duration", f"{end:g}"]
    args += ["--frame", f"{frame_s:g}"]
    if truth is not None:
        args += ["--truth", str(truth)]
    if lockstep:
        args.append("--lockstep")
        if not spin:
            args.append("--no-spin")
        if frame_datagrams:
            args.append("--frame-datagrams")
    elif speedup is not None:
        args += ["--speedup", f"{speedup:g}"]
    if tlog is not None:
        args += ["--tlog", str(tlog)]
    if single_port:
        args.append("--single-port")
    if signing_key is not None:
        args += ["--signing-key", str(signing_key)]
    err = (stderr_path or work / SIM_LOG).open("w")
    try:
        return subprocess.Popen(
            args,
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
            # Linux sends the signal when the starting *thread* ends: main thread only.
            preexec_fn=_die_with_parent
            if sys.platform.startswith("linux")
            and threading.current_thread() is threading.main_thread()
            else None,
        )
    finally:
        err.close()  # the child has its own copy


def _die_with_parent() -> None:
    """In the child, before exec: SIGTERM when the process that started it dies (a
    service or run killed outright leaves no simulator behind). Linux only."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    pr_set_pdeathsig = 1
    libc.prctl(pr_set_pdeathsig, signal.SIGTERM)


def log_tail(path: Path, lines: int = LOG_TAIL_LINES) -> str:
    """The last ``lines`` lines of a simulator's diagnostics (``start_process``), one
    string; empty when there are none (or no file)."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    return "\n".join(text.strip().splitlines()[-lines:])


def read_connections(
    proc: subprocess.Popen[str], count: int, stderr_path: Path | None = None
) -> dict[int, str]:
    """The ``vehicle N: CONNECTION`` lines a simulator process prints at start; one
    that exits first raises, with the end of its diagnostics (``stderr_path``)."""
    conns: dict[int, str] = {}
    assert proc.stdout is not None
    while len(conns) < count:
        line = proc.stdout.readline()
        if not line:
            code = proc.wait()
            err = log_tail(stderr_path) if stderr_path is not None else ""
            how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
            raise RuntimeError(f"the simulator did not start ({how})" + (f": {err}" if err else ""))
        m = re.match(r"vehicle (\d+): (\S+)", line)
        if m:
            conns[int(m.group(1))] = m.group(2)
    return conns


STOP_WAIT_S = 10.0
"""A simulator that has not exited this long after SIGINT is killed."""


def stop_process(proc: subprocess.Popen[str]) -> tuple[int, float]:
    """Stop the simulator; its exit code and CPU seconds. One that does not stop on
    SIGINT within ``STOP_WAIT_S`` is killed (SIGKILL), so a run never hangs on it."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    clock = WallClock()
    deadline = clock.monotonic_s() + STOP_WAIT_S
    try:
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid != 0:
                break
            if clock.monotonic_s() >= deadline:
                proc.kill()
                _, status, usage = os.wait4(proc.pid, 0)
                break
            clock.sleep_until(clock.monotonic_s() + 0.02)
        code = os.waitstatus_to_exitcode(status)
        proc.returncode = code
        cpu = usage.ru_utime + usage.ru_stime
    except ChildProcessError:
        code, cpu = proc.wait(), 0.0
    for stream in (proc.stdout, proc.stderr):
        if stream is not None:
            stream.close()
    return code, cpu
