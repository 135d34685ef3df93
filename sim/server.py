"""The simulator process: fleet, clock, UDP endpoints, logs, and the lockstep handshake.

Lockstep handshake (on standard MAVLink, for any ground station):

1. The simulator advances in frames of ``frame_s`` (whole ticks). After a frame's
   physics and telemetry it sends, from the first vehicle's endpoint, a TIMESYNC
   request ``tc1 = 0, ts1 = t_frame_ns`` (simulated time in nanoseconds).
2. The lockstep peer (sysid ``peer_sysid``, 255 by default) reads all telemetry up to
   that point, sends its commands for the frame, and then answers with a TIMESYNC
   ``tc1 = any non-zero value, ts1 = t_frame_ns`` to the same port.
3. On that answer the simulator reads every socket once more (on loopback, all that
   was sent before the answer has arrived), applies the commands and runs the next
   frame. Answers from other systems, or for another frame, are ignored; TIMESYNC
   requests from anybody are answered as usual.

The request is repeated every 0.5 s of wall time until answered. A peer silent for
``warn_s`` gets a warning on stderr every ``warn_s``; after ``timeout_s`` (once a peer
has answered at least once) the run stops with ``LockstepTimeout``, logs flushed.
"""

from __future__ import annotations

import contextlib
import selectors
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim.autopilot import Fleet, VehicleInit
from sim.clock import ClockMode, SimClock, cpu_process_s, wall_monotonic_s
from sim.geo import Origin
from sim.logs import TRUTH_DTYPE, TLog, TruthLog
from sim.mavlink_vehicle import FleetMavlink
from sim.network import Address, Endpoint, Received, TcpEndpoint, UdpEndpoint


class LockstepTimeout(RuntimeError):
    """The lockstep peer stopped answering."""


@dataclass
class SimConfig:
    vehicles: list[VehicleInit]
    origin: Origin
    tick_s: float = 0.02
    mode: ClockMode = ClockMode.REALTIME
    speedup: float = 1.0
    frame_s: float = 0.1
    host: str = "127.0.0.1"
    base_port: int = 5760
    port_step: int = 10
    single_port: bool = False
    tcp: bool = False
    arduplane: bool = False
    on_ground: bool = False
    outs: list[Address] = field(default_factory=list)
    telemetry_hz: float = 10.0
    params: dict[str, float] = field(default_factory=dict)
    truth_path: Path | None = None
    tlog_path: Path | None = None
    peer_sysid: int = 255
    warn_s: float = 2.0
    timeout_s: float = 30.0


class Simulator:
    def __init__(self, cfg: SimConfig, log: TextIO | None = None) -> None:
        self.cfg = cfg
        self.log = log or sys.stderr
        self.clock = SimClock(tick_s=cfg.tick_s, mode=cfg.mode, speedup=cfg.speedup)
        self.events: list[tuple[float, int, str]] = []
        self.fleet = Fleet(
            cfg.vehicles,
            cfg.params,
            on_event=self._on_event,
            unique_ids=cfg.single_port,
            arduplane=cfg.arduplane,
            on_ground=cfg.on_ground,
        )
        self.endpoints: list[Endpoint] = []
        self._endpoint_of: list[Endpoint] = []
        self.truth: TruthLog | None = None
        self.tlog: TLog | None = None
        self.packets_out = 0
        self.packets_in = 0
        self._closed = False
        try:
            self._open_endpoints()
            self.mav = FleetMavlink(
                self.fleet, cfg.origin, self.clock, self._send, telemetry_hz=cfg.telemetry_hz
            )
            if cfg.truth_path is not None:
                self.truth = TruthLog(
                    cfg.truth_path,
                    {
                        "tick_s": cfg.tick_s,
                        "origin": [cfg.origin.lat_deg, cfg.origin.lon_deg, cfg.origin.alt_m],
                        "sysids": self.fleet.sysids,
                    },
                )
            if cfg.tlog_path is not None:
                self.tlog = TLog(cfg.tlog_path)
        except BaseException:
            self.close()
            raise
        # Per endpoint: system id -> the indices of the vehicles it serves.
        self._served_by: dict[int, dict[int, list[int]]] = {}
        for ep in self.endpoints:
            table: dict[int, list[int]] = {}
            for i in ep.vehicles:
                table.setdefault(self.fleet.sysids[i], []).append(i)
            self._served_by[id(ep)] = table
        self._selector = selectors.DefaultSelector()
        self._registered: dict[int, set[Any]] = {}
        for ep in self.endpoints:
            self._sync(ep)
        n = self.fleet.count
        self._truth_rows = np.zeros(n, dtype=TRUTH_DTYPE)
        self._truth_rows["sysid"] = self.fleet.sysids
        self._answered_frame_ns = -1
        self._ever_answered = False
        self.cpu_s = 0.0

    # -- setup -------------------------------------------------------------------
    def _open_endpoints(self) -> None:
        cfg = self.cfg
        n = len(cfg.vehicles)
        kind = TcpEndpoint if cfg.tcp else UdpEndpoint
        if cfg.single_port:
            ep = kind((cfg.host, cfg.base_port), list(range(n)), list(cfg.outs))
            self.endpoints = [ep]
            self._endpoint_of = [ep] * n
        else:
            for i in range(n):
                port = 0 if cfg.base_port == 0 else cfg.base_port + cfg.port_step * i
                ep = kind((cfg.host, port), [i], list(cfg.outs))
                self.endpoints.append(ep)
                self._endpoint_of.append(ep)

    def connection_strings(self) -> list[tuple[int, str]]:
        """(sysid, what a pymavlink client passes to mavutil.mavlink_connection)."""
        scheme = "tcp" if self.cfg.tcp else "udpout"
        return [
            (sid, f"{scheme}:{self._endpoint_of[i].bind[0]}:{self._endpoint_of[i].port}")
            for i, sid in enumerate(self.fleet.sysids)
        ]

    # -- I/O -------------------------------------------------------------------------
    def _send(self, i: int, packets: list[bytes]) -> None:
        self._endpoint_of[i].send(b"".join(packets))
        self.packets_out += len(packets)
        if self.tlog is not None:
            stamp = self.clock.unix_time_us()
            for packet in packets:
                self.tlog.write(stamp, packet)

    def _on_event(self, i: int, text: str) -> None:
        sid = self.fleet.sysids[i]
        self.events.append((self.clock.t_s, sid, text))
        print(f"[sim t={self.clock.t_s:8.2f}s] vehicle {sid}: {text}", file=self.log, flush=True)
        if hasattr(self, "mav"):
            self.mav.statustext(i, text)

    def _sync(self, ep: Endpoint) -> None:
        """Keep the selector's sockets in step with the endpoint's (TCP clients come
        and go)."""
        now = set(ep.sockets())
        had = self._registered.setdefault(id(ep), set())
        for sock in had - now:
            with contextlib.suppress(KeyError, ValueError):
                self._selector.unregister(sock)
        for sock in now - had:
            self._selector.register(sock, selectors.EVENT_READ, (ep, sock))
        self._registered[id(ep)] = now

    def _handle(self, ep: Endpoint, rx: Received) -> None:
        self.packets_in += 1
        if self.tlog is not None:
            self.tlog.write(self.clock.unix_time_us(), rx.raw)
        msg = rx.msg
        if msg.get_type() == "TIMESYNC":
            self._timesync(ep, msg)
            return
        self.mav.handle(msg, self._served_by[id(ep)])

    def _timesync(self, ep: Endpoint, msg: Any) -> None:
        if msg.tc1 == 0:
            # A request: answer from the first vehicle this endpoint serves.
            i = ep.vehicles[0]
            now_ns = round(self.clock.t_s * 1e9)
            self.mav.send_msg(i, mavlink.MAVLink_timesync_message(now_ns, msg.ts1))
        elif msg.get_srcSystem() == self.cfg.peer_sysid:
            self._answered_frame_ns = int(msg.ts1)

    def poll(self, timeout_s: float) -> None:
        """Handle everything that arrives within ``timeout_s`` (0: what is there now)."""
        for key, _ in self._selector.select(timeout=max(timeout_s, 0.0)):
            ep, sock = key.data
            for rx in ep.readable(sock):
                self._handle(ep, rx)
            if isinstance(ep, TcpEndpoint):
                self._sync(ep)

    def drain(self) -> None:
        """Handle everything that has arrived (one readiness check for all sockets)."""
        while self._selector.select(timeout=0):
            self.poll(0.0)

    # -- the loop ----------------------------------------------------------------
    def _tick(self) -> None:
        t = self.clock.t_s
        self.fleet.step(t, self.cfg.tick_s)
        self.clock.advance()
        if self.truth is not None:
            st = self.fleet.state
            rows = self._truth_rows
            rows["t_s"] = self.clock.t_s
            rows["east_m"] = st.east_m
            rows["north_m"] = st.north_m
            rows["up_m"] = st.up_m
            rows["speed_m_s"] = st.speed_m_s
            rows["course_rad"] = st.course_rad
            rows["lat_accel_m_s2"] = st.lat_accel_m_s2
            rows["mode"] = self.fleet.mode
            rows["failsafe"] = self.fleet.failsafe
            self.truth.write(rows)
        self.mav.send_due()

    def _wait_for_peer(self) -> None:
        frame_ns = round(self.clock.t_s * 1e9)
        marker = mavlink.MAVLink_timesync_message(0, frame_ns)
        first = 0
        started = wall_monotonic_s()
        last_send = -1.0
        next_warn = started + self.cfg.warn_s
        while self._answered_frame_ns != frame_ns:
            now = wall_monotonic_s()
            if now - last_send >= 0.5:
                self.mav.send_msg(first, marker)
                last_send = now
            if now >= next_warn:
                silent = now - started
                who = "a lockstep peer" if not self._ever_answered else "the lockstep peer"
                print(
                    f"[sim t={self.clock.t_s:8.2f}s] lockstep: waiting {silent:.1f} s for "
                    f"{who} (sysid {self.cfg.peer_sysid}) to answer TIMESYNC ts1={frame_ns} "
                    f"on UDP port {self._endpoint_of[first].port}",
                    file=self.log,
                    flush=True,
                )
                next_warn = now + max(self.cfg.warn_s, 5.0 if not self._ever_answered else 0.0)
                if self._ever_answered and self.cfg.timeout_s > 0 and silent >= self.cfg.timeout_s:
                    raise LockstepTimeout(
                        f"lockstep peer sysid {self.cfg.peer_sysid} silent for {silent:.1f} s "
                        f"at t = {self.clock.t_s:.2f} s; stopping"
                    )
            self.poll(0.05)
        self._ever_answered = True
        self.drain()

    def run(
        self, duration_s: float | None = None, on_tick: Callable[[], None] | None = None
    ) -> None:
        """Run until ``duration_s`` of simulated time (None: until interrupted)."""
        cpu0 = cpu_process_s()
        self.clock.start()
        end_ticks = None if duration_s is None else self.clock.ticks_for(duration_s)
        frame = self.clock.ticks_for(self.cfg.frame_s)
        lockstep = self.cfg.mode is ClockMode.LOCKSTEP
        self.mav.send_due()
        try:
            while end_ticks is None or self.clock.ticks < end_ticks:
                if lockstep and self.clock.ticks % frame == 0:
                    self._wait_for_peer()
                else:
                    self.drain()
                self._tick()
                if on_tick is not None:
                    on_tick()
                deadline = self.clock.wall_deadline_s(self.clock.ticks)
                if deadline is not None:
                    while True:
                        left = deadline - wall_monotonic_s()
                        if left <= 0:
                            break
                        self.poll(left)
        finally:
            self.cpu_s += cpu_process_s() - cpu0
            self.flush()

    def flush(self) -> None:
        if self.truth is not None:
            self.truth.flush()
        if self.tlog is not None:
            self.tlog.flush()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.truth is not None:
            self.truth.close()
        if self.tlog is not None:
            self.tlog.close()
        for ep in self.endpoints:
            ep.close()
        if hasattr(self, "_selector"):
            self._selector.close()

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["LockstepTimeout", "SimConfig", "Simulator"]
