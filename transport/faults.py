"""A seeded fault layer around a datagram transport: what a radio link does to MAVLink.

``FaultyTransport(inner, spec, now_s)`` drops, duplicates, reorders and delays the
datagrams that cross it, each direction with its own rates, and blacks out chosen
vehicles for chosen times. Time is the caller's ``now_s`` (the ground station's scenario
time), so in lockstep a delay is in simulated seconds and the run stays deterministic
for a seed; free-running it is the scenario clock, wall time times the speedup.

The lockstep handshake (TIMESYNC frame markers and their answers) is the simulation's
clock, not radio traffic: it crosses untouched. Blackouts find the vehicle in the MAVLink
header (what a vehicle sends) or in the target field of what is sent to it.

A seeded lockstep run gives the same bits over any transport, every time: each link's
random streams are named by the vehicles it carries (``with_faults``; not by its
address, whose port the system picks), each direction draws from its own in the order
its datagrams come, the station's datagrams leave only at the end of a frame
(``flush``, before the answer that lets the simulator run on), and what crosses on the
wall clock (``WALL_TIMED_IDS``) draws from streams of its own.

Spec text, as ``loiter-sitl run --faults`` takes it::

    loss=0.3,jitter_ms=200,blackout=5:20-25,seed=7
    up.loss=0.1,down.delay_ms=50,duplicate=0.01,reorder=0.05,blackout=3:10-12;4:30-31

``up`` is station to vehicle, ``down`` vehicle to station; a key without a prefix sets
both directions.
"""

from __future__ import annotations

import heapq
import math
import random
import socket
from collections.abc import Callable
from dataclasses import dataclass, field

from transport.base import Datagram, Transport

TIMESYNC_ID = 111
WALL_TIMED_IDS = {"up": frozenset({0, 20}), "down": frozenset({22})}
"""What crosses on the station's wall clock, not its guidance's: its HEARTBEAT (1 Hz) and
PARAM_REQUEST_READ (once a second until answered), and the vehicles' PARAM_VALUE
answers. How many of them a lockstep run sends depends on the machine's speed."""
_SIDES = ("up", "down")
_TARGET_OFFSET = {
    76: 30,  # COMMAND_LONG: target_system after 7 floats and the command
    75: 30,  # COMMAND_INT: 4 floats, 2 int32, a float, the command
    11: 4,  # SET_MODE: custom_mode, then target_system
    20: 2,  # PARAM_REQUEST_READ: param_index, then target_system
    23: 4,  # PARAM_SET: param_value, then target_system
    84: 50,  # SET_POSITION_TARGET_LOCAL_NED
    86: 50,  # SET_POSITION_TARGET_GLOBAL_INT
}


class FaultSpecError(ValueError):
    """A fault spec that cannot be used; the message names the key."""


@dataclass(frozen=True)
class Direction:
    loss: float = 0.0
    """Probability that a datagram is dropped."""
    duplicate: float = 0.0
    """Probability that a datagram arrives twice."""
    reorder: float = 0.0
    """Probability that a datagram is held back behind the next one."""
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    """A uniform 0..jitter_ms added to each datagram's delay (which reorders too)."""

    @property
    def idle(self) -> bool:
        return self == Direction()


@dataclass(frozen=True)
class Blackout:
    vehicle: int
    start_s: float
    end_s: float


@dataclass(frozen=True)
class FaultSpec:
    up: Direction = field(default_factory=Direction)
    down: Direction = field(default_factory=Direction)
    blackouts: tuple[Blackout, ...] = ()
    seed: int = 0

    @property
    def idle(self) -> bool:
        return self.up.idle and self.down.idle and not self.blackouts

    def blacked_out(self, vehicle: int, t_s: float) -> bool:
        return any(b.vehicle == vehicle and b.start_s <= t_s < b.end_s for b in self.blackouts)

    def __str__(self) -> str:
        parts: list[str] = []
        for name, d in (("up", self.up), ("down", self.down)):
            for key in ("loss", "duplicate", "reorder", "delay_ms", "jitter_ms"):
                v = getattr(d, key)
                if v:
                    parts.append(f"{name}.{key}={v:g}")
        if self.blackouts:
            parts.append(
                "blackout="
                + ";".join(f"{b.vehicle}:{b.start_s:g}-{b.end_s:g}" for b in self.blackouts)
            )
        parts.append(f"seed={self.seed}")
        return ",".join(parts)


_RATES = ("loss", "duplicate", "reorder")
_TIMES = ("delay_ms", "jitter_ms")


def _number(key: str, text: str, lo: float, hi: float) -> float:
    try:
        v = float(text)
    except ValueError:
        raise FaultSpecError(f"{key}: expected a number, got {text!r}") from None
    if not math.isfinite(v) or not lo <= v <= hi:
        raise FaultSpecError(f"{key}: expected a number in [{lo:g}, {hi:g}], got {text!r}")
    return v


def _blackouts(text: str) -> tuple[Blackout, ...]:
    out: list[Blackout] = []
    for item in text.split(";"):
        vehicle, sep, span = item.partition(":")
        start, dash, end = span.partition("-")
        try:
            b = Blackout(int(vehicle), float(start), float(end))
        except ValueError:
            b = None
        if (
            b is None
            or not sep
            or not dash
            or not 1 <= b.vehicle <= 255
            or not (math.isfinite(b.start_s) and math.isfinite(b.end_s))
            or not 0 <= b.start_s < b.end_s
        ):
            raise FaultSpecError(
                f"blackout: expected VEHICLE:START-END in seconds (e.g. 5:20-25), got {item!r}"
            )
        out.append(b)
    return tuple(out)


def parse_faults(text: str) -> FaultSpec:
    """A ``FaultSpec`` from ``key=value`` pairs separated by commas (module doc)."""
    up: dict[str, float] = {}
    down: dict[str, float] = {}
    blackouts: tuple[Blackout, ...] = ()
    seed = 0
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        if not sep:
            raise FaultSpecError(f"expected KEY=VALUE, got {part!r}")
        if key == "seed":
            try:
                seed = int(value)
            except ValueError:
                raise FaultSpecError(f"seed: expected a whole number, got {value!r}") from None
            continue
        if key == "blackout":
            blackouts += _blackouts(value)
            continue
        where, dot, name = key.rpartition(".")
        if not dot:
            where, name = "", key
        if where not in ("", "up", "down") or name not in _RATES + _TIMES:
            raise FaultSpecError(
                f"unknown key {key!r}; expected [up.|down.]{{{', '.join(_RATES + _TIMES)}}}, "
                "blackout or seed"
            )
        v = _number(key, value, 0.0, 1.0) if name in _RATES else _number(key, value, 0.0, 60e3)
        for side, d in (("up", up), ("down", down)):
            if where in ("", side):
                d[name] = v
    return FaultSpec(Direction(**up), Direction(**down), blackouts, seed)


def _frame_fields(data: bytes) -> tuple[int, int, int | None]:
    """(msg_id, sender sysid, target sysid or None) of a datagram's first MAVLink frame
    (-1, -1, None when it is not one)."""
    if len(data) >= 10 and data[0] == 0xFD:
        msg_id = data[7] | data[8] << 8 | data[9] << 16
        sender, payload, n = data[5], 10, data[1]
    elif len(data) >= 6 and data[0] == 0xFE:
        msg_id, sender, payload, n = data[5], data[3], 6, data[1]
    else:
        return -1, -1, None
    offset = _TARGET_OFFSET.get(msg_id)
    target = None
    if offset is not None:
        # MAVLink 2 drops trailing zero bytes of a payload: past the end reads 0.
        target = data[payload + offset] if offset < n and payload + offset < len(data) else 0
    return msg_id, sender, target


class FaultyTransport:
    """``inner`` with the faults of ``spec``; the same interface.

    Until something has come in on it, what goes out is lost (or held back to reorder)
    at the spec's rates but not delayed: the station's first datagrams must find the
    simulator before its clock starts (a lockstep simulator starts once every port has
    heard from a station), and a delay on the clock of a run that has not started would
    keep them from it for ever.

    Each direction draws from a random stream of its own, named by the seed and the
    link's ``key``: what the station sends draws in the order it sends, what comes in
    in the order it comes, however the two interleave (a vehicle's heartbeat, delayed,
    has the station send its first commands mid-read)."""

    def __init__(
        self,
        inner: Transport,
        spec: FaultSpec,
        now_s: Callable[[], float],
        key: str | None = None,
        *,
        lockstep: bool = False,
    ) -> None:
        """``key`` names the link for its random streams: the vehicles it carries
        (``with_faults``), the same from run to run and over any transport; the
        transport's name (an address, its port the system's choice) when None.
        ``lockstep``: what goes out leaves only at ``flush`` (the station's end of a
        frame), not as other datagrams cross: a command sent while the simulator runs
        a frame would reach it at a tick of the two processes' timing."""
        self.inner = inner
        self.spec = spec
        self.now_s = now_s
        self.lockstep = lockstep
        self._direction = {"up": spec.up, "down": spec.down}
        self._heard = False
        """Whether anything has come in (``receive``)."""
        self.key = inner.name if key is None else key
        self._rng = {side: random.Random(f"{spec.seed}:{self.key}:{side}") for side in _SIDES}
        self._wall_rng = {
            side: random.Random(f"{spec.seed}:{self.key}:{side}:wall") for side in _SIDES
        }
        """The draws of the wall-timed datagrams (``WALL_TIMED_IDS``)."""
        self._queues: dict[str, list[tuple[float, int, Datagram]]] = {"up": [], "down": []}
        self._held: dict[str, Datagram | None] = {"up": None, "down": None}
        self._n = 0
        self.dropped = {"up": 0, "down": 0}
        self.blacked_out = {"up": 0, "down": 0}

    @property
    def name(self) -> str:
        return self.inner.name

    def _admit(self, side: str, item: Datagram, now: float) -> None:
        """Queue ``item`` for delivery: lost, once or twice, after its delay; a datagram
        held back for reordering goes right behind it."""
        d = self._direction[side]
        rng = self._rng[side]
        if d.reorder and self._held[side] is None and rng.random() < d.reorder:
            self._held[side] = item
            return
        batch = [item]
        held = self._held[side]
        if held is not None:
            batch.append(held)
            self._held[side] = None
        q = self._queues[side]
        for dg in batch:
            if d.loss and rng.random() < d.loss:
                self.dropped[side] += 1
                continue
            copies = 2 if d.duplicate and rng.random() < d.duplicate else 1
            for _ in range(copies):
                delay = d.delay_ms + (rng.uniform(0.0, d.jitter_ms) if d.jitter_ms else 0.0)
                self._n += 1
                heapq.heappush(q, (now + delay / 1000.0, self._n, dg))

    def _wall_timed(self, side: str) -> bool:
        """A wall-timed datagram is lost at the link's rate, or passes at once."""
        loss = self._direction[side].loss
        if loss and self._wall_rng[side].random() < loss:
            self.dropped[side] += 1
            return False
        return True

    def _due(self, side: str, now: float) -> list[Datagram]:
        q = self._queues[side]
        out: list[Datagram] = []
        while q and q[0][0] <= now:
            out.append(heapq.heappop(q)[2])
        return out

    def send(self, data: bytes) -> None:
        now = self.now_s()
        if not self.lockstep:
            self.flush(now)
        msg_id, _sender, target = _frame_fields(data)
        if msg_id == TIMESYNC_ID:
            self.inner.send(data)  # the lockstep clock crosses untouched
            return
        if target and self.spec.blacked_out(target, now):
            self.blacked_out["up"] += 1
            return
        if msg_id in WALL_TIMED_IDS["up"]:
            if self._wall_timed("up"):
                self.inner.send(data)
            return
        self._admit("up", Datagram(data), now)
        if not self._heard:
            # Before anything has come in: finding the simulator, lost maybe, never late.
            for dg in self._due("up", math.inf):
                self.inner.send(dg.data)
        elif not self.lockstep:
            self.flush(now)

    def flush(self, now_s: float | None = None) -> None:
        """Send what is due to go out by ``now_s`` (default: now; the station, at the end
        of each frame)."""
        for dg in self._due("up", self.now_s() if now_s is None else now_s):
            self.inner.send(dg.data)

    def receive(self) -> list[Datagram]:
        now = self.now_s()
        if not self.lockstep:
            self.flush(now)
        clock: list[Datagram] = []
        for dg in self.inner.receive():
            self._heard = True
            msg_id, sender, _target = _frame_fields(dg.data)
            if msg_id == TIMESYNC_ID or dg.stream:
                clock.append(dg)  # the lockstep clock, or a TCP stream (whole or nothing)
            elif self.spec.blacked_out(sender, now):
                self.blacked_out["down"] += 1
            elif msg_id in WALL_TIMED_IDS["down"]:
                if self._wall_timed("down"):
                    clock.append(dg)
            else:
                self._admit("down", dg, now)
        # What is due first (sent before the marker that ends a frame), then the marker.
        return self._due("down", now) + clock

    def sockets(self) -> list[socket.socket]:
        return self.inner.sockets()

    @property
    def pending(self) -> bool:
        q = self._queues["down"]
        return self.inner.pending or bool(q and q[0][0] <= self.now_s())

    def close(self) -> None:
        self.inner.close()


def with_faults(
    transports: dict[int, Transport],
    spec: FaultSpec | None,
    now_s: Callable[[], float],
    *,
    lockstep: bool = False,
) -> dict[int, Transport]:
    """The same mapping with every distinct transport wrapped (shared ones stay shared),
    each link's random streams named by the vehicles it carries."""
    if spec is None or spec.idle:
        return transports
    carried: dict[int, list[int]] = {}
    for sid, t in transports.items():
        carried.setdefault(id(t), []).append(sid)
    wrapped: dict[int, Transport] = {}
    out: dict[int, Transport] = {}
    for sid, t in transports.items():
        w = wrapped.get(id(t))
        if w is None:
            key = "vehicles " + ",".join(str(v) for v in sorted(carried[id(t)]))
            w = wrapped[id(t)] = FaultyTransport(t, spec, now_s, key, lockstep=lockstep)
        out[sid] = w
    return out


__all__ = [
    "Blackout",
    "Direction",
    "FaultSpec",
    "FaultSpecError",
    "FaultyTransport",
    "parse_faults",
    "with_faults",
]
