"""Against real ArduPlane SITL (opt-in): one and two instances take off with
``loiter-sitl takeoff`` and fly the SITL scenarios, held to the ArduPlane bar: joined
within 60 s of GUIDED, in its slot within 3 m across and 5 m along, merged within 1 s of
plan and within 5 m of the lane, the service's separation estimate at least d_s, no
refusals, the plane released at the end.

    ARDUPLANE_SITL=/path/to/ardupilot/build/sitl/bin/arduplane pytest tests/test_arduplane_sitl.py

``ARDUPLANE_DEFAULTS`` names the defaults file (else ``Tools/autotest/models/plane.parm``
of the binary's source tree) and ``ARDUPLANE_SPEEDUP`` the speedup (3; 1 for real time).
``../shared/ARDUPLANE_SITL.md`` and the README say how to build it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import yaml

from bridge.runner import RunOptions, format_timeline, run_scenario
from bridge.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
BINARY = os.environ.get("ARDUPLANE_SITL", "")
SPEEDUP = float(os.environ.get("ARDUPLANE_SPEEDUP", "3"))
PARAMS = ("AIRSPEED_MIN=14", "AIRSPEED_MAX=36", "ROLL_LIMIT_DEG=65")
HOMES = ("21.25,81.63,100,90", "21.2527,81.63,100,90")
"""Each instance its own home, 300 m apart across their take-off heading: two at one
home start in conflict, and at 150 m their loiter circles after take-off (before the
service guides them) came within 48.5 m of each other."""

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not BINARY or not Path(BINARY).is_file(),
        reason="set ARDUPLANE_SITL to an arduplane SITL binary (README: Flying ArduPlane SITL)",
    ),
]


def _defaults() -> Path:
    given = os.environ.get("ARDUPLANE_DEFAULTS")
    if given:
        return Path(given)
    return Path(BINARY).resolve().parents[3] / "Tools" / "autotest" / "models" / "plane.parm"


@contextmanager
def arduplane(instances: int, tmp: Path) -> Iterator[list[str]]:
    """Start ``instances`` SITLs (-I0 sysid 1, -I1 sysid 2) and take each off into
    GUIDED; their connections."""
    procs: list[subprocess.Popen[bytes]] = []
    conns = []
    try:
        for i in range(instances):
            work = tmp / f"ap{i}"
            work.mkdir()
            cmd = [
                BINARY,
                "--model",
                "plane",
                "--speedup",
                f"{SPEEDUP:g}",
                "--defaults",
                str(_defaults()),
                "--home",
                HOMES[i],
                f"-I{i}",
                "--sysid",
                str(i + 1),
            ]
            log = (work / "sitl.log").open("wb")
            procs.append(subprocess.Popen(cmd, cwd=work, stdout=log, stderr=subprocess.STDOUT))
            conns.append(f"tcp:127.0.0.1:{5760 + 10 * i}")
        time.sleep(3.0)
        for conn in conns:
            args = ["takeoff", conn, "--alt", "100", "--timeout", "300"]
            for p in PARAMS:
                args += ["--param", p]
            done = subprocess.run(
                [sys.executable, "-c", "import sys; from bridge.cli import main; sys.exit(main())",
                 *args],
                capture_output=True,
                text=True,
                timeout=400,
            )  # fmt: skip
            assert done.returncode == 0, done.stdout + done.stderr
        yield conns
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()


def _scenario(conns: list[str], tmp: Path) -> Path:
    doc = yaml.safe_load((ROOT / "scenarios" / "sitl_arduplane.yaml").read_text())
    ext = [v for v in doc["vehicles"] if v.get("source") == "external"]
    ext[0]["connection"] = conns[0]
    if len(conns) > 1:
        doc["vehicles"].append(
            {
                "id": 2,
                "lane": "loiter",
                "slot": "auto",
                "source": "external",
                "connection": conns[1],
                "profile": "arduplane",
            }
        )
        for v in doc["vehicles"]:  # the simulated traffic makes room for sysid 2
            if v.get("source") != "external" and v["id"] == 2:
                v["id"] = 14
        doc["requests"].append({"vehicle": 2, "reinsert_after_s": 0})
        doc["duration_s"] = 300
    path = tmp / "sitl.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.mark.parametrize("instances", [1, 2])
# Takeoff (about a minute at 1x) and up to 300 s of scenario at the SITL's speedup.
@pytest.mark.timeout(int(240 + 400 / SPEEDUP))
def test_arduplane_sitl_joins_is_reinserted_and_released(tmp_path: Path, instances: int) -> None:
    with arduplane(instances, tmp_path) as conns:
        sc = load_scenario(_scenario(conns, tmp_path))
        res = run_scenario(sc, RunOptions(lockstep=False, speedup=SPEEDUP, quiet=True))
    r = res.results
    print(format_timeline(res))  # the figures, with pytest -s
    for e in r["events"]:
        if e["event"] in ("slot_chosen", "join_holding", "join_coming_in"):
            print(f"  {e}")
    for d in r["decisions"]:  # and why a pass of D was deferred
        for why in d.get("rejected", []) if d["kind"] == "defer" else []:
            print(f"  vehicle {d['vehicle']} at {d['t_s']:.2f} s: {why}")
    for sid, track in r["loiter_tracking"].items():
        print(f"  vehicle {sid} in its slot: {track}")
    print(f"  separation estimate: {r['min_separation_estimate']}")
    assert r["ok"], format_timeline(res)
    d_s = sc.design.params.safety_distance_m
    ids = [v.id for v in sc.external]
    joins = {j["vehicle"]: j for j in r["joins"]}
    merges = {e["vehicle"]: e for e in r["events"] if e["event"] == "merged"}
    for sid in ids:
        assert joins[sid]["took_s"] < 60.0, joins[sid]
        assert abs(merges[sid]["cross_track_m"]) < 5.0, merges[sid]
        assert abs(merges[sid]["t_s"] - merges[sid]["planned_t_s"]) < 1.0, merges[sid]
    for sid in ids:  # in its slot: the bar on the loiter circle at V_s
        track = r["loiter_tracking"][str(sid)]
        assert track["cross_track_max_m"] < 3.0 and track["slot_error_max_m"] < 5.0, track
    assert r["min_separation_estimate"]["m"] >= d_s
    assert not r["refusals"]
    released = [e for e in r["events"] if e["event"] == "release_unacknowledged"]
    assert not released, released
