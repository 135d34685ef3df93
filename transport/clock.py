"""Clocks to wait by: the wall clock, and a stepped one for tests and in-process runs.

Both packages' clock modules (``sim/clock.py``, ``bridge/clock.py``) build on these;
nothing else reads the wall clock. Deadlines are absolute readings of ``monotonic_s``.
"""

from __future__ import annotations

import time


class WallClock:
    """The machine's monotonic clock."""

    def monotonic_s(self) -> float:
        return time.monotonic()

    def sleep_until(self, deadline_s: float) -> None:
        left = deadline_s - time.monotonic()
        if left > 0:
            time.sleep(left)

    def unix_s(self) -> float:
        return time.time()


class SteppedClock:
    """A clock that moves only when told (trio's MockClock, without autojump): waiting
    until a deadline moves it there at once, so nothing sleeps on the wall clock."""

    def __init__(self, start_s: float = 0.0, unix_epoch_s: float = 1_767_225_600.0) -> None:
        self.t_s = start_s
        self.unix_epoch_s = unix_epoch_s

    def monotonic_s(self) -> float:
        return self.t_s

    def sleep_until(self, deadline_s: float) -> None:
        self.t_s = max(self.t_s, deadline_s)

    def advance(self, dt_s: float) -> None:
        if dt_s < 0:
            raise ValueError(f"a clock cannot go back ({dt_s} s)")
        self.t_s += dt_s

    def unix_s(self) -> float:
        return self.unix_epoch_s + self.t_s


def cpu_process_s() -> float:
    return time.process_time()
