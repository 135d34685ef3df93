from __future__ import annotations

import math

import pytest

from bridge.corridor import LoiterSlots


def slots() -> LoiterSlots:
    return LoiterSlots(count=6, radius_m=100.0, speed_m_s=25.0, phase_rad=math.radians(183.53))


def test_case1_slot0_reaches_d_at_12_32() -> None:
    assert slots().next_pass_of_d(0, 0.0) == pytest.approx(12.32, abs=0.005)


def test_next_slot_at_d() -> None:
    s = slots()
    nxt = s.next_slot_at_d(0.0)
    # Slot 3 sits at 183.53 + 180 = 3.53 deg: it is just past D, so slot 2 (303.53) is next.
    assert nxt.slot == 2
    assert nxt.t_s == pytest.approx(math.radians(360 - 303.53) * 100 / 25)
    after = s.next_pass_of_d(0, 12.32 + 1e-6)
    assert after == pytest.approx(12.32 + s.lap_s, abs=0.01)


def test_slots_are_equiangular_and_move_at_vs() -> None:
    s = slots()
    for k in range(6):
        a0 = s.angle_rad(k, 0.0)
        a1 = s.angle_rad(k, 1.0)
        assert ((a1 - a0) % (2 * math.pi)) * 100.0 == pytest.approx(25.0)
        nb = s.angle_rad((k + 1) % 6, 0.0)
        assert (nb - a0) % (2 * math.pi) == pytest.approx(math.pi / 3)


def test_along_track_error_sign_and_wrap() -> None:
    s = slots()
    a = s.angle_rad(0, 5.0)
    x, y = 100 * math.cos(a + 0.1), 100 * math.sin(a + 0.1)
    assert s.along_track_error_m(0, 5.0, x, y) == pytest.approx(10.0)  # ahead
    x, y = 100 * math.cos(a - 0.2), 100 * math.sin(a - 0.2)
    assert s.along_track_error_m(0, 5.0, x, y) == pytest.approx(-20.0)  # behind
    assert s.nearest_slot(5.0, x, y) == 0


def test_invalid_slots() -> None:
    with pytest.raises(ValueError, match=r"slot must be in 0\.\.5"):
        slots().angle_rad(6, 0.0)
    with pytest.raises(ValueError, match="at least 2 slots"):
        LoiterSlots(count=1, radius_m=1.0, speed_m_s=1.0, phase_rad=0.0)
