from __future__ import annotations

import json
import subprocess
import sys

import pytest

from bridge.cli import main


def test_design_json_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["design", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == {
        "loiter_radius_m": 100.0,
        "loiter_separation_m": 215.336,
        "outgoing_path_m": 441.0,
        "patch_m": [315.0, 735.0],
    }


def test_design_human_readable(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["design", "--slots", "8", "--patch-length", "600"]) == 0
    text = capsys.readouterr().out
    assert "loiter radius R_L        170.711 m" in text
    assert "slot spacing             45 deg" in text


def test_design_explicit_values_are_compared(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["design", "--loiter-radius", "120", "--loiter-separation", "200"]) == 0
    text = capsys.readouterr().out
    assert "above Proposition 1's 100.000 m" in text
    assert "dP = 424.442 m" in text


def test_design_bad_input_exits_2_naming_the_parameter() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "bridge.cli", "design", "--speed-min", "40"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert "speed_min_m_s (V_min = 40 m/s) must be below speed_max_m_s" in proc.stderr
