from __future__ import annotations

import math

import pytest

from bridge.corridor import CorridorParams, DesignError, design_corridor


def test_table1_reproduced() -> None:
    d = design_corridor(CorridorParams())
    assert d.loiter_radius_m == pytest.approx(100.0, abs=1e-9)
    assert d.loiter_separation_m == pytest.approx(215.336, abs=0.01)
    assert d.outgoing_path_m == pytest.approx(441.0, abs=1e-9)
    assert d.patch_min_m == pytest.approx(315.0, abs=1e-9)
    assert d.patch_max_m == pytest.approx(735.0, abs=1e-9)
    assert d.patch_length_m == pytest.approx(420.0, abs=1e-9)
    assert d.notes == ()


def test_corridor_json_keys_are_the_results_contract() -> None:
    j = design_corridor(CorridorParams()).corridor_json()
    assert j == {
        "loiter_radius_m": 100.0,
        "loiter_separation_m": 215.336,
        "outgoing_path_m": 441.0,
        "patch_m": [315.0, 735.0],
    }


def test_prop1_other_slot_counts() -> None:
    for n in (2, 3, 4, 8, 12):
        d = design_corridor(CorridorParams(slots=n, patch_length_m=2000.0))
        assert d.loiter_radius_m == pytest.approx(50.0 / (2 * math.sin(math.pi / n) ** 2))
        # Neighbouring slots are never closer than d_s.
        assert d.slot_chord_m >= 50.0 - 1e-9


def test_explicit_loiter_separation_sets_the_patch() -> None:
    d = design_corridor(CorridorParams(patch_length_m=None, loiter_separation_m=215.336294))
    assert d.patch_length_m == pytest.approx(420.0, abs=1e-3)
    assert d.prop2_loiter_separation_m is None


def test_explicit_values_are_compared_with_the_propositions() -> None:
    d = design_corridor(CorridorParams(loiter_radius_m=90.0, loiter_separation_m=200.0))
    text = " ".join(d.notes)
    assert "below Proposition 1's 100.000 m" in text
    assert "differs from Proposition 2's" in text


@pytest.mark.parametrize(
    ("params", "message"),
    [
        (CorridorParams(slots=1), "slots (N) must be an integer >= 2, got 1"),
        (CorridorParams(speed_min_m_s=35.0), "speed_min_m_s (V_min = 35 m/s) must be below"),
        (CorridorParams(speed_min_m_s=40.0), "must be below speed_max_m_s (V_max = 35 m/s)"),
        (CorridorParams(main_lane_speed_m_s=40.0), "main_lane_speed_m_s (V_m) = 40 m/s is outside"),
        (
            CorridorParams(slot_speed_m_s=10.0),
            "slot_speed_m_s (V_s) = 10 m/s is outside the speed limits [15, 35]",
        ),
        (CorridorParams(patch_length_m=100.0), "d_L = -120.664 m (<= 0)"),
        (CorridorParams(safety_distance_m=0.0), "safety_distance_m (d_s) must be a positive"),
        (CorridorParams(transit_link_radius_m=-5.0), "transit_link_radius_m (R_T) must be"),
        (CorridorParams(patch_length_m=-1.0), "patch_length_m (dP) must be a positive"),
        (CorridorParams(loiter_separation_m=-3.0), "loiter_separation_m (d_L) must be > 0"),
        (CorridorParams(loiter_radius_m=40.0), "neighbouring slots 40.000 m apart"),
        (CorridorParams(patch_length_m=None), "give patch_length_m (dP) or loiter_separation_m"),
    ],
)
def test_impossible_designs_are_rejected_with_the_numbers(
    params: CorridorParams, message: str
) -> None:
    with pytest.raises(DesignError) as err:
        design_corridor(params)
    assert message in str(err.value)
