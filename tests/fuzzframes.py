"""MAVLink 2 frames a hostile sender would send: valid frames of the messages the
simulator and the ground station handle, with any field value (NaN, infinities, the
ends of every integer range), and those frames corrupted (bits flipped, truncated,
glued together), MAVLink 1 frames, and random bytes.

One generator, two sources of choices: ``random.Random`` (the 10^6-frame fuzz
benchmark) and hypothesis's ``data.draw`` (the fuzz tests, which then shrink a failure
to a small case).
"""

from __future__ import annotations

import math
import random
import struct
from collections.abc import Callable, Sequence
from typing import Any, Protocol, TypeVar

from pymavlink.dialects.v20 import ardupilotmega as M

T = TypeVar("T")

TO_VEHICLE = [
    M.MAVLink_command_long_message,
    M.MAVLink_command_int_message,
    M.MAVLink_set_mode_message,
    M.MAVLink_param_set_message,
    M.MAVLink_param_request_read_message,
    M.MAVLink_param_request_list_message,
    M.MAVLink_set_position_target_local_ned_message,
    M.MAVLink_set_position_target_global_int_message,
    M.MAVLink_request_data_stream_message,
    M.MAVLink_timesync_message,
    M.MAVLink_heartbeat_message,
    M.MAVLink_mission_item_int_message,
]
FROM_VEHICLE = [
    M.MAVLink_global_position_int_message,
    M.MAVLink_heartbeat_message,
    M.MAVLink_command_ack_message,
    M.MAVLink_param_value_message,
    M.MAVLink_statustext_message,
    M.MAVLink_timesync_message,
    M.MAVLink_sys_status_message,
    M.MAVLink_gps_raw_int_message,
    M.MAVLink_attitude_message,
    M.MAVLink_vfr_hud_message,
]
COMMANDS = [43000, 43002, 178, 176, 192, 511, 512, 400, 410, 520, 22, 20, 21, 0, 65535]

_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
_FLOATS = [math.nan, math.inf, -math.inf, 1e30, -1e30, 3.4e38, 0.0, -0.0, 1e-40]


class Chooser(Protocol):
    def pick(self, items: Sequence[T]) -> T: ...

    def integer(self, lo: int, hi: int) -> int: ...

    def real(self) -> float: ...

    def raw(self, n: int) -> bytes: ...


class RandomChooser:
    def __init__(self, rng: random.Random) -> None:
        self.rng = rng

    def pick(self, items: Sequence[T]) -> T:
        return items[self.rng.randrange(len(items))]

    def integer(self, lo: int, hi: int) -> int:
        return self.rng.randint(lo, hi)

    def real(self) -> float:
        r = self.rng.random()
        if r < 0.4:
            return self.pick(_FLOATS)
        if r < 0.7:
            return self.rng.uniform(-1e4, 1e4)
        return self.rng.uniform(-1e9, 1e9)

    def raw(self, n: int) -> bytes:
        return self.rng.randbytes(n)


class DrawChooser:
    """Choices drawn from hypothesis (``st.data()``)."""

    def __init__(self, draw: Callable[[Any], Any], st: Any) -> None:
        self.draw, self.st = draw, st

    def pick(self, items: Sequence[T]) -> T:
        out: T = self.draw(self.st.sampled_from(items))
        return out

    def integer(self, lo: int, hi: int) -> int:
        out: int = self.draw(self.st.integers(lo, hi))
        return out

    def real(self) -> float:
        out: float = self.draw(
            self.st.one_of(self.st.sampled_from(_FLOATS), self.st.floats(width=32))
        )
        return out

    def raw(self, n: int) -> bytes:
        out: bytes = self.draw(self.st.binary(min_size=n, max_size=n))
        return out


def _value(c: Chooser, name: str, kind: str, length: int) -> Any:
    if kind == "char":
        return c.raw(c.integer(0, length))
    if length:
        return [_value(c, name, kind, 0) for _ in range(length)]
    if kind in ("float", "double"):
        return c.real()
    lo, hi = _INT_RANGES[kind]
    if name == "command":
        return c.pick(COMMANDS)
    r = c.integer(0, 9)
    if r < 3:
        return c.pick([lo, hi, 0, 1])
    if r < 5 and name.startswith("target"):
        return c.pick([0, 1, 2, 3, 255])
    return c.integer(lo, hi)


def message(c: Chooser, classes: Sequence[Any]) -> Any:
    cls = c.pick(classes)
    args = [
        _value(c, name, kind, length)
        for name, kind, length in zip(
            cls.fieldnames, cls.fieldtypes, cls.array_lengths, strict=True
        )
    ]
    return cls(*args)


def pack(msg: Any, sysid: int, v1: bool = False) -> bytes:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if v1:
        mav.WIRE_PROTOCOL_VERSION = "1.0"
    try:
        data: bytes = msg.pack(mav, force_mavlink1=v1)
    except (struct.error, OverflowError, ValueError, TypeError):
        data = b"\xfd" + bytes(9)  # a value pymavlink cannot pack: an empty frame instead
    return data


def frame(c: Chooser, classes: Sequence[Any], sysids: Sequence[int]) -> bytes:
    """One datagram: mostly a valid frame with absurd fields, else a broken one."""
    kind = c.integer(0, 9)
    if kind == 0:
        return c.raw(c.integer(0, 300))
    data = pack(message(c, classes), c.pick(sysids), v1=kind == 1)
    if kind in (2, 3):  # flip some bytes
        raw = bytearray(data)
        for _ in range(c.integer(1, 4)):
            raw[c.integer(0, len(raw) - 1)] = c.integer(0, 255)
        return bytes(raw)
    if kind == 4:  # truncated
        return data[: c.integer(0, len(data) - 1)]
    if kind == 5:  # two frames in one datagram, or a frame behind garbage
        return c.pick([data + pack(message(c, classes), c.pick(sysids)), c.raw(3) + data])
    return data


def fuzz_simulator(count: int = 2, signing_key: Any = None) -> tuple[Any, Any, Any]:
    """The simulator under fuzz: ``count`` vehicles 300 m apart in lockstep on one
    loopback port. (the ground station's end, the simulator, its stepped clock);
    the caller enters and begins it."""
    import io

    from sim.autopilot import VehicleInit
    from sim.clock import ClockMode
    from sim.geo import Origin
    from sim.network import Port
    from sim.server import SimConfig, Simulator
    from transport import SteppedClock, loopback_pair

    cfg = SimConfig(
        vehicles=[VehicleInit(k + 1, 300.0 * k, 0.0, 100.0, 25.0, 90.0) for k in range(count)],
        origin=Origin(21.25, 81.63, 100.0),
        mode=ClockMode.LOCKSTEP,
        signing_key=signing_key,
    )
    gcs, end = loopback_pair("loopback:fuzz")
    clock = SteppedClock()
    sim = Simulator(cfg, [Port(end, list(range(count)))], log=io.StringIO(), wall=clock)
    return gcs, sim, clock


def fuzz_station() -> tuple[Any, Any, list[int]]:
    """The ground station under fuzz: Case 1's, every vehicle on one loopback link.
    (the vehicles' end, the station, the vehicle ids)."""
    import io
    from pathlib import Path

    from bridge.scenario import load_scenario
    from bridge.station import MavlinkStation
    from transport import SteppedClock, loopback_pair

    root = Path(__file__).resolve().parent.parent
    sc = load_scenario(root / "scenarios" / "paper_case1.yaml")
    ids = [v.id for v in sc.vehicles]
    station_end, vehicle = loopback_pair("loopback:fuzz-gcs")
    gcs = MavlinkStation(
        sc, dict.fromkeys(ids, station_end), clock=SteppedClock(), log=io.StringIO()
    )
    return vehicle, gcs, ids


__all__ = [
    "FROM_VEHICLE",
    "TO_VEHICLE",
    "Chooser",
    "DrawChooser",
    "RandomChooser",
    "frame",
    "fuzz_simulator",
    "fuzz_station",
    "message",
    "pack",
]
