"""The closed loop in one process, without MAVLink bytes: the same ground station
(``Station`` and its fleet-guidance step) and the same simulator (fleet dynamics,
autopilot and its MAVLink command semantics), frame by frame.

What crosses between them is what the wire would carry, as values: the simulator's
GLOBAL_POSITION_INT fields in MAVLink units (degE7, mm, cm/s, its time_boot_ms) go
through the edge's own ``Decoder.fix``, and the station's commands are the same
COMMAND_LONG objects, with float32 parameters, that the simulator's MAVLink face
handles and ACKs. The order is the lockstep run's: the frame's telemetry, the station's
step, its commands handled (their ACKs read before the next step), the next frame's
ticks. So a scenario gives the same decisions and events as over UDP in lockstep.
This is the top layer: it imports both ``sim`` and ``bridge``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.edge import Ack, Fix
from bridge.guidance.planner import warm_up
from bridge.launch import sim_params
from bridge.scenario import Scenario
from bridge.station import SettledWatch, Station
from sim.autopilot import VehicleInit
from sim.clock import ClockMode
from sim.geo import Origin
from sim.server import SETPOINT_ROWS_MIN, SimConfig, Simulator
from transport import SteppedClock


def sim_config(
    sc: Scenario,
    *,
    frame_s: float,
    lockstep: bool = True,
    truth: Path | None = None,
    closest: bool = False,
    frame_datagrams: bool = False,
) -> SimConfig:
    """The simulator configuration for a scenario's simulated vehicles."""
    vehicles: list[VehicleInit] = []
    for v in sc.simulated:
        x, y, course, speed = sc.initial_pose(v)
        e, n = sc.anchor.corridor_to_en(x, y)
        vehicles.append(
            VehicleInit(
                v.id,
                round(e, 6),
                round(n, 6),
                0.0,
                speed,
                round(sc.anchor.course_to_heading_deg(course), 9) % 360.0,
            )
        )
    return SimConfig(
        vehicles=vehicles,
        origin=Origin(sc.anchor.lat_deg, sc.anchor.lon_deg, sc.anchor.alt_m),
        mode=ClockMode.LOCKSTEP if lockstep else ClockMode.SPEEDUP,
        frame_s=frame_s,
        params=sim_params(sc),
        truth_path=truth,
        closest_until_s=sc.duration_s if closest else None,
        frame_datagrams=frame_datagrams,
    )


class _ToStation:
    """The simulator's messages, as the station's edge would decode them. A frame's
    position fixes come tick by tick; they are kept and converted in one batch when the
    station next needs them (``flush``: before its step), in the order they came; every
    other message is delivered as it comes, as ``MavlinkStation.poll`` delivers a
    read's (no other message reads or changes what a vehicle's fixes do)."""

    def __init__(self, station: Station, sysids: list[int]) -> None:
        self.station = station
        self.sysids = np.array(sysids, dtype=np.int64)
        self._sysid_of = list(sysids)
        self._ack = station.ack
        self.decoder = station.decoder
        self._fixes: list[tuple[np.ndarray, np.ndarray]] = []

    def fast(self, msg_id: int, idx: np.ndarray, payload: np.ndarray) -> None:
        if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            self._fixes.append((idx, payload))

    def flush(self) -> None:
        """Deliver the fixes kept since the last flush, in the order they came."""
        if not self._fixes:
            return
        kept, self._fixes = self._fixes, []
        if len(kept) == 1:
            idx, payload = kept[0]
        else:  # joined as bytes: concatenating structured arrays is 10x slower
            idx = np.concatenate([k[0] for k in kept])
            payload = np.frombuffer(b"".join(k[1].tobytes() for k in kept), kept[0][1].dtype)
        values = self.decoder.fixes(
            payload["time_boot_ms"],
            payload["lat"], payload["lon"], payload["alt"], payload["vx"], payload["vy"],
        )  # fmt: skip
        self.station.deliver_fixes(self.sysids[idx].tolist(), values)

    def message(self, i: int, msg: Any) -> None:
        value = self.decoder.decode(msg)
        if isinstance(value, Fix):  # (fixes come as rows: ``fast``) after those kept
            self.flush()
        if value is not None:
            self.station.deliver(self._sysid_of[i], value)

    def ack(self, i: int, command: int, result: int) -> None:
        self._ack(self._sysid_of[i], Ack(command, result))


class _ToSimulator:
    """The station's uplink: commands kept for the simulator until the frame ends."""

    def __init__(self) -> None:
        self.pending: list[tuple[int, Any]] = []

    def send(self, sysid: int, msg: Any) -> None:
        self.pending.append((sysid, msg))


@dataclass
class InProcessRun:
    station: Station
    simulator: Simulator
    interrupted: str | None = None
    """The signal that stopped the flight early (Ctrl-C, or SIGTERM from the CLI)."""
    stopped: tuple[float, str] | None = None
    """(scenario time, why) when an early stop ended the flight before its duration."""


def fly_in_process(
    sc: Scenario,
    *,
    frame_s: float = 0.1,
    truth: Path | None = None,
    log: TextIO | None = None,
    on_step: Callable[[Station], None] | None = None,
    stop_when_settled_s: float | None = None,
    settled_from_s: float = 0.0,
    stop_under_m: float | None = None,
) -> InProcessRun:
    """Fly ``sc`` (every vehicle simulated) to its duration; the caller reads the
    station's report, and the simulator's truth log or, without one, its closest
    approach (``Simulator.closest``, kept tick by tick). ``on_step`` is called after
    every guidance step (scripted operator commands, in tests and campaigns).

    Early stops, for campaigns: ``stop_when_settled_s`` ends the flight once the
    guidance has been settled (``FleetGuidance.settled``: nothing left that could
    bring two vehicles closer) that long, counted from ``settled_from_s`` on (after the
    last of an ``on_step`` script's commands); ``stop_under_m`` ends it at the first tick
    with two vehicles closer than that (the truth's closest approach, kept online)."""
    if sc.external:
        ids = ", ".join(str(v.id) for v in sc.external)
        raise ValueError(
            f"vehicle(s) {ids} external: an in-process run needs every vehicle simulated"
        )
    warm_up()  # the first decision's kernels, before the flight (once a process)
    uplink = _ToSimulator()
    station = Station(
        sc,
        uplink,
        frame_s=frame_s,
        lockstep=True,
        clock=SteppedClock(),
        log=log,
        trim_telemetry=True,
    )
    cfg = sim_config(sc, frame_s=frame_s, truth=truth, closest=truth is None)
    sysids = [v.sysid for v in cfg.vehicles]
    to_station = _ToStation(station, sysids)
    sim = Simulator(cfg, [], log=log, wall=SteppedClock(), direct=to_station)
    served = {sid: [i] for i, sid in enumerate(sysids)}
    interrupted: str | None = None
    stopped: tuple[float, str] | None = None
    watch = (
        None if stop_when_settled_s is None else SettledWatch(stop_when_settled_s, settled_from_s)
    )
    with sim:
        sim.begin()
        end_ticks = sim.clock.ticks_for(sc.duration_s + frame_s)
        try:
            while sim.clock.ticks < end_ticks:
                t = sim.frame_ns / 1e9  # the frame's time as the TIMESYNC marker carries it
                if t < sc.duration_s + 1e-9:
                    to_station.flush()
                    station.step(t)
                    if on_step is not None:
                        on_step(station)
                    if watch is not None and watch.update(station):
                        stopped = watch.stopped
                        break
                    near = sim.closest
                    if stop_under_m is not None and near is not None and near[0] < stop_under_m:
                        stopped = (t, f"two vehicles closer than {stop_under_m:g} m")
                        break
                commands, uplink.pending = uplink.pending, []
                # A frame's many guided setpoints at once (a fleet's keep-alives), as
                # one at a time: the same state and ACKs.
                if len(commands) < SETPOINT_ROWS_MIN or not sim.mav.setpoint_messages(
                    commands, served
                ):
                    for sid, msg in commands:
                        sim.mav.handle(msg, {sid: served[sid]} if sid in served else {})
                sim.advance_frame()
        except KeyboardInterrupt as exc:
            interrupted = "SIGINT (Ctrl-C)" if type(exc) is KeyboardInterrupt else "SIGTERM"
        to_station.flush()
        sim.flush()
    return InProcessRun(station, sim, interrupted, stopped)
