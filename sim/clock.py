"""The simulator's one clock module: nothing else in ``sim`` reads the wall clock.

Simulated time is counted in whole ticks (no drift); message rates and lockstep frames
are whole multiples of the tick. In real time and sped-up runs each tick has a wall
deadline; in lockstep there is none and the simulator advances a frame only when the
ground station has answered the previous one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

import numpy as np

from transport.clock import SteppedClock, WallClock, cpu_process_s


class WallSource(Protocol):
    """The clock the simulator paces and times out by (``WallClock`` or ``SteppedClock``)."""

    def monotonic_s(self) -> float: ...

    def sleep_until(self, deadline_s: float) -> None: ...

    def unix_s(self) -> float: ...


class ClockMode(StrEnum):
    REALTIME = "realtime"
    SPEEDUP = "speedup"
    LOCKSTEP = "lockstep"


__all__ = ["ClockMode", "SimClock", "SteppedClock", "WallClock", "WallSource", "cpu_process_s"]

LOCKSTEP_EPOCH_UNIX_S = 1_767_225_600.0
"""2026-01-01T00:00:00Z: the Unix time of t = 0 in lockstep runs, so logs are repeatable."""


@dataclass
class SimClock:
    tick_s: float
    mode: ClockMode = ClockMode.REALTIME
    speedup: float = 1.0
    ticks: int = 0
    epoch_unix_s: float = 0.0
    """Unix time of simulated t = 0 (for tlog stamps and SYSTEM_TIME)."""
    wall: WallSource = field(default_factory=WallClock)
    _wall_start_s: float = 0.0

    def __post_init__(self) -> None:
        if self.tick_s <= 0:
            raise ValueError(f"tick must be > 0 s, got {self.tick_s}")
        if self.mode is ClockMode.REALTIME:
            self.speedup = 1.0
        if self.speedup <= 0:
            raise ValueError(f"speedup must be > 0, got {self.speedup}")

    def start(self) -> None:
        self._wall_start_s = self.wall.monotonic_s()
        self.epoch_unix_s = (
            LOCKSTEP_EPOCH_UNIX_S if self.mode is ClockMode.LOCKSTEP else self.wall.unix_s()
        )

    @property
    def t_s(self) -> float:
        return self.t_at(self.ticks)

    def t_at(self, ticks: int) -> float:
        """Simulated time at tick ``ticks``."""
        return ticks * self.tick_s

    def t_at_ticks(self, first: int, count: int) -> np.ndarray:
        """``t_at`` of ticks ``first`` to ``first + count - 1``, as an array (the same
        floats: the tick count times the tick, in float64)."""
        return np.arange(first, first + count) * self.tick_s

    def boot_ms_at_ticks(self, first: int, count: int) -> np.ndarray:
        """``boot_ms_at`` of the same ticks, wrapped to 32 bits as MAVLink carries it
        (in Python: a frame's few ticks, where array operations cost more)."""
        boot_ms_at = self.boot_ms_at
        ms = [boot_ms_at(t) & 0xFFFFFFFF for t in range(first, first + count)]
        return np.array(ms, dtype=np.int64)

    def ticks_for(self, period_s: float) -> int:
        """A period as a whole number of ticks (at least one)."""
        return max(1, round(period_s / self.tick_s))

    def advance(self, ticks: int = 1) -> None:
        self.ticks += ticks

    def wall_deadline_s(self, ticks: int) -> float | None:
        """Wall time at which tick ``ticks`` is due; None in lockstep."""
        if self.mode is ClockMode.LOCKSTEP:
            return None
        return self._wall_start_s + ticks * self.tick_s / self.speedup

    def unix_time_us(self) -> int:
        return self.unix_time_us_at(self.ticks)

    def unix_time_us_at(self, ticks: int) -> int:
        """Microseconds since the Unix epoch at tick ``ticks`` (simulated)."""
        return round((self.epoch_unix_s + self.t_at(ticks)) * 1e6)

    def boot_ms(self) -> int:
        return self.boot_ms_at(self.ticks)

    def boot_ms_at(self, ticks: int) -> int:
        """Milliseconds since boot at tick ``ticks``."""
        return round(self.t_at(ticks) * 1000.0)

    def realtime_factor(self) -> float:
        wall = self.wall.monotonic_s() - self._wall_start_s
        return self.t_s / wall if wall > 0 else 0.0
