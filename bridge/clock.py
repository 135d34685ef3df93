"""The ground station's one clock module: nothing else in ``bridge`` reads the wall clock.

Guidance time is the vehicles' time (their telemetry stamps, or the lockstep frame the
simulator announces); the wall clock is only for pacing, link-loss timeouts and
measuring how long a run took.
"""

from __future__ import annotations

import time


def wall_monotonic_s() -> float:
    return time.monotonic()


def cpu_process_s() -> float:
    return time.process_time()


class Pacer:
    """Guidance steps at a fixed rate of scenario time, sped up by ``speedup``."""

    def __init__(self, period_s: float, speedup: float = 1.0) -> None:
        self.period_s = period_s
        self.speedup = speedup
        self._start = wall_monotonic_s()

    def scenario_time_s(self) -> float:
        return (wall_monotonic_s() - self._start) * self.speedup

    def wait_s(self, next_t_s: float) -> float:
        """Wall seconds until scenario time ``next_t_s``."""
        return max(0.0, (next_t_s - self.scenario_time_s()) / self.speedup)
