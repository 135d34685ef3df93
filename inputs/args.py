"""argparse types for numbers with a range: a bad value is an argparse error (exit 2,
one line naming the flag), never a traceback and never a silent wrap or clamp."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def finite(
    lo: float | None = None,
    hi: float | None = None,
    *,
    lo_open: bool = False,
) -> Callable[[str], float]:
    """A finite number in [lo, hi] (``lo_open``: strictly above lo)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
        if lo is not None and (value <= lo if lo_open else value < lo):
            raise argparse.ArgumentTypeError(
                f"expected a number {'>' if lo_open else '>='} {lo:g}, got {text!r}"
            )
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"expected a number <= {hi:g}, got {text!r}")
        return value

    return parse


def positive(text: str) -> float:
    """A finite number > 0."""
    return finite(0.0, lo_open=True)(text)


def whole(lo: int, hi: int | None = None) -> Callable[[str], int]:
    """A whole number in lo..hi."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < lo or (hi is not None and value > hi):
            span = f"{lo}..{hi}" if hi is not None else f">= {lo}"
            raise argparse.ArgumentTypeError(f"expected a whole number {span}, got {value}")
        return value

    return parse


def port(text: str) -> int:
    """A UDP/TCP port, 1..65535, or 0 for any free port."""
    return whole(0, 65535)(text)


def sysid(text: str) -> int:
    """A vehicle's MAVLink system id, 1..254 (255 is the ground station's)."""
    return whole(1, 254)(text)
