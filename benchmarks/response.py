"""Step responses of one fixed-wing vehicle in GUIDED, as the ground station commands it
(43000 speed, 43002 course with p3 as the lateral-acceleration / bank limit): the
figures that calibrate the simulator's ArduPlane profile against ArduPlane SITL.

    python benchmarks/response.py tcp:127.0.0.1:5760          # ArduPlane SITL, flying GUIDED
    python benchmarks/response.py udpout:127.0.0.1:14550      # loiter-sitl sim --profile arduplane

It flies, in order (vehicle time, from GLOBAL_POSITION_INT's time_boot_ms, so a sped-up
SITL gives the same figures):

- a speed step 25 -> 30 m/s and back (rate 10-90 %, time to 90 %);
- the top speed: AIRSPEED_MAX commanded for 30 s, the speed reached;
- a heading step of 90 deg at 30 deg of bank (time to 50 % and 90 % of the step);
- steady turns at 30 and 45 deg of bank (p3 = g tan(bank)) at 25 m/s: the lateral
  acceleration flown (speed x turn rate) and its ratio to p3, and the time the turn
  rate takes to reach 63 % of its steady value (the roll response).

Prints one table; ``--json FILE`` writes the figures.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

G = 9.80665


class Vehicle:
    def __init__(self, connection: str, speedup: float) -> None:
        self.m = mavutil.mavlink_connection(connection, source_system=255, source_component=190)
        self.speedup = speedup
        hb = self.m.wait_heartbeat(timeout=30)
        if hb is None:
            raise SystemExit(f"{connection}: no HEARTBEAT in 30 s")
        self.target = self.m.target_system
        self.samples: list[tuple[float, float, float]] = []  # t_s, speed, course (rad, ENU)
        self.heading_deg = 90.0
        self.lat_accel = G * math.tan(math.radians(45.0))
        self.speed = 25.0
        self._sent = 0.0
        self.m.mav.command_long_send(
            self.target, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 33, 100000, 0, 0, 0, 0, 0
        )

    def command(self) -> None:
        self.m.mav.command_long_send(
            self.target, 1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, self.speed, 0, 0, 0, 0, 0
        )
        self.m.mav.command_long_send(
            self.target,
            1,
            M.MAV_CMD_GUIDED_CHANGE_HEADING,
            0,
            0,
            self.heading_deg % 360.0,
            self.lat_accel,
            0,
            0,
            0,
            0,
        )

    def fly(self, seconds: float, each: Callable[[], None] | None = None) -> list[Any]:
        """Keep the setpoints alive for ``seconds`` of vehicle time; the samples."""
        start = self.samples[-1][0] if self.samples else None
        out = []
        while True:
            if time.monotonic() - self._sent > 0.2 / self.speedup:
                if each is not None:
                    each()
                self.command()
                self._sent = time.monotonic()
            msg = self.m.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=0.05)
            if msg is None or msg.get_srcSystem() != self.target:
                continue
            t = msg.time_boot_ms / 1000.0
            vn, ve = msg.vx / 100.0, msg.vy / 100.0
            s = (t, math.hypot(vn, ve), math.atan2(vn, ve))
            self.samples.append(s)
            out.append(s)
            if start is None:
                start = t
            if t - start >= seconds:
                return out

    def param(self, name: str) -> float | None:
        self.m.mav.param_request_read_send(self.target, 1, name.encode(), -1)
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            msg = self.m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.2)
            if msg is not None and msg.param_id.rstrip("\x00") == name:
                return float(msg.param_value)
        return None


def _course_deg(c_enu: float) -> float:
    return (90.0 - math.degrees(c_enu)) % 360.0


def _speed_step(samples: list[Any], v0: float, v1: float) -> dict[str, float]:
    t0 = samples[0][0]
    lo, hi = v0 + 0.1 * (v1 - v0), v0 + 0.9 * (v1 - v0)
    up = v1 > v0

    def reached(v: float) -> float:
        for t, s, _ in samples:
            if (s >= v) if up else (s <= v):
                return t - t0
        return math.nan

    t10, t90 = reached(lo), reached(hi)
    return {"rate_m_s2": abs(hi - lo) / (t90 - t10) if t90 > t10 else math.nan, "t90_s": t90}


def _unwrapped(samples: list[Any]) -> list[tuple[float, float]]:
    out, prev, acc = [], None, 0.0
    for t, _, c in samples:
        if prev is not None:
            acc += (c - prev + math.pi) % (2 * math.pi) - math.pi
        prev = c
        out.append((t, acc))
    return out


def measure(v: Vehicle) -> dict[str, Any]:
    res: dict[str, Any] = {}
    v.speed, v.heading_deg, v.lat_accel = 25.0, 90.0, G * math.tan(math.radians(45.0))
    v.fly(25.0)  # settle on a straight course at 25 m/s
    v.speed = 30.0
    res["speed_up"] = _speed_step(v.fly(20.0), 25.0, 30.0)
    v.speed = 25.0
    res["speed_down"] = _speed_step(v.fly(20.0), 30.0, 25.0)
    top = v.param("AIRSPEED_MAX") or 35.0
    v.speed = top
    flown = v.fly(30.0)
    res["top_speed"] = {"commanded_m_s": top, "reached_m_s": max(s for _, s, _ in flown)}
    v.speed = 25.0
    v.fly(20.0)
    # A 90 deg heading step at 30 deg of bank.
    v.lat_accel = G * math.tan(math.radians(30.0))
    start = _course_deg(v.samples[-1][2])
    v.heading_deg = start + 90.0
    turn = _unwrapped(v.fly(20.0))
    t0 = turn[0][0]

    def at(frac: float) -> float:
        for t, a in turn:
            if -a >= frac * math.pi / 2:  # clockwise in ENU: the course angle falls
                return t - t0
        return math.nan

    res["heading_step_90"] = {"t50_s": at(0.5), "t90_s": at(0.9)}
    v.fly(10.0)
    for bank in (30.0, 45.0):
        v.lat_accel = G * math.tan(math.radians(bank))

        def keep_turning() -> None:
            v.heading_deg = _course_deg(v.samples[-1][2]) + 60.0 if v.samples else 0.0

        v.heading_deg = _course_deg(v.samples[-1][2])
        v.fly(8.0)  # straight
        samples = v.fly(40.0, keep_turning)
        course = _unwrapped(samples)
        t_start = course[0][0]
        steady = [(t, a) for t, a in course if t - t_start > 15.0]
        rate = abs((steady[-1][1] - steady[0][1]) / (steady[-1][0] - steady[0][0]))
        speed = sum(s for t, s, _ in samples if t - t_start > 15.0) / max(
            1, sum(1 for t, _, _ in samples if t - t_start > 15.0)
        )
        # Roll response: the time the turn rate takes to reach 63 % of its steady value.
        t63 = math.nan
        for (ta, aa), (tb, ab) in itertools.pairwise(course):
            if tb > ta and abs(ab - aa) / (tb - ta) >= 0.63 * rate:
                t63 = tb - t_start
                break
        res[f"turn_{bank:.0f}deg"] = {
            "p3_m_s2": v.lat_accel,
            "lat_accel_m_s2": speed * rate,
            "ratio": speed * rate / v.lat_accel,
            "speed_m_s": speed,
            "t63_s": t63,
        }
    v.heading_deg, v.lat_accel = _course_deg(v.samples[-1][2]), G
    v.m.mav.command_long_send(v.target, 1, M.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 2, 0, 0, 0, 0, 0, 0)
    return res


def table(res: dict[str, Any]) -> str:
    rows = [
        ("speed step 25 -> 30 m/s: rate, time to 90 %",
         f"{res['speed_up']['rate_m_s2']:.2f} m/s2, {res['speed_up']['t90_s']:.1f} s"),
        ("speed step 30 -> 25 m/s: rate, time to 90 %",
         f"{res['speed_down']['rate_m_s2']:.2f} m/s2, {res['speed_down']['t90_s']:.1f} s"),
        (f"top speed ({res['top_speed']['commanded_m_s']:.0f} m/s commanded)",
         f"{res['top_speed']['reached_m_s']:.1f} m/s"),
        ("heading step 90 deg at 30 deg bank: 50 %, 90 %",
         f"{res['heading_step_90']['t50_s']:.1f} s, {res['heading_step_90']['t90_s']:.1f} s"),
    ]  # fmt: skip
    for bank in (30, 45):
        r = res[f"turn_{bank}deg"]
        rows.append(
            (
                f"steady turn at {bank} deg bank: lateral accel (ratio), turn-in 63 %",
                f"{r['lat_accel_m_s2']:.2f} of {r['p3_m_s2']:.2f} m/s2 ({r['ratio']:.2f}), "
                f"{r['t63_s']:.1f} s",
            )
        )
    width = max(len(a) for a, _ in rows)
    return "\n".join(f"{a:<{width}}  {b}" for a, b in rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("connection")
    ap.add_argument("--speedup", type=float, default=1.0, help="the vehicle's speedup")
    ap.add_argument("--json", type=Path)
    ns = ap.parse_args()
    res = measure(Vehicle(ns.connection, ns.speedup))
    print(table(res))
    if ns.json:
        ns.json.write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
