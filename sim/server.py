"""The simulator process: fleet, clock, UDP endpoints, logs, and the lockstep handshake.

Lockstep handshake (on standard MAVLink, for any ground station):

1. The simulator advances in frames of ``frame_s`` (whole ticks). After a frame's
   physics and telemetry it sends, from the first vehicle's endpoint, a TIMESYNC
   request ``tc1 = 0, ts1 = t_frame_ns`` (simulated time in nanoseconds).
2. The lockstep peer (sysid ``peer_sysid``, 255 by default) reads all telemetry up to
   that point, sends its commands for the frame, and then answers with a TIMESYNC
   ``tc1 = any non-zero value, ts1 = t_frame_ns`` to the same port.
3. The simulator sleeps on the first vehicle's endpoint only (one wake-up a frame;
   the other ports are read at least every 0.5 s meanwhile). On the answer it reads
   every socket once more (on loopback, all that was sent before the answer has
   arrived), applies the commands and runs the next frame. Answers from other
   systems, or for another frame, are ignored; TIMESYNC requests from anybody are
   answered as usual.

The request is repeated every 0.5 s of wall time until answered. A peer silent for
``warn_s`` gets a warning on stderr every ``warn_s``; after ``timeout_s`` (once a peer
has answered at least once) the run stops with ``LockstepTimeout``, logs flushed.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import accumulate
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from mavcodec import Rows, scan
from mavcodec.signing import Signer, SigningKey, Verifier
from sim.autopilot import Fleet, VehicleInit
from sim.clock import ClockMode, SimClock, WallClock, WallSource, cpu_process_s
from sim.geo import Origin
from sim.kernels import frame_ticks, warm_up
from sim.logs import TRUTH_DTYPE, TLog, TruthLog
from sim.mavlink_vehicle import COMMAND_LONG_ID, DirectSink, FleetMavlink
from sim.network import Port, Received, ReceivedRows
from transport import DATAGRAM_BYTES, LOCKSTEP_SPIN_S, Address, Poller, coalesce
from units.compiled import closest_pair

DRAIN_ROUNDS = 4
"""Reads of every port per drain (each read at most the transport's READ_LIMIT)."""
SETPOINT_ROWS_MIN = 8
"""Runs of this many guided setpoints and more are handled in one compiled pass
(``FleetMavlink.setpoint_rows``); shorter ones a command at a time, which costs less
than the pass's set-up (about 8 us a command against some 30 us a run and 1 us a
command, this machine, outside the loop)."""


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
    closest_until_s: float | None = None
    """Keep the truth's closest approach of any two vehicles, tick by tick, up to this
    time (``Simulator.closest``): what a truth log would give, without one."""
    tlog_path: Path | None = None
    peer_sysid: int = 255
    warn_s: float = 2.0
    timeout_s: float = 30.0
    signing_key: SigningKey | None = None
    """MAVLink 2 signing: every port signs what it sends and takes only frames signed
    with this key (unsigned, wrongly signed and replayed frames are dropped, counted)."""
    spin: bool = True
    """Lockstep: the wait for the peer's answer spins before it sleeps
    (``transport.poller.LOCKSTEP_SPIN_S``, adaptive; False: it sleeps at once)."""
    frame_datagrams: bool = False
    """Lockstep: what a port sends in a frame (the ACKs, each tick's telemetry) is held
    until it fills a datagram (``transport.DATAGRAM_BYTES``), which leaves at once, and
    the rest leaves with the frame's marker: a frame of Case 1 is one datagram, not
    six; a frame of 251 vehicles on one port still leaves tick by tick, as it fills,
    so the station reads the first while the simulator sends the rest. For a clean
    link: on a lossy one a datagram lost would take a frame's telemetry, and the
    marker, with it (the runner sets it without ``--faults``)."""


class Simulator:
    """The fleet behind its ports. ``ports`` are passed in (``sim.network.open_ports``
    for UDP or TCP, loopback ends in one process); ``wall`` is the clock it paces and
    times out by (the wall clock, or a stepped one)."""

    def __init__(
        self,
        cfg: SimConfig,
        ports: list[Port],
        log: TextIO | None = None,
        wall: WallSource | None = None,
        direct: DirectSink | None = None,
    ) -> None:
        """``direct``: hand every message to a ground station in this process instead
        of packing it for the ports (which may then be empty)."""
        self.cfg = cfg
        self.log = log or sys.stderr
        self.clock = SimClock(
            tick_s=cfg.tick_s, mode=cfg.mode, speedup=cfg.speedup, wall=wall or WallClock()
        )
        self.ports = ports
        self.events: list[tuple[float, int, str]] = []
        self.fleet = Fleet(
            cfg.vehicles,
            cfg.params,
            on_event=self._on_event,
            unique_ids=cfg.single_port,
            arduplane=cfg.arduplane,
            on_ground=cfg.on_ground,
        )
        self._port_of: list[Port] = [ports[0]] * len(cfg.vehicles) if ports else []
        for port in ports:
            for i in port.vehicles:
                self._port_of[i] = port
        self.truth: TruthLog | None = None
        self._truth_kept: list[tuple[np.ndarray, ...]] = []
        """Batched ticks' truth rows not yet written (``_write_kept_truth``)."""
        self.closest: tuple[float, float, int, int] | None = None
        """(metres, t_s, sysid, sysid) of the closest approach so far (``closest_until_s``)."""
        self._plain_rows: list[np.ndarray] = []
        """The vehicles due a fix at each of the ticks ``_plain_ticks`` found plain."""
        self._plain_heartbeats: list[np.ndarray] = []
        """And those due a HEARTBEAT."""
        self.tlog: TLog | None = None
        self.packets_out = 0
        self.packets_in = 0
        self._held: dict[int, tuple[Port, list[bytes]]] | None = None
        """Per port, the packets ``_send_due`` is collecting (None: send at once)."""
        self._hold_depth = 0
        """``_hold`` calls not yet released: held packets leave at the outermost
        ``_release`` (the frame's, with ``frame_datagrams``)."""
        self._framed = False
        """Whether each frame's datagrams are held for its marker (``frame_datagrams``,
        in lockstep behind ports: from ``begin`` on)."""
        self.datagrams_out = 0
        """Datagrams of telemetry sent (``_send_due``)."""
        self.bad_messages = 0
        """Messages whose handling raised (logged, dropped, never fatal)."""
        self._bad_kinds: set[tuple[str, str]] = set()
        self._closed = False
        warm_up()  # the compiled tick ready before the clock starts
        if ports:
            scan.load_kernels()  # and the scan of a fleet's datagram of commands
        try:
            self.mav = FleetMavlink(
                self.fleet,
                cfg.origin,
                self.clock,
                self._send,
                telemetry_hz=cfg.telemetry_hz,
                direct=direct,
                send_each=self._send_each,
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
        if cfg.signing_key is not None:
            for port in ports:
                port.signer = Signer(cfg.signing_key, self.clock.wall.unix_s)
                port.verifier = Verifier(cfg.signing_key, self.clock.wall.unix_s)
        # Per port: system id -> the indices of the vehicles it serves.
        self._served_by: dict[int, dict[int, list[int]]] = {}
        for port in ports:
            table: dict[int, list[int]] = {}
            for i in port.vehicles:
                table.setdefault(self.fleet.sysids[i], []).append(i)
            self._served_by[id(port)] = table
        self._poller = Poller(self.clock.wall)
        spin = LOCKSTEP_SPIN_S if cfg.spin and cfg.mode is ClockMode.LOCKSTEP else 0.0
        self._marker_poller = Poller(self.clock.wall, spin_s=spin)
        """Only the first vehicle's port: where lockstep answers arrive."""
        if ports:
            self._marker_poller.add(self._port_of[0].transport)
        self._port_by_transport = {id(p.transport): p for p in ports}
        for port in ports:
            self._poller.add(port.transport)
        n = self.fleet.count
        self._truth_rows = np.zeros(n, dtype=TRUTH_DTYPE)
        self._truth_rows["sysid"] = self.fleet.sysids
        self._answered_frame_ns = -1
        self._ever_answered = False
        self.cpu_s = 0.0

    def connection_strings(self) -> list[tuple[int, str]]:
        """(sysid, what a pymavlink client passes to mavutil.mavlink_connection)."""
        return [(sid, self._port_of[i].transport.name) for i, sid in enumerate(self.fleet.sysids)]

    # -- I/O -------------------------------------------------------------------------
    def _send(self, i: int, packets: list[bytes], stamp_us: int | None = None) -> None:
        """Send (or hold, ``_hold``) vehicle ``i``'s packets on its port; the telemetry
        log stamps them ``stamp_us`` (default: now, simulated)."""
        port = self._port_of[i]
        if self._held is None:
            port.send(b"".join(packets))
        else:
            self._keep(port, packets)
        self.packets_out += len(packets)
        if self.tlog is not None:
            stamp = self.clock.unix_time_us() if stamp_us is None else stamp_us
            for packet in packets:
                self.tlog.write(stamp, packet)

    def _send_each(self, idx: list[int], packets: list[bytes]) -> None:
        """``_send`` of each vehicle's packet in turn; held and all on one port (a
        read's ACKs to a fleet on one port), as one run (``_send_run``): the same
        datagrams."""
        if not idx:
            return
        port_of = self._port_of
        port = port_of[idx[0]]
        if self._held is None or self.tlog is not None or any(port_of[i] is not port for i in idx):
            for i, packet in zip(idx, packets, strict=True):
                self._send(i, [packet])
            return
        self._send_run(port, packets)  # (within the read's hold: released with it)

    def _send_run(self, port: Port, packets: list[bytes]) -> None:
        """Packets of several vehicles on ``port``, in order, as ``_send`` of each
        vehicle's in turn between ``_hold`` and ``_release`` sends them (no telemetry
        log: nothing to stamp)."""
        assert self.tlog is None
        self._hold()
        self._keep(port, packets)
        self.packets_out += len(packets)
        self._release()

    def _keep(self, port: Port, packets: list[bytes]) -> None:
        """Hold ``packets`` for ``port`` after what it holds; within a frame's hold
        (``frame_datagrams``) the port's full datagrams leave at once, what does not
        fill one stays held."""
        assert self._held is not None
        kept = self._held.get(id(port))
        if kept is None:
            kept = self._held[id(port)] = (port, [])
        kept[1].extend(packets)
        if self._framed and sum(map(len, kept[1])) > DATAGRAM_BYTES:
            *full, rest = coalesce(kept[1])
            for datagram in full:
                port.send(datagram)
                self.datagrams_out += 1
            kept[1][:] = [rest]

    def _send_due(self) -> None:
        """The telemetry due at this tick: each port's packets, of every vehicle it
        serves, in order and in as few datagrams as ``transport.coalesce`` fits them
        in (a fleet on one port: one or a few datagrams a tick, not one per vehicle).
        The answers to what a port reads (ACKs, parameters) leave together once that
        read is handled (``poll``, ``drain``); anything else (STATUSTEXT) at once."""
        self._sending(self.mav.send_due)

    def _sending(self, *sends: Callable[[], int]) -> None:
        """Call ``sends`` in turn; behind ports, what they send leaves together, each
        port's packets coalesced (``_hold``); in process the messages go to the station
        unpacked."""
        if not self.ports:
            for send in sends:
                send()
            return
        self._hold()
        try:
            for send in sends:
                send()
        finally:
            self._release()

    def _handle_read(self, port: Port) -> bool:
        """Handle what a port has; the answers to each datagram (its COMMAND_ACKs) leave
        together once it is handled, coalesced (a datagram of 30 commands: one of 30
        ACKs). Answers to different datagrams never share one: a copy of a command
        sent apart on a lossy link has its ACK sent apart too. Whether anything came."""
        got = False
        datagram = -1
        held = False
        # A station's commands to a fleet on one port come as rows (not with a telemetry
        # log, which keeps each frame's bytes).
        items = port.receive() if self.tlog is not None else port.receive_items(COMMAND_LONG_ID)
        try:
            for rx in items:
                got = True
                if rx.datagram != datagram:
                    if held:
                        # Not held any more even if the release is cut short (a stop
                        # mid-send): the ``finally`` must not release it twice.
                        held = False
                        self._release()
                    self._hold()
                    held, datagram = True, rx.datagram
                if type(rx) is ReceivedRows:
                    self._handle_rows(port, rx.rows)
                else:
                    assert isinstance(rx, Received)
                    self._handle(port, rx)
        finally:
            if held:
                self._release()
        return got

    def _hold(self) -> None:
        """Keep what is sent (``_send``) until the matching ``_release``, by port; held
        within a hold (the frame's), until the outermost one's."""
        if self._held is None:
            self._held = {}
        self._hold_depth += 1

    def _release(self) -> None:
        """At the outermost hold's end, send what was kept: each port's packets in
        order, in as few datagrams as fit (``transport.coalesce``)."""
        assert self._hold_depth > 0, "not holding"
        self._hold_depth -= 1
        if self._hold_depth:
            return
        held, self._held = self._held or {}, None
        for port, packets in held.values():
            for datagram in coalesce(packets):
                port.send(datagram)
                self.datagrams_out += 1

    def _on_event(self, i: int, text: str) -> None:
        sid = self.fleet.sysids[i]
        self.events.append((self.clock.t_s, sid, text))
        print(f"[sim t={self.clock.t_s:8.2f}s] vehicle {sid}: {text}", file=self.log, flush=True)
        if hasattr(self, "mav"):
            self.mav.statustext(i, text)

    def _handle(self, port: Port, rx: Received) -> None:
        self.packets_in += 1
        if self.tlog is not None:
            self.tlog.write(self.clock.unix_time_us(), rx.raw)
        msg = rx.msg
        try:
            if msg.get_type() == "TIMESYNC":
                self._timesync(port, msg)
                return
            self.mav.handle(msg, self._served_by[id(port)])
        except Exception as exc:  # one bad message never stops the simulator
            self._bad_message(msg.get_type(), msg.get_srcSystem(), port, exc)

    def _bad_message(self, kind_name: str, sysid: int, port: Port, exc: Exception) -> None:
        self.bad_messages += 1
        kind = (kind_name, type(exc).__name__)
        if kind not in self._bad_kinds:  # logged once per kind, all counted
            self._bad_kinds.add(kind)
            print(
                f"[sim t={self.clock.t_s:8.2f}s] dropped {kind_name} from system "
                f"{sysid} on {port.transport.name}: "
                f"{type(exc).__name__}: {exc} ({self.bad_messages} dropped so far; "
                "said once per message and error)",
                file=self.log,
                flush=True,
            )

    def _handle_rows(self, port: Port, rows: Rows) -> None:
        """``_handle`` for each command of a run of COMMAND_LONGs, in order; a long run
        of guided setpoints, each for one vehicle, at once (``setpoint_rows``)."""
        served = self._served_by[id(port)]
        mav = self.mav
        n = len(rows.sysids)
        if n >= SETPOINT_ROWS_MIN and mav.setpoint_rows(rows, served):
            self.packets_in += n
            return
        for fields, sysid, compid, seq in zip(
            mav.command_rows(rows), rows.sysids, rows.compids, rows.seqs, strict=True
        ):
            self.packets_in += 1
            try:
                mav.handle_command_row(fields, sysid, compid, seq, served)
            except Exception as exc:  # one bad message never stops the simulator
                self._bad_message("COMMAND_LONG", sysid, port, exc)

    def _timesync(self, port: Port, msg: Any) -> None:
        if msg.tc1 == 0:
            # A request: answer from the first vehicle this port serves.
            i = port.vehicles[0]
            now_ns = round(self.clock.t_s * 1e9)
            self.mav.timesync(i, now_ns, msg.ts1)
        elif msg.get_srcSystem() == self.cfg.peer_sysid:
            self._answered_frame_ns = int(msg.ts1)

    def poll(self, deadline_s: float) -> None:
        """Handle everything that arrives until wall time ``deadline_s`` (on the injected
        clock; a past deadline: what is there now)."""
        for transport in self._poller.wait(deadline_s):
            self._handle_read(self._port_by_transport[id(transport)])

    def drain(self) -> None:
        """Handle what has arrived: at most ``DRAIN_ROUNDS`` reads of each port, so a
        flood slows the simulator down but cannot stop its clock."""
        if not self.ports:
            return
        for _ in range(DRAIN_ROUNDS):
            ready = self._poller.wait(-1.0)
            if not ready:
                return
            got = False
            for transport in ready:
                got = self._handle_read(self._port_by_transport[id(transport)]) or got
            if not got:
                return

    # -- the loop ----------------------------------------------------------------
    def _tick(self) -> None:
        t = self.clock.t_s
        self.fleet.step(t, self.cfg.tick_s)
        self.clock.advance()
        if self.truth is not None:
            self._write_kept_truth()
            st = self.fleet.state
            self._write_truth(
                self._truth_rows, self.clock.t_s,
                st.east_m, st.north_m, st.speed_m_s, st.course_rad, st.lat_accel_m_s2,
            )  # fmt: skip
        until = self.cfg.closest_until_s
        if until is not None and self.clock.t_s <= until + 1e-9:
            st = self.fleet.state
            self._keep_closest(self.clock.t_s, *closest_pair(st.east_m, st.north_m))
        self._send_due()

    def _keep_closest(self, t_s: float, m: float, i: int, j: int) -> None:
        """The closest pair at ``t_s`` (``closest_pair``: j < 0 for none), kept if it is
        closer than any before."""
        if j >= 0 and (self.closest is None or m < self.closest[0]):
            ids = self.fleet.sysids
            self.closest = (m, t_s, ids[i], ids[j])

    # -- lockstep, step by step (a driver in the same process uses these) --------
    @property
    def frame_ns(self) -> int:
        """The current frame's TIMESYNC marker value: simulated time in ns."""
        return round(self.clock.t_s * 1e9)

    def send_marker(self) -> None:
        """The TIMESYNC request ``tc1 = 0, ts1 = frame_ns`` from the first vehicle; with
        ``frame_datagrams``, after what the frame held, which leaves with it (and the
        next frame's is held from then on)."""
        self.mav.timesync(0, 0, self.frame_ns)
        if self._framed:
            # The marker's port last: a peer woken by the marker finds every other
            # port's datagrams of the frame there already.
            held = self._held
            assert held is not None
            marker_port = id(self._port_of[0])
            held[marker_port] = held.pop(marker_port)
            self._release()
            self._hold()

    @property
    def answered(self) -> bool:
        """Whether the lockstep peer has answered the current frame's marker."""
        return self._answered_frame_ns == self.frame_ns

    def _wait_for_listeners(self) -> None:
        """Lockstep: nothing happens before every port has someone to send to (a UDP
        peer heard from or an --out address, a TCP client), so the telemetry at t = 0
        reaches the ground station as every later frame's does."""
        wall = self.clock.wall
        started = wall.monotonic_s()
        next_warn = started + self.cfg.warn_s
        while not all(p.has_listener for p in self.ports):
            now = wall.monotonic_s()
            if now >= next_warn:
                waiting = [p.transport.name for p in self.ports if not p.has_listener]
                print(
                    f"[sim t=    0.00s] lockstep: waiting {now - started:.1f} s for a ground "
                    f"station on {', '.join(waiting[:3])}" + (" ..." if len(waiting) > 3 else ""),
                    file=self.log,
                    flush=True,
                )
                next_warn = now + max(self.cfg.warn_s, 5.0)
            self.poll(now + 0.05)

    def begin(self) -> None:
        """Start the clock and send the telemetry due at t = 0, and every vehicle's
        position with it. The vehicles' streams are spread over their periods (a fifth
        of the fleet's 10 Hz fixes at each 50 Hz tick); without these, a station at
        t = 0 would have heard only the first fifth, and would command the rest a frame
        late, as one that joins a fleet already streaming never does (a pair started
        closing at the limit a draw allows lost 0.25 m more in that frame)."""
        self.clock.start()
        if self.cfg.frame_datagrams and self.ports and self.cfg.mode is ClockMode.LOCKSTEP:
            self._framed = True  # held until the first frame's marker (``send_marker``)
            self._hold()
        self._sending(self.mav.send_due, self.mav.send_positions_not_due)

    def advance_frame(self, most: int | None = None, drained: bool = False) -> None:
        """Handle what has arrived (unless just ``drained``), then run the ticks of one
        frame (lockstep; at most ``most`` of them), the ports drained between them.
        The runs of ticks with nothing due but the dynamics and the position fixes go
        through one compiled call each (``_ticks_batched``), their ports drained after
        the run: in lockstep nothing comes in mid-frame but what a peer outside the
        handshake sends (a MAVProxy, say), whose timing is the wall's anyway."""
        self._write_kept_truth()
        if not drained:
            self.drain()
        n = self.clock.ticks_for(self.cfg.frame_s)
        todo = n if most is None else min(n, most)
        done = 0
        while done < todo:
            k = self._plain_ticks(todo - done)
            if k >= 2:
                self._ticks_batched(k)
            else:
                k = 1
                self._tick()
            done += k
            if self.clock.ticks % n:
                self.drain()

    def _plain_ticks(self, most: int) -> int:
        """How many of the next ``most`` ticks are plain: the fleet with nothing to do
        but its dynamics (``Fleet.plain_tick``) and nothing due but position fixes and
        heartbeats (``FleetMavlink.batch_due``). Their vehicles are kept for the
        batch."""
        self._plain_rows = []
        self._plain_heartbeats = []
        clock = self.clock
        k = 0
        while k < most and self.fleet.plain_tick(clock.t_at(clock.ticks + k)):
            due = self.mav.batch_due(clock.ticks + k + 1)
            if due is None:
                break
            self._plain_rows.append(due[0])
            self._plain_heartbeats.append(due[1])
            k += 1
        return k

    def _ticks_batched(self, k: int) -> None:
        """The next ``k`` plain ticks (``_plain_ticks``) in one compiled call
        (``sim.kernels.frame_ticks``): the same kernels as ``_tick``, in the same order,
        so the same bits. Then the truth log's rows are kept for later
        (``_write_kept_truth``), and in tick order the heartbeats and the fixes go: to
        the sink in process, else each tick's in its own datagrams, as ``_tick`` sends
        them (so a lossy link drops the same ones)."""
        rows = self._plain_rows[:k]
        clock = self.clock
        ticks = clock.ticks
        idx = np.concatenate(rows)
        # (Summed in Python: a few ticks' counts, where numpy's cumsum of a list costs
        # more than the batch's whole framing.)
        starts = np.array([0, *accumulate([r.size for r in rows])], dtype=np.int64)
        # The stamps of each tick's fixes, once the clock has advanced to it.
        boot = clock.boot_ms_at_ticks(ticks + 1, k)
        payload = self.mav.position_rows(idx.size)
        until = self.cfg.closest_until_s
        near_m = np.empty(k)
        near_i = np.empty(k, dtype=np.int64)
        near_j = np.empty(k, dtype=np.int64)
        up, home_alt, rot, base = self.mav.position_frame()
        states = np.empty((k if self.truth is not None else 0, 5, self.fleet.count))
        frame_ticks(
            self.fleet.tick_arrays(), self.cfg.tick_s, up, home_alt, rot, base,
            payload, idx, starts, boot, until is not None, near_m, near_i, near_j, states,
        )  # fmt: skip
        self.fleet.t_s = clock.t_at(ticks + k - 1)
        clock.advance(k)
        if self.truth is not None:  # written once the frame's marker is out
            f = self.fleet
            times = clock.t_at_ticks(ticks + 1, k)[:, None]
            self._truth_kept.append(
                (times, states, f.state.up_m.copy(), f.mode.copy(), f.failsafe.copy())
            )
        if until is not None:
            # The ticks up to ``until`` (a first run of the batch); of them, the first at
            # the smallest distance is the one a tick-by-tick ``_keep_closest`` would keep.
            last = k
            while last and clock.t_at(ticks + last) > until + 1e-9:
                last -= 1
            if last:
                s = int(near_m[:last].argmin())
                t = clock.t_at(ticks + s + 1)
                self._keep_closest(t, float(near_m[s]), int(near_i[s]), int(near_j[s]))
        beats = self._plain_heartbeats[:k]
        if not self.ports:
            if not any(b.size for b in beats):
                if idx.size:
                    self.mav.deliver_positions(idx, payload)
                return
            for s in range(k):  # each tick's heartbeats, then its fixes, as ``_tick``
                a, b = int(starts[s]), int(starts[s + 1])
                if beats[s].size:
                    self.mav.deliver_heartbeats(beats[s])
                if b > a:
                    self.mav.deliver_positions(idx[a:b], payload[a:b])
            return
        # A fleet on one port, and no telemetry log to stamp each packet for.
        one_port = len(self.ports) == 1 and self.tlog is None
        if any(b.size for b in beats):
            # On one port, a tick's packets in one list, in the order the outbox has them.
            for s in range(k):  # each tick's packets, as ``_tick`` sends them
                a, b = int(starts[s]), int(starts[s + 1])
                if b > a or beats[s].size:
                    if one_port:
                        run = self.mav.batch_packets(beats[s], idx[a:b], payload[a:b])
                        self._send_run(self.ports[0], run)
                        continue
                    outbox = self.mav.batch_outbox(beats[s], idx[a:b], payload[a:b])
                    stamp = clock.unix_time_us_at(ticks + s + 1)
                    self._hold()
                    for i, packets in outbox.items():
                        self._send(i, packets, stamp)
                    self._release()
            return
        if not idx.size:
            return
        packets = self.mav.position_packets(idx, payload)
        vehicles = idx.tolist()
        if self._framed and one_port and sum(map(len, packets)) <= DATAGRAM_BYTES:
            # The frame is held (``frame_datagrams``) and the batch's fixes, all for one
            # port, fill no datagram: none would leave before the marker, a tick's own
            # hold would not cut them, and there is no log to stamp them for. They go
            # in order as they are: the same datagram. (A larger batch goes tick by
            # tick below, each full datagram as it fills: the station reads the first
            # ones while the rest are sent; all at once, a 251-vehicle frame took 20 %
            # longer.)
            self._send_run(self.ports[0], packets)
            return
        for s in range(k):
            a, b = int(starts[s]), int(starts[s + 1])
            if b > a:
                stamp = clock.unix_time_us_at(ticks + s + 1)
                self._hold()
                for i, packet in zip(vehicles[a:b], packets[a:b], strict=True):
                    self._send(i, [packet], stamp)
                self._release()

    def _write_truth(
        self,
        rows: np.ndarray,
        t_s: float | np.ndarray,
        east_m: np.ndarray,
        north_m: np.ndarray,
        speed_m_s: np.ndarray,
        course_rad: np.ndarray,
        lat_accel_m_s2: np.ndarray,
        up_mode_failsafe: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """Fill the truth log's ``rows`` (their system ids set) and write them: one
        tick's (a row a vehicle), or a batch's (``(ticks, vehicles)``, ``t_s`` a
        column); altitude, mode and failsafe as they are now (a batch's plain ticks
        leave them as they were) or as they were then (``up_mode_failsafe``)."""
        assert self.truth is not None
        f = self.fleet
        up, mode, failsafe = up_mode_failsafe or (f.state.up_m, f.mode, f.failsafe)
        rows["t_s"] = t_s
        rows["east_m"] = east_m
        rows["north_m"] = north_m
        rows["up_m"] = up
        rows["speed_m_s"] = speed_m_s
        rows["course_rad"] = course_rad
        rows["lat_accel_m_s2"] = lat_accel_m_s2
        rows["mode"] = mode
        rows["failsafe"] = failsafe
        self.truth.write(rows)

    def _write_kept_truth(self) -> None:
        """Write the batched ticks' truth rows kept so far, in order. In lockstep that
        is done once the frame's marker has gone out, while the peer steps, not
        before it (at 251 vehicles, 0.1 ms a frame); in process, as the next frame
        starts; before any later row, and at ``flush``."""
        if not self._truth_kept:
            return
        kept, self._truth_kept = self._truth_kept, []
        for times, states, up, mode, failsafe in kept:
            rows = np.empty((times.shape[0], self.fleet.count), dtype=TRUTH_DTYPE)
            rows["sysid"] = self._truth_rows["sysid"]
            east, north, speed, course, lat_accel = states.swapaxes(0, 1)
            self._write_truth(
                rows, times, east, north, speed, course, lat_accel, (up, mode, failsafe)
            )

    def _wait_for_peer(self) -> None:
        wall = self.clock.wall
        frame_ns = self.frame_ns
        started = wall.monotonic_s()
        last_send = -1.0
        next_warn = started + self.cfg.warn_s
        while self._answered_frame_ns != frame_ns:
            now = wall.monotonic_s()
            if now - last_send >= 0.5:
                self.send_marker()
                last_send = now
                self._write_kept_truth()  # while the peer steps
            if now >= next_warn:
                silent = now - started
                who = "a lockstep peer" if not self._ever_answered else "the lockstep peer"
                print(
                    f"[sim t={self.clock.t_s:8.2f}s] lockstep: waiting {silent:.1f} s for "
                    f"{who} (sysid {self.cfg.peer_sysid}) to answer TIMESYNC ts1={frame_ns} "
                    f"on {self._port_of[0].transport.name}",
                    file=self.log,
                    flush=True,
                )
                next_warn = now + max(self.cfg.warn_s, 5.0 if not self._ever_answered else 0.0)
                if self._ever_answered and self.cfg.timeout_s > 0 and silent >= self.cfg.timeout_s:
                    raise LockstepTimeout(
                        f"lockstep peer sysid {self.cfg.peer_sysid} silent for {silent:.1f} s "
                        f"at t = {self.clock.t_s:.2f} s; stopping"
                    )
            # Sleep on the port the answer comes to (the peer sends it after its other
            # datagrams), then read them all: one wake-up per frame.
            self._marker_poller.wait(min(last_send + 0.5, next_warn))
            self.poll(-1.0)
        self._ever_answered = True
        if len(self.ports) > 1:
            # On one port the read that brought the answer took the station's whole
            # frame (one socket's datagrams come in the order they were sent, the answer
            # last); to several sockets they may be delivered out of it on a loaded host.
            self.drain()

    def run(self, duration_s: float | None = None) -> None:
        """Run until ``duration_s`` of simulated time (None: until interrupted): in
        lockstep a frame at a time (``advance_frame``) once the peer has answered, else
        a tick at a time, paced by the wall clock."""
        cpu0 = cpu_process_s()
        lockstep = self.cfg.mode is ClockMode.LOCKSTEP
        if lockstep:
            self._wait_for_listeners()
        self.begin()
        end_ticks = None if duration_s is None else self.clock.ticks_for(duration_s)
        frame = self.clock.ticks_for(self.cfg.frame_s)
        try:
            while end_ticks is None or self.clock.ticks < end_ticks:
                if lockstep and self.clock.ticks % frame == 0:
                    self._wait_for_peer()
                    left = None if end_ticks is None else end_ticks - self.clock.ticks
                    self.advance_frame(most=left, drained=True)
                    continue
                self.drain()
                self._tick()
                deadline = self.clock.wall_deadline_s(self.clock.ticks)
                if deadline is not None:
                    while self.clock.wall.monotonic_s() < deadline:
                        self.poll(deadline)
        finally:
            self.cpu_s += cpu_process_s() - cpu0
            self.flush()

    def flush(self) -> None:
        if self._framed and self._held is not None:
            # What the frame has held so far (the last one's telemetry); at the outermost
            # hold even if a stop interrupted an inner one.
            self._hold_depth = 1
            self._release()
            self._hold()
        if self.truth is not None:
            self._write_kept_truth()
            self.truth.flush()
        if self.tlog is not None:
            self.tlog.flush()

    @property
    def signing_refused(self) -> dict[str, int]:
        """Frames refused by the signing check, over every port."""
        out = {"unsigned": 0, "bad_signature": 0, "replayed": 0}
        for port in getattr(self, "ports", []):
            v = port.verifier
            if v is not None:
                out["unsigned"] += v.unsigned
                out["bad_signature"] += v.bad_signatures
                out["replayed"] += v.replays
        return out

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        refused = self.signing_refused
        if any(refused.values()):
            print(
                f"[sim t={self.clock.t_s:8.2f}s] signing: refused "
                f"{refused['unsigned']} unsigned, {refused['bad_signature']} wrongly signed "
                f"and {refused['replayed']} replayed frame(s)",
                file=self.log,
                flush=True,
            )
        if self.truth is not None:
            self._write_kept_truth()
            self.truth.close()
        if self.tlog is not None:
            self.tlog.close()
        for port in self.ports:
            port.transport.close()
        if hasattr(self, "_poller"):
            self._poller.close()
            self._marker_poller.close()

    def __enter__(self) -> Simulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


__all__ = ["LockstepTimeout", "SimConfig", "Simulator"]
