"""The ground station's one clock module: nothing else in ``bridge`` reads the wall clock.

Guidance time is the vehicles' time (their telemetry stamps, or the lockstep frame the
simulator announces). The station, the pacer and the takeoff helper take a ``Clock``
(the wall clock, or a ``SteppedClock`` in tests) for pacing, deadlines and link-loss
timeouts.
"""

from __future__ import annotations

from typing import Protocol

from transport.clock import SteppedClock, WallClock, cpu_process_s


class Clock(Protocol):
    def monotonic_s(self) -> float: ...

    def sleep_until(self, deadline_s: float) -> None: ...

    def unix_s(self) -> float:
        """Seconds since 1970 (MAVLink signing timestamps)."""
        ...


def wall_monotonic_s() -> float:
    """The wall clock, for measuring how long a run took."""
    return WallClock().monotonic_s()


def wall_unix_s() -> float:
    """Seconds since 1970, for time stamps an operator reads (the audit log)."""
    return WallClock().unix_s()


class Pacer:
    """Scenario time on a clock, sped up by ``speedup``; starts when made."""

    def __init__(self, clock: Clock, period_s: float, speedup: float = 1.0) -> None:
        self.clock = clock
        self.period_s = period_s
        self.speedup = speedup
        self._start = clock.monotonic_s()

    def scenario_time_s(self) -> float:
        return (self.clock.monotonic_s() - self._start) * self.speedup

    def deadline_for(self, t_scenario_s: float) -> float:
        """The clock reading at which scenario time reaches ``t_scenario_s``."""
        return self._start + t_scenario_s / self.speedup


__all__ = ["Clock", "Pacer", "SteppedClock", "WallClock", "cpu_process_s", "wall_monotonic_s"]
