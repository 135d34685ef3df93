"""The simulator's ArduPlane-like command semantics, without sockets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.autopilot import Failsafe, Fleet, Mode, Result, VehicleInit


def one(**params: float) -> tuple[Fleet, list[str]]:
    events: list[str] = []
    f = Fleet(
        [VehicleInit(sysid=7, east_m=0, north_m=0, up_m=0, speed_m_s=25, heading_deg=90)],
        params=params,
        on_event=lambda i, text: events.append(text),
    )
    return f, events


def fly(f: Fleet, t0: float, t1: float, dt: float = 0.02) -> float:
    t = t0
    while t < t1 - 1e-9:
        f.step(t, dt)
        t += dt
    return t


def test_guided_change_speed_rules() -> None:
    f, _ = one()
    assert f.guided_change_speed(0, 0, 0, 30, 0) is Result.ACCEPTED
    assert f.guided_change_speed(0, 0, 1, 30, 0) is Result.DENIED
    assert f.guided_change_speed(0, 0, 0, 36, 0) is Result.FAILED
    assert f.guided_change_speed(0, 0, 0, 14, 0) is Result.FAILED
    f.set_mode(0, 0, Mode.LOITER)
    assert f.guided_change_speed(0, 0, 0, 30, 0) is Result.FAILED


def test_do_change_speed_is_ignored_after_43000_until_guided_is_reentered() -> None:
    f, _ = one()
    assert f.do_change_speed(0, 0, 0, 20) is Result.ACCEPTED
    assert f.target_speed[0] == 20
    f.guided_change_speed(0, 0, 0, 30, 0)
    assert f.do_change_speed(0, 0, 0, 18) is Result.ACCEPTED
    assert f.target_speed[0] == 30  # accepted, no effect
    f.set_mode(0, 0, Mode.FBWA)
    f.set_mode(0, 0, Mode.GUIDED)
    f.do_change_speed(0, 0, 0, 18)
    assert f.target_speed[0] == 18


def test_do_change_speed_groundspeed_sets_a_minimum() -> None:
    f, _ = one(SIM_SP_TIMEOUT=0)
    assert f.do_change_speed(0, 0, 1, 28) is Result.ACCEPTED
    fly(f, 0, 5)
    assert f.state.speed_m_s[0] == pytest.approx(28)
    assert f.do_change_speed(0, 0, 1, -1) is Result.ACCEPTED  # -1: no change


def test_heading_hold_and_release() -> None:
    f, _ = one(SIM_SP_TIMEOUT=0)
    assert f.guided_change_heading(0, 0, 0, 0.0, 5.0) is Result.ACCEPTED  # north
    fly(f, 0, 20)
    assert math.degrees(f.state.course_rad[0]) == pytest.approx(90.0, abs=0.1)
    assert f.guided_change_heading(0, 20, 2, 0.0, 0.0) is Result.ACCEPTED  # release
    start = np.array([f.state.east_m[0], f.state.north_m[0]])
    fly(f, 20, 120)
    # Released: circles the point where it was released (WP_LOITER_RAD 80 m).
    r = math.hypot(f.state.east_m[0] - start[0], f.state.north_m[0] - start[1])
    assert r == pytest.approx(80.0, abs=3.0)
    assert f.guided_change_heading(0, 0, 3, 0.0, 0.0) is Result.DENIED
    assert f.guided_change_heading(0, 0, 0, 360.0, 0.0) is Result.DENIED


def test_reposition_flies_to_the_point_and_circles_it() -> None:
    f, _ = one(SIM_SP_TIMEOUT=0)
    assert f.reposition(0, 0, 1500.0, 800.0, 50.0) is Result.ACCEPTED
    fly(f, 0, 200)
    r = math.hypot(f.state.east_m[0] - 1500.0, f.state.north_m[0] - 800.0)
    assert r == pytest.approx(80.0, abs=3.0)
    assert f.state.up_m[0] == 50.0


def test_failsafe_holds_then_circles() -> None:
    f, events = one(SIM_SP_TIMEOUT=2.0, SIM_SP_HOLD=3.0)
    t = fly(f, 0, 2.5)
    assert f.failsafe[0] == Failsafe.HOLDING
    assert f.mode[0] == Mode.GUIDED
    assert math.degrees(f.state.course_rad[0]) == pytest.approx(0.0, abs=1e-6)  # held east
    t = fly(f, t, 5.5)
    assert f.failsafe[0] == Failsafe.CIRCLING
    assert f.mode[0] == Mode.LOITER
    assert any("holding course" in e for e in events)
    assert any("circling (LOITER)" in e for e in events)
    # Commands in LOITER fail until GUIDED is set again, which clears the failsafe.
    assert f.guided_change_speed(0, t, 0, 20, 0) is Result.FAILED
    f.set_mode(0, t, Mode.GUIDED)
    assert f.failsafe[0] == Failsafe.NONE


def test_setpoints_reset_the_failsafe_timer() -> None:
    f, _ = one(SIM_SP_TIMEOUT=2.0)
    t = 0.0
    for k in range(10):
        t = fly(f, t, t + 1.0)
        f.guided_change_speed(0, t, 0, 25 + k % 2, 0)
    assert f.failsafe[0] == Failsafe.NONE


def test_disarm_in_flight_needs_force() -> None:
    f, _ = one()
    assert f.arm(0, False, force=False) is Result.FAILED
    assert f.arm(0, False, force=True) is Result.ACCEPTED
    assert f.reposition(0, 0, 0, 0, 0) is Result.FAILED


def test_parameters_change_the_limits() -> None:
    f, _ = one()
    assert f.set_param(0, "AIRSPEED_MAX", 30.0)
    assert f.guided_change_speed(0, 0, 0, 32, 0) is Result.FAILED
    assert not f.set_param(0, "NO_SUCH_PARAM", 1.0)
    assert not f.set_param(0, "AIRSPEED_MAX", 1e6)
    assert f.set_param(0, "ROLL_LIMIT_DEG", 30.0)
    assert f.limits.lat_accel_max_m_s2[0] == pytest.approx(9.80665 * math.tan(math.radians(30)))


def test_fleet_rejects_bad_vehicles() -> None:
    v = VehicleInit(sysid=1, east_m=0, north_m=0, up_m=0, speed_m_s=25, heading_deg=0)
    with pytest.raises(ValueError, match="unique"):
        Fleet([v, v])
    with pytest.raises(ValueError, match="255 is the GCS"):
        Fleet([VehicleInit(255, 0, 0, 0, 25, 0)])
    with pytest.raises(KeyError, match="unknown parameter"):
        Fleet([v], params={"BAD": 1.0})


def test_failsafe_deadlines_follow_resumed_setpoints_to_the_tick() -> None:
    """The failsafe check only runs near a deadline; a setpoint that resumes a holding
    vehicle brings its next deadline earlier than the one it was waiting for."""
    f, events = one(SIM_SP_TIMEOUT=2.0, SIM_SP_HOLD=3.0)
    t = fly(f, 0, 2.1)
    assert f.failsafe[0] == Failsafe.HOLDING  # at 2.0 s
    f.guided_change_speed(0, t, 0, 24, 0)  # resumes: the next deadline is t + 2, not 5
    assert f.failsafe[0] == Failsafe.NONE
    t = fly(f, t, t + 1.96)
    assert f.failsafe[0] == Failsafe.NONE
    t = fly(f, t, t + 0.1)  # within a few ticks of 2 s (float time)
    assert f.failsafe[0] == Failsafe.HOLDING
    assert [e for e in events if "holding" in e] == [
        "GUIDED: no setpoint 2.0 s, holding course",
        "GUIDED: no setpoint 2.0 s, holding course",
    ]
