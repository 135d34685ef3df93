"""The operator service's thin loop: the simulator process for the configured simulated
vehicles, the MAVLink station for all of them (external ones too), and the operator
desk, with the station's guidance steps in a thread of their own.

The HTTP side (``bridge.serve.app``) only calls ``desk`` commands and reads ``view``
state, both under the step lock, so a command never sees half a step. Everything the
station records (events, decisions, refusals) is written to the audit log after each
step and dropped from memory: the service can run for days.
"""

from __future__ import annotations

import math
import os
import secrets
import subprocess
import tempfile
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from bridge.launch import SIM_LOG, read_connections, start_process, stop_process
from bridge.runner import open_forwards, open_transports
from bridge.scenario import Scenario
from bridge.serve.audit import AuditLog
from bridge.serve.desk import OperatorDesk
from bridge.serve.view import FleetView, corridor_view
from bridge.station import MavlinkStation, ServiceAbort


@dataclass
class ServiceOptions:
    speedup: float = 1.0
    frame_s: float = 0.1
    audit_path: Path = Path("audit.jsonl")
    out: tuple[str, ...] = ()
    """Forward every vehicle's frames to these UDP addresses (``--out``)."""
    truth_path: Path | None = None
    """Keep the simulator's truth log there (tests check separation on it); none by
    default, as it grows with the run."""


class Service:
    """Start with ``start()``, stop with ``stop()`` (idempotent; releases the external
    vehicles, stops the simulator, closes the audit log)."""

    def __init__(self, sc: Scenario, opts: ServiceOptions, log: TextIO) -> None:
        if math.isfinite(sc.duration_s):
            raise ValueError("a service runs until stopped: load its configuration as a service")
        self.sc = sc
        self.opts = opts
        self.log = log
        self.audit = AuditLog(opts.audit_path)
        self.lock = threading.RLock()
        self._work = tempfile.TemporaryDirectory(prefix="loiter-serve-")
        self.proc: subprocess.Popen[str] | None = None
        self.gcs: MavlinkStation | None = None
        self.desk: OperatorDesk | None = None
        self.view: FleetView | None = None
        self.corridor = corridor_view(sc)
        self._thread: threading.Thread | None = None
        self._stopping = threading.Event()
        self.stopped_reason: str | None = None
        """Why the loop ended by itself (the simulator exited, the service failed)."""
        self._stopped = False
        self.on_stopped: Callable[[], None] | None = None
        """Called (from the guidance thread) when the loop ends by itself."""

    # -- life cycle ----------------------------------------------------------------------
    def start(self) -> None:
        sc, opts = self.sc, self.opts
        work = Path(self._work.name)
        self.audit.write(
            "service_started",
            {
                "config": str(sc.path) if sc.path else sc.name,
                "vehicles": [v.id for v in sc.vehicles],
                "speedup": opts.speedup,
            },
        )
        conns: dict[int, str] = {}
        if sc.simulated:
            self.proc = start_process(
                sc,
                work,
                frame_s=opts.frame_s,
                lockstep=False,
                speedup=opts.speedup,
                truth=opts.truth_path,
                stderr_path=work / SIM_LOG,
            )
            conns = read_connections(self.proc, len(sc.simulated), work / SIM_LOG)
        conns.update({v.id: v.connection for v in sc.external if v.connection})
        # An external TCP vehicle may come up later, or restart: wait for it.
        transports = open_transports(conns, frozenset(v.id for v in sc.external))
        gcs = MavlinkStation(
            sc,
            transports,
            frame_s=opts.frame_s,
            lockstep=False,
            speedup=opts.speedup,
            log=self.log,
            trim_telemetry=False,
            forward=open_forwards(opts.out),
        )
        gcs.station.keep_history = False
        gcs.step_lock = self.lock
        gcs.on_step = self._after_step
        self.gcs = gcs
        self.desk = OperatorDesk(gcs.station, self.audit, self.lock)
        self.view = FleetView(gcs.station)
        self._thread = threading.Thread(target=self._loop, name="guidance", daemon=True)
        self._thread.start()

    def _alive(self) -> bool:
        if self._stopping.is_set():
            return False
        if self.proc is not None and self.proc.poll() is not None:
            self.stopped_reason = (
                f"the simulator process exited (code {self.proc.returncode}); the service "
                f"stopped guiding"
            )
            return False
        return True

    def _loop(self) -> None:
        assert self.gcs is not None
        try:
            self.gcs.run(math.inf, self._alive)
        except ServiceAbort as exc:
            self.stopped_reason = str(exc)
        except Exception as exc:
            self.stopped_reason = f"the guidance loop failed: {type(exc).__name__}: {exc}"
        if self.stopped_reason is not None:
            self.audit.write(
                "service_failed", {"t_s": round(self.t_s, 3), "reason": self.stopped_reason}
            )
            print(f"loiter-sitl serve: {self.stopped_reason}", file=self.log, flush=True)
            if self.on_stopped is not None:
                self.on_stopped()

    def _after_step(self) -> None:
        """Under the step lock: the step's records to the audit log and the view."""
        assert self.gcs is not None and self.view is not None
        report = self.gcs.station.report
        for e in report.events:
            row = e.to_json()
            self.audit.write("event", row)
            self.view.record("event", row)
        for d in report.decisions:
            row = d.to_json()
            self.audit.write("decision", row)
            self.view.record("decision", row)
        for r in report.refusals:
            self.audit.write(
                "refusal", {"t_s": round(r.t_s, 3), "vehicle": r.vehicle, "text": str(r)}
            )
        report.events.clear()
        report.decisions.clear()
        report.refusals.clear()

    def record_answer(self, answer: dict[str, Any]) -> None:
        """A command's answer on the page's timeline (the desk audited it already)."""
        if self.view is not None:
            with self.lock:
                self.view.record("command", answer)

    @property
    def t_s(self) -> float:
        return self.gcs.station.t if self.gcs is not None else 0.0

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def state(self) -> dict[str, Any]:
        assert self.view is not None
        with self.lock:
            out = self.view.state()
        out["running"] = self.running
        out["stopped_reason"] = self.stopped_reason
        return out

    def events_since(self, seq: int) -> list[dict[str, Any]]:
        assert self.view is not None
        with self.lock:
            return [e for e in self.view.events if e["seq"] > seq]

    def alerts(self) -> list[dict[str, Any]]:
        assert self.view is not None
        with self.lock:
            return list(self.view.alerts)

    def stop(self, why: str = "stopped") -> None:
        if self._stopped:
            return
        self._stopped = True
        self._stopping.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        try:
            if self.gcs is not None:
                self.gcs.close()  # releases the external vehicles first
                self._after_step()
        finally:
            if self.proc is not None:
                code, _ = stop_process(self.proc)
                self.audit.write("simulator_stopped", {"exit_code": code})
            self.audit.write("service_stopped", {"t_s": round(self.t_s, 3), "why": why})
            self.audit.close()
            self._work.cleanup()


TOKEN_MIN_CHARS = 16


def read_or_make_token(path: Path) -> tuple[str, bool]:
    """The bearer token in ``path`` (its first line), or a new one written there (mode
    600) when the file does not exist; and whether it was made."""
    if path.exists():
        text = path.read_text().strip()
        token = text.splitlines()[0].strip() if text else ""
        if len(token) < TOKEN_MIN_CHARS:
            raise ValueError(
                f"{path}: expected a token of at least {TOKEN_MIN_CHARS} characters on its "
                f"first line, got {len(token)}"
            )
        return token, False
    token = secrets.token_urlsafe(24)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    return token, True
