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


@pytest.mark.parametrize("seed", range(4))
def test_a_run_of_setpoints_at_once_is_each_one_in_turn(seed: int) -> None:
    """``Fleet.guided_setpoints`` (a datagram's run of 43000/43002 in one compiled pass)
    against ``guided_change_speed`` / ``guided_change_heading`` one at a time, after the
    MAVLink face's number check: the same results and the same state to the bit, on
    runs with repeated vehicles, odd speed and heading types (fractions, -1, 2.5, huge),
    speeds and headings out of range, negative and -0.0 accelerations, NaN and
    infinities, a vehicle outside GUIDED and a setpoint timeout that is off for one."""
    rng = np.random.default_rng(seed)
    inits = [VehicleInit(k + 1, 50.0 * k, 0.0, 100.0, 25.0, 90.0) for k in range(6)]
    fleets = [Fleet(inits, params={"SIM_SP_TIMEOUT": 5.0}) for _ in range(2)]
    for f in fleets:
        f.set_mode(2, 0.0, Mode.LOITER)
        f.set_param(4, "SIM_SP_TIMEOUT", 0.0)
        f._failsafe_next_s = math.inf  # (set_param asks for a check at once)
    kinds = [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, -1.0, -0.5, 0.9, 1.9, 2.5, 1e30]
    odd = [math.nan, math.inf, -math.inf, -0.0, -1.0, 0.0]
    for t_s in (1.0, 2.5, 4.0):
        n = int(rng.integers(8, 40))
        idx = rng.integers(0, 6, n)
        is_speed = rng.random(n) < 0.5
        p1 = np.array([kinds[k] for k in rng.integers(0, len(kinds), n)])
        p2 = np.where(is_speed, rng.uniform(5.0, 45.0, n), rng.uniform(-30.0, 400.0, n))
        p3 = rng.uniform(-2.0, 4.0, n)
        for p in (p1, p2, p3):
            hit = rng.random(n) < 0.08
            p[hit] = [odd[k] for k in rng.integers(0, len(odd), int(hit.sum()))]
        p1, p2, p3 = (np.float32(p).astype(np.float64) for p in (p1, p2, p3))  # the wire's
        one_by_one, at_once = fleets
        want = []
        for k in range(n):
            a, b, c = float(p1[k]), float(p2[k]), float(p3[k])
            if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
                want.append(int(Result.DENIED))
            elif is_speed[k]:
                want.append(int(one_by_one.guided_change_speed(int(idx[k]), t_s, a, b, c)))
            else:
                want.append(int(one_by_one.guided_change_heading(int(idx[k]), t_s, a, b, c)))
        got = at_once.guided_setpoints(t_s, idx.astype(np.int64), is_speed, p1, p2, p3)
        assert got is not None and got.tolist() == want
        for name in (
            "target_speed", "speed_accel", "speed_locked", "hold_active", "hold_course",
            "hold_lat_accel", "nav_east", "nav_north", "last_setpoint_s", "failsafe",
        ):  # fmt: skip
            a, b = getattr(one_by_one, name), getattr(at_once, name)
            assert a.tobytes() == b.tobytes(), name
        assert one_by_one._failsafe_next_s == at_once._failsafe_next_s
    assert {int(Result.ACCEPTED), int(Result.DENIED), int(Result.FAILED)} <= set(want)


def test_a_run_of_setpoints_with_a_vehicle_holding_is_left_to_one_at_a_time() -> None:
    """A vehicle holding after a setpoint timeout resumes with an event: a run with it
    is not taken at once (None, nothing changed)."""
    f, events = one()
    f.failsafe[0] = int(Failsafe.HOLDING)
    before = f.target_speed.copy()
    ones = np.ones(8)
    got = f.guided_setpoints(1.0, np.zeros(8, dtype=np.int64), np.ones(8, np.bool_), 0 * ones,
                             30 * ones, ones)  # fmt: skip
    assert got is None and f.target_speed.tobytes() == before.tobytes() and not events
