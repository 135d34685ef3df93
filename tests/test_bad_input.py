"""Bad files and flags: a one-line error naming the file, key or flag, and exit 2; never a
traceback, a hang or a value silently wrapped or clamped."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import pytest

from bridge.cli import main
from inputs import MAX_FILE_BYTES, InputFileError, finite, load, port, read_text, sysid
from sim.autopilot import Fleet, VehicleInit

ROOT = Path(__file__).resolve().parent.parent
CASE1 = ROOT / "scenarios" / "paper_case1.yaml"


def _bomb(levels: int = 9, width: int = 9) -> str:
    text = "a0: &a0 [" + ", ".join(['"lol"'] * width) + "]\n"
    for i in range(1, levels):
        text += f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]\n"
    return text


BAD_FILES: dict[str, tuple[bytes, str]] = {
    "non_utf8": (b"name: x\n\xff\xfe: 1\n", "not UTF-8 text (byte 0xff at offset 8)"),
    "deep_list": (b"[" * 50_000 + b"]" * 50_000, "nested deeper than"),
    "deep_map": ("".join("  " * i + f"k{i}:\n" for i in range(300)).encode(), "nested deeper"),
    "alias_bomb": (_bomb().encode(), "aliases expand to more than"),
    "not_yaml": (b"name: [unclosed\n", "not valid YAML"),
    "nan_duration": (
        CASE1.read_bytes().replace(b"duration_s: 60", b"duration_s: .nan"),
        "duration_s: expected a number, got nan",
    ),
}


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    t0 = time.perf_counter()
    try:
        code = main(args)
    except SystemExit as exc:  # argparse
        code = int(exc.code or 0)
    took = time.perf_counter() - t0
    err = capsys.readouterr().err.strip()
    assert took < 10.0, f"{args}: took {took:.1f} s"
    assert "Traceback" not in err
    return code, err.splitlines()[-1] if err else ""


@pytest.mark.parametrize("kind", sorted(BAD_FILES))
@pytest.mark.parametrize("command", ["run", "sweep", "sim --fleet"])
def test_bad_files_exit_2_naming_the_file(
    kind: str, command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data, message = BAD_FILES[kind]
    if kind == "nan_duration" and command != "run":
        message = "non-finite number"
    f = tmp_path / f"{kind}.yaml"
    f.write_bytes(data)
    code, err = _run([*command.split(), str(f)], capsys)
    assert code == 2
    assert str(f) in err and message in err, err


def test_a_huge_file_is_not_read(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "big.yaml"
    with f.open("w") as out:
        out.write("name: big\nvehicles:\n")
        out.write("  - {id: 1, lane: main, x_m: 0}\n" * (3 * MAX_FILE_BYTES // 32))
    code, err = _run(["run", str(f)], capsys)
    assert code == 2 and f"larger than {MAX_FILE_BYTES} bytes" in err


def test_a_directory_and_a_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["run", str(tmp_path)], capsys) == (
        2,
        f"loiter-sitl run: {tmp_path}: is a directory, expected a file",
    )
    code, err = _run(["run", str(tmp_path / "nope.yaml")], capsys)
    assert code == 2 and "cannot read" in err


BAD_FLAGS = [
    ("sim --sysid 300", "--sysid: expected a whole number 1..254, got 300"),
    ("sim --sysid 0", "--sysid: expected a whole number 1..254, got 0"),
    ("sim --telemetry-hz 0", "--telemetry-hz: expected a number >= 0.1"),
    ("sim --telemetry-hz -5", "--telemetry-hz: expected a number >= 0.1"),
    ("sim --base-port 70000", "--base-port: expected a whole number 0..65535"),
    ("sim --base-port 65530 --count 3", "need ports up to 65550, past 65535"),
    ("sim --speed nan", "--speed: expected a finite number"),
    ("sim --frame nan", "--frame: expected a finite number"),
    ("sim --tick 0.5 --frame 0.1", "--tick 0.5 s is longer than --frame 0.1 s"),
    ("sim --speedup 0", "--speedup: expected a number > 0"),
    ("sim --param AIRSPEED_MIN=40", "AIRSPEED_MIN = 40 must be below AIRSPEED_MAX = 35"),
    ("sim --param AIRSPEED_MAX=inf", "AIRSPEED_MAX: expected a finite number"),
    ("sim --out 127.0.0.1:99999", "port must be an integer in 1..65535"),
    (f"run {CASE1} --speedup 0", "--speedup: expected a number > 0"),
    (f"run {CASE1} --speedup nan", "--speedup: expected a finite number"),
    ("design --slots 0", "--slots: expected a whole number 1..1000"),
    ("design --safety-distance inf", "--safety-distance: expected a finite number"),
    ("takeoff udp:127.0.0.1:99999", "port must be an integer in 1..65535"),
    ("takeoff tcp:127.0.0.1:5760 --alt -3", "--alt: expected a number > 0"),
    ("sweep scenarios/sweeps/ci.yaml --draws 0", "--draws: expected a whole number >= 1"),
]


@pytest.mark.parametrize(("args", "message"), BAD_FLAGS)
def test_bad_flags_exit_2_naming_the_flag(
    args: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code, err = _run(args.split(), capsys)
    assert code == 2
    assert message in err, err


def test_argument_types() -> None:
    assert finite(0.0, lo_open=True)("1e-3") == 1e-3
    for bad in ("nan", "-inf", "x", "0"):
        with pytest.raises(argparse.ArgumentTypeError):
            finite(0.0, lo_open=True)(bad)
    assert port("0") == 0 and port("65535") == 65535
    assert sysid("254") == 254
    for bad in ("255", "1.5", "-1"):
        with pytest.raises(argparse.ArgumentTypeError):
            sysid(bad)


def test_yaml_limits_keep_ordinary_documents(tmp_path: Path) -> None:
    # Aliases that expand modestly are fine; the shared node stays one object.
    doc = load("base: &b {x: 1}\nuse: [*b, *b]\n", "f.yaml")
    assert doc == {"base": {"x": 1}, "use": [{"x": 1}, {"x": 1}]}
    with pytest.raises(InputFileError, match=r"f\.yaml:1: non-finite number '\.inf'"):
        load("x: .inf\n", "f.yaml")
    with pytest.raises(InputFileError, match="a mapping key must be a scalar"):
        load("? [1, 2]\n: 3\n", "f.yaml")
    f = tmp_path / "ok.yaml"
    f.write_text("ünïcode: ✓\n")
    assert load(read_text(f), str(f)) == {"ünïcode": "✓"}


def test_crossing_speed_limits_are_refused() -> None:
    ap = Fleet([VehicleInit(1, 0.0, 0.0, 0.0, 25.0, 90.0)])
    assert not ap.set_param(0, "AIRSPEED_MIN", 36.0)
    assert not ap.set_param(0, "AIRSPEED_MAX", 15.0)
    assert ap.set_param(0, "AIRSPEED_MAX", 30.0)
    assert ap.params[0]["AIRSPEED_MAX"] == 30.0
