"""Monte Carlo sweeps: specs, seeded draws, campaigns on a local and an external
dask cluster."""

from __future__ import annotations

import itertools
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from bridge.cli import main
from bridge.scenario import load_scenario, parse_scenario
from bridge.sweep.families import (
    RECOVERY_MARGIN_M,
    SweepSpec,
    SweepSpecError,
    draw,
    load_sweep,
    parse_sweep,
)

ROOT = Path(__file__).resolve().parent.parent
CI_SWEEP = ROOT / "scenarios" / "sweeps" / "ci.yaml"
SHIPPED = sorted((ROOT / "scenarios" / "sweeps").glob("*.yaml"))


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_sweeps_parse_and_their_draws_are_scenarios(path: Path) -> None:
    spec = load_sweep(path)
    for k in range(8):
        d = draw(spec, k)
        assert d.text == draw(spec, k).text  # the same draw every time
        sc = parse_scenario(d.text, f"draw {k}")
        joiners = {v.id for v in sc.vehicles if v.joins}
        assert sum(1 for r in sc.requests if r.vehicle not in joiners) == d.leavers


@pytest.mark.parametrize(
    "text,where",
    [
        ("name: x\ndraws: 3\nfamilies: []\n", "families"),
        ("name: x\ndraws: 0\nfamilies: [{name: a}]\n", "draws"),
        ("name: x\ndraws: 3\nfamilies: [{name: a, slots: [9, 4]}]\n", "families[0].slots"),
        ("name: x\ndraws: 3\nfamilies: [{name: a, traffic: [jam]}]\n", "families[0].traffic"),
        ("name: x\ndraws: 3\nfamilies: [{name: a, colour: red}]\n", "families[0]"),
        ("name: x\ndraws: 3\nfamilies: [{name: a, leavers: [5, 5], slots: [4, 4]}]\n", "leavers"),
        ("name: x\ndraw: 3\nfamilies: [{name: a}]\n", "unknown key"),
        ("name: x\ndraws: 3\nfamilies: [{name: a, faults: 'loss=2'}]\n", "families[0].faults"),
        ("name: x\ndraws: 3\nfamilies: [{name: a, faults: 'seed=3'}]\n", "no seed here"),
        (
            "name: x\ndraws: 3\nfamilies: [{name: a, slots: [4, 6], leavers: [2, 2], "
            "joiners: [1, 3]}]\n",
            "families[0].joiners: more leavers and joiners than slots",
        ),
    ],
)
def test_bad_specs_name_the_file_and_the_key(text: str, where: str) -> None:
    with pytest.raises(SweepSpecError) as err:
        parse_sweep(text, "spec.yaml")
    assert "spec.yaml" in str(err.value) and where in str(err.value)


def test_joiners_start_off_every_lane_clear_of_the_lane_and_of_each_other() -> None:
    spec = parse_sweep(
        "name: j\nseed: 5\ndraws: 40\nfamilies: [{name: a, slots: [5, 8], leavers: [1, 2], "
        "joiners: [2, 3]}]\n",
        "j.yaml",
    )
    seen = 0
    for k in range(40):
        d = draw(spec, k)
        sc = parse_scenario(d.text, f"draw {k}")
        p, r_l = sc.design.params, sc.design.loiter_radius_m
        joiners = [v for v in sc.vehicles if v.joins]
        loiter = [v for v in sc.vehicles if v.lane == "loiter"]
        assert len(loiter) <= p.slots and d.params["joiners"] == len(joiners) >= 1
        starts = []
        for v in joiners:
            assert v.slot_auto and not v.external and v.start is not None
            x, y, _ = v.start
            dist = math.hypot(x, y)
            assert r_l + p.safety_distance_m + 20.0 <= dist <= r_l + p.safety_distance_m + 400.0
            assert sc.corridor.main_lane_y_m - y >= p.safety_distance_m + 200.0
            starts.append((x, y))
        for (ax, ay), (bx, by) in itertools.combinations(starts, 2):
            assert math.hypot(ax - bx, ay - by) >= p.safety_distance_m + 200.0
        seen += len(joiners)
    assert seen > 40


def _rows(path: Path) -> list[dict[str, object]]:
    import pyarrow.parquet as pq

    rows: list[dict[str, object]] = pq.read_table(path).to_pylist()
    return rows


@pytest.mark.slow
@pytest.mark.timeout(900)  # minutes of draws, beside the other tests in CI
def test_the_ci_campaign_keeps_separation_in_every_draw(tmp_path: Path) -> None:
    """At least 200 in-process draws: no separation loss, no refusal, no crash."""
    out = tmp_path / "ci"
    code = main(["sweep", str(CI_SWEEP), "--out", str(out), "--no-paper"])
    rows = _rows(out / "results.parquet")
    assert len(rows) == load_sweep(CI_SWEEP).draws >= 200
    lost = [(r["draw"], r["min_separation_m"], r["problems"]) for r in rows if r["lost"]]
    assert lost == []
    assert sum(int(r["refusals"]) for r in rows) == 0  # type: ignore[call-overload]
    assert all(r["error"] == "" for r in rows)
    assert (out / "summary.png").stat().st_size > 10_000
    assert not (out / "failures").exists()
    assert code == 0


@pytest.mark.slow
def test_a_sweep_runs_the_same_on_an_external_scheduler(tmp_path: Path) -> None:
    """A scheduler and a worker as separate processes, as on several machines."""
    sched_file = tmp_path / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    sched = subprocess.Popen(
        [*dask, "--host", "127.0.0.1", "--port", "0", "--scheduler-file", str(sched_file),
         "--no-dashboard"],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    worker = None
    try:
        for _ in range(600):
            if sched_file.exists() and sched_file.read_text().strip():
                break
            assert sched.poll() is None, "the dask scheduler exited"
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        worker = subprocess.Popen(
            [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nworkers", "1",
             "--nthreads", "1", "--no-dashboard"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        ext, local = tmp_path / "ext", tmp_path / "local"
        assert main(["sweep", str(CI_SWEEP), "--draws", "3", "--out", str(ext),
                     "--scheduler", address]) == 0  # fmt: skip
        assert main(["sweep", str(CI_SWEEP), "--draws", "3", "--out", str(local)]) == 0
        keys = ("draw", "min_separation_m", "pair", "kinds", "paper_min_separation_m")
        a = [{k: r[k] for k in keys} for r in _rows(ext / "results.parquet")]
        b = [{k: r[k] for k in keys} for r in _rows(local / "results.parquet")]
        assert a == b and len(a) == 3
    finally:
        for p in (worker, sched):
            if p is not None:
                p.terminate()
                p.wait(timeout=30)


@pytest.mark.slow
def test_a_family_with_faults_flies_its_draws_through_them() -> None:
    from bridge.sweep.campaign import run_draw

    spec = load_sweep(ROOT / "scenarios" / "sweeps" / "faults.yaml")
    d = draw(spec, 3)
    assert d.faults is not None and d.faults.seed == spec.seed * 1_000_003 + 3
    assert f"--faults {d.faults}" in d.text  # the replay line
    row = run_draw(spec, 3, paper=False)
    assert row["loop"] == "loopback" and row["faults"] == str(d.faults)
    assert row["error"] == "" and not row["lost"], row


def _closest_start_m(spec: SweepSpec, reaction_s: float = 0.0) -> float:
    """Over the spec's first 10 draws, the least margin over d_s any pair of main-lane
    UAVs comes to when the follower acts ``reaction_s`` late (plus the time its leader
    takes to slow to V_m: told V_m too, it slows as fast) and then brakes at the draw's
    rate (3 m/s2 on the simulator's airframe, the planned approach rate on a calibrated
    one)."""
    closest = math.inf
    for k in range(10):
        sc = parse_scenario(draw(spec, k).text, f"draw {k}")
        p = sc.design.params
        calibrated = sc.airframe != "sim"
        a = sc.planner.approach_accel_m_s2 if calibrated else 3.0
        main = sorted(
            (sc.initial_pose(v) for v in sc.vehicles if v.lane == "main"), key=lambda q: -q[0]
        )
        for (x1, _, _, v1), (x2, _, _, v2) in itertools.pairwise(main):
            closing = v2 - v1
            if closing <= 0.0:
                continue
            late_s = reaction_s + max(v1 - p.main_lane_speed_m_s, 0.0) / a
            least = x1 - x2 - closing * late_s - closing**2 / (2.0 * a)
            closest = min(closest, least - p.safety_distance_m)
    return closest


@pytest.mark.parametrize("reaction_s", [0.0, 1.0])
def test_no_draw_starts_a_pair_closing_faster_than_a_station_could_stop(
    reaction_s: float,
) -> None:
    spec = parse_sweep(
        "name: x\nseed: 4\ndraws: 10\nfamilies:\n"
        "  - {name: a, traffic: [packed], off_speed_share: 1.0, off_speed_m_s: 3.0,"
        f" reaction_s: {reaction_s}}}\n"
    )
    closest = _closest_start_m(spec, reaction_s)
    assert -0.25 - 1e-6 <= closest < 0.5  # some pairs start as close as can be saved


def test_on_a_calibrated_airframe_no_pair_starts_closing_faster_than_it_could_stop() -> None:
    """On the ArduPlane airframe (planned at 0.48 m/s2) the leader of a pair is told
    V_m too, and while it slows to it, as fast as its follower does, the pair closes as
    at the start: a draw counts that time. (ArduPlane airframe draw 1 of seed 1222
    started 0.63 m over d_s closing at 0.79 m/s, its leader 0.6 m/s over V_m, and came
    to 0.8 m under d_s.)"""
    spec = parse_sweep(
        "name: x\nseed: 5\ndraws: 10\nfamilies:\n"
        "  - {name: a, airframe: arduplane, traffic: [packed], off_speed_share: 1.0,"
        " off_speed_m_s: 1.5}\n"
    )
    closest = _closest_start_m(spec)
    assert -0.25 - 1e-6 <= closest < 0.5  # some pairs start as close as can be saved


_WIDE = """name: wide
seed: 20261221
draws: 400
families:
  - name: many-leavers
    weight: 2
    slots: [8, 14]
    safety_distance_m: [20, 120]
    speed_min_m_s: [10, 25]
    speed_span_m_s: [8, 30]
    main_speed_at: [0.15, 0.85]
    transit_link_radius_m: [30, 120]
    patch_length_m: [200, 1000]
    traffic: [sparse, dense, packed, gap]
    leavers: [4, 7]
    leaver_spacing_s: [0, 12]
    off_speed_share: 0.4
    off_speed_m_s: 2.5
  - name: leavers-and-diverters
    weight: 1
    slots: [5, 12]
    safety_distance_m: [20, 120]
    speed_min_m_s: [10, 25]
    speed_span_m_s: [8, 30]
    main_speed_at: [0.15, 0.85]
    transit_link_radius_m: [30, 120]
    patch_length_m: [200, 1000]
    traffic: [dense, packed, gap]
    leavers: [2, 4]
    leaver_spacing_s: [0, 3]
    diverters: [1, 4]
    off_speed_share: 0.4
    off_speed_m_s: 2.5
"""
"""A spec wider than the shipped ones (4-7 leavers, 2.5 m/s off V_m), as a user might
write: its draw 84 started main-lane UAV 62 2.2 m/s over V_m, 0.5 m over d_s behind
UAV 61, itself 0.3 m/s over V_m."""


def test_a_wide_draw_whose_leader_slowed_with_its_follower_keeps_separation() -> None:
    """Draw 84 of ``_WIDE`` came to 0.70 m under d_s at 0.9 s while the pair closed as
    at the start (the leader slowing to V_m, the follower too); counting the leader's
    slowing, the draw starts the follower slower. Its first 6 s, in process."""
    import dataclasses

    from bridge.runner import run_in_process
    from bridge.sweep.campaign import LOSS_ALLOWANCE_M

    sc = parse_scenario(draw(parse_sweep(_WIDE, "wide.yaml"), 84).text, "wide draw 84")
    res = run_in_process(dataclasses.replace(sc, duration_s=6.0))
    d_s = sc.design.params.safety_distance_m
    assert res["min_separation"]["m"] >= d_s - LOSS_ALLOWANCE_M, res["min_separation"]
    # With every vehicle heard at t = 0 (``Simulator.begin``), the station commands the
    # pair at once, as the draw's check assumes: the closest is the draw's own margin.
    assert res["min_separation"]["m"] >= d_s - RECOVERY_MARGIN_M - 0.01, res["min_separation"]


_EDGE = """name: edge
seed: 20261222
draws: 300
families:
  - name: tight-corridors
    weight: 2
    slots: [3, 6]
    safety_distance_m: [15, 150]
    speed_min_m_s: [9, 30]
    speed_span_m_s: [5, 35]
    main_speed_at: [0.05, 0.95]
    transit_link_radius_m: [20, 150]
    patch_length_m: [150, 1200]
    traffic: [sparse, dense, packed, gap]
    leavers: [1, 3]
    leaver_spacing_s: [0, 4]
    diverters: [0, 2]
    off_speed_share: 0.6
    off_speed_m_s: 3.0
    reaction_s: 0.1
  - name: big-rings
    weight: 1
    slots: [12, 16]
    safety_distance_m: [15, 60]
    speed_min_m_s: [15, 30]
    speed_span_m_s: [10, 30]
    main_speed_at: [0.05, 0.95]
    transit_link_radius_m: [20, 150]
    patch_length_m: [150, 1200]
    traffic: [dense, packed, gap]
    leavers: [3, 8]
    leaver_spacing_s: [0, 2]
    diverters: [0, 3]
    off_speed_share: 0.6
    off_speed_m_s: 3.0
    reaction_s: 0.1
"""
"""Another spec wider than the shipped ones (60 % of the main-lane UAVs up to 3 m/s off
V_m, packed traffic behind big loiter rings), as flown on 2026-12-21: its draw 92 put
a UAV 1.9 m/s over V_m 0.54 m over d_s behind one at V_m that was itself 1.6 m over d_s
behind a UAV 2.9 m/s under V_m."""


def test_a_train_whose_middle_uav_is_slowed_under_v_m_starts_its_follower_slower() -> None:
    """The guard slows the middle UAV of ``_EDGE`` draw 92's train under V_m while the
    slow one ahead speeds up; the one behind closes all that while, longer than the
    closed-form rule (the leader no slower than V_m) counts. ``trains`` works the
    leader's speeds out and starts the follower slower: its first 4 s, in process, keep
    within the draw's margin (0.54 m under d_s at 0.74 s before)."""
    import dataclasses

    import yaml

    from bridge.runner import run_in_process
    from bridge.sweep import trains

    v_m, d_s, a = 36.46, 48.862, 3.0
    slow = trains.plain_speeds(33.536, v_m, 0.1, a)
    plain = trains.plain_speeds(v_m, v_m, 0.1, a)
    middle = trains.guarded_speeds(v_m, plain, slow, 50.48, d_s, v_m, 0.1, a)
    assert trains.slows_under_plain(middle, plain)
    assert 34.5 < middle.min() < 36.0  # the guard took it 0.84 m/s under V_m in flight
    start = trains.fastest_start(middle, 49.403, d_s, v_m, 0.1, a, RECOVERY_MARGIN_M, 38.359, 24.0)
    assert 36.46 < start < 38.2  # the closed form allowed 38.359

    made = draw(parse_sweep(_EDGE, "edge.yaml"), 92)
    starts = {v["id"]: v.get("speed_m_s", v_m) for v in yaml.safe_load(made.text)["vehicles"]}
    assert (starts[66], starts[67]) == (33.536, v_m) and starts[68] < 38.2
    sc = parse_scenario(made.text, "edge draw 92")
    res = run_in_process(dataclasses.replace(sc, duration_s=4.0))
    assert res["min_separation"]["m"] >= d_s - RECOVERY_MARGIN_M, res["min_separation"]


_OUTCOME = (
    "ok", "min_separation_m", "pair", "pair_phases", "kinds", "refusals", "merged",
    "never_merged", "merge_errors_s", "off_plan", "lost",
)  # fmt: skip
"""(Not the time of the closest approach: once settled a pair keeps its distance, and
the full flight may see the same minimum again, later.)"""


@pytest.mark.slow
@pytest.mark.parametrize("index", [0, 4, 10])
def test_an_early_stop_keeps_every_figure_of_the_draw(index: int) -> None:
    """Stopped once settled, a draw has the outcome of the full flight; the paper
    rule's flight, stopped at its first loss, still says it lost."""
    from bridge.sweep.campaign import run_draw

    spec = load_sweep(ROOT / "scenarios" / "sweeps" / "traffic.yaml")
    full = run_draw(spec, index, early=False)
    early = run_draw(spec, index, early=True)
    assert {k: early[k] for k in _OUTCOME} == {k: full[k] for k in _OUTCOME}
    assert early["paper_lost"] == full["paper_lost"]
    assert full["flown_s"] == full["duration_s"]
    assert early["flown_s"] < early["duration_s"]  # these draws settle before their end
    if full["paper_lost"]:
        assert early["paper_min_separation_m"] >= full["paper_min_separation_m"]


def test_the_paper_rule_is_flown_on_one_draw_in_paper_every() -> None:
    """``--paper-every N``: draws 0, N, 2N ... carry the paper rule's figures, the
    others None (left out of its loss rate); the service's own flight is the same."""
    from bridge.sweep.campaign import run_draw, summarize

    spec = load_sweep(ROOT / "scenarios" / "sweeps" / "ci.yaml")
    skipped = run_draw(spec, 3, paper_every=2)
    assert skipped["paper_lost"] is None and skipped["paper_min_separation_m"] is None
    flown = run_draw(spec, 3, paper_every=3)
    assert flown["paper_min_separation_m"] is not None
    assert {k: skipped[k] for k in _OUTCOME} == {k: flown[k] for k in _OUTCOME}
    assert summarize([skipped, flown])["paper_draws"] == 1
    with pytest.raises(ValueError, match="paper_every"):
        run_draw(spec, 3, paper_every=0)


@pytest.mark.parametrize("loop", ["in-process", "udp"])
def test_settled_waits_for_every_merge_and_for_the_room_to_be_given_back(loop: str) -> None:
    from bridge.runner import Loop, RunOptions, run_scenario
    from bridge.scenario import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "paper_case1.yaml")
    res = run_scenario(sc, RunOptions(loop=Loop(loop), quiet=True, stop_when_settled_s=5.0))
    assert res.ok, res.results["problems"]
    stopped = res.results["run"]["stopped"]
    merged = [e["t_s"] for e in res.results["events"] if e["event"] == "merged"]
    speeds = [e["t_s"] for e in res.results["events"] if e["event"] == "speed_command"]
    assert merged and stopped["t_s"] >= max(merged + speeds) + 5.0
    assert stopped["why"] == "settled for 5 s"
    full = run_scenario(sc, RunOptions(loop=Loop.IN_PROCESS, quiet=True))
    assert res.results["min_separation"] == full.results["min_separation"]
    assert res.results["decisions"] == full.results["decisions"]
    with pytest.raises(ValueError, match="in-process and UDP loops only"):
        run_scenario(sc, RunOptions(loop=Loop.LOOPBACK, stop_when_settled_s=5.0))


@pytest.mark.slow
def test_a_campaign_resumes_from_its_rows_and_refuses_another_campaigns(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from bridge.sweep import campaign
    from bridge.sweep.campaign import ROWS_FILE, CampaignError, run_campaign

    spec = load_sweep(CI_SWEEP)
    out = tmp_path / "ci"
    first = run_campaign(spec, out, draws=2, paper=False, workers=1, progress=None)
    assert [r["draw"] for r in first] == [0, 1]
    lines = (out / ROWS_FILE).read_text().splitlines()
    assert len(lines) == 3 and json.loads(lines[0])["campaign"] == spec.name
    # A kill mid-write leaves a cut line: dropped, and that draw is flown again.
    (out / ROWS_FILE).write_text("\n".join([*lines[:2], lines[2][:40]]) + "\n")
    flown: list[int] = []
    rows = run_campaign(
        spec, out, draws=4, paper=False, workers=1, progress=None, resume=True,
        on_row=lambda r: flown.append(int(r["draw"])),
    )  # fmt: skip
    assert sorted(flown) == [1, 2, 3]
    assert [r["draw"] for r in rows] == [0, 1, 2, 3]
    assert [r["min_separation_m"] for r in rows[:2]] == [r["min_separation_m"] for r in first]
    assert len(_rows(out / "results.parquet")) == 4
    with pytest.raises(CampaignError, match="paper"):
        run_campaign(spec, out, draws=4, paper=True, workers=1, progress=None, resume=True)
    code = main(["sweep", str(CI_SWEEP), "--draws", "4", "--out", str(out), "--resume",
                 "--full-duration", "--no-paper"])  # fmt: skip
    assert code == 2
    # Rows flown by other code are another campaign's.
    assert json.loads(lines[0])["code_sha256"] == campaign.code_fingerprint()
    monkeypatch.setattr(campaign, "code_fingerprint", lambda: "0" * 16)
    with pytest.raises(CampaignError, match="code_sha256"):
        run_campaign(spec, out, draws=4, paper=False, workers=1, progress=None, resume=True)


@pytest.mark.slow  # six campaign draws, flown whole and in two slices (about 20 s)
def test_a_campaign_flown_in_slices_is_the_campaign_flown_whole(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--first K`` flies draws K..N-1 only (on another machine, another day), and
    ``sweep-report`` merges the slices: the same rows as one campaign of every draw,
    with the draws covered named; slices of other campaigns, or overlapping, are
    refused with the file and what differs."""
    from bridge.sweep import campaign
    from bridge.sweep.campaign import ROWS_FILE, CampaignError, merge_slices, run_campaign

    spec = load_sweep(CI_SWEEP)
    whole = run_campaign(spec, tmp_path / "whole", draws=3, paper=False, workers=1, progress=None)
    assert main(["sweep", str(CI_SWEEP), "--draws", "1", "--no-paper", "--workers", "1",
                 "--out", str(tmp_path / "a")]) == 0  # fmt: skip
    assert main(["sweep", str(CI_SWEEP), "--draws", "3", "--first", "1", "--no-paper",
                 "--workers", "1", "--out", str(tmp_path / "b")]) == 0  # fmt: skip
    capsys.readouterr()
    header, rows = merge_slices([tmp_path / "b" / ROWS_FILE, tmp_path / "a" / ROWS_FILE])
    assert "first" not in header and header["campaign"] == spec.name
    drop = ("wall_s",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in rows] == [
        {k: v for k, v in r.items() if k not in drop} for r in whole
    ]
    assert main(["sweep-report", str(tmp_path / "a"), str(tmp_path / "b"),
                 "--out", str(tmp_path / "merged")]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "3 draws from 2 file(s): 0-2" in out and '"lost": 0' in out
    assert len(_rows(tmp_path / "merged" / "results.parquet")) == 3
    # Overlapping slices, and a slice of another campaign.
    with pytest.raises(CampaignError, match="draw 1 is in"):
        merge_slices([tmp_path / "whole" / ROWS_FILE, tmp_path / "b" / ROWS_FILE])
    run_campaign(spec, tmp_path / "paper", draws=4, first=3, workers=1, progress=None)
    assert main(["sweep-report", str(tmp_path / "a"), str(tmp_path / "paper")]) == 2
    assert "paper_every" in capsys.readouterr().err
    monkeypatch.setattr(campaign, "code_fingerprint", lambda: "0" * 16)
    run_campaign(spec, tmp_path / "c", draws=4, first=3, paper=False, workers=1, progress=None)
    with pytest.raises(CampaignError, match="code_sha256"):
        merge_slices([tmp_path / "a" / ROWS_FILE, tmp_path / "c" / ROWS_FILE])
    with pytest.raises(CampaignError, match="first draw 4"):
        run_campaign(spec, tmp_path / "d", draws=4, first=4, workers=1, progress=None)


@pytest.mark.slow
def test_a_sweep_stopped_by_sigterm_keeps_its_draws_and_resumes(tmp_path: Path) -> None:
    """SIGTERM (a batch system, systemd) stops a campaign like Ctrl-C: the table and the
    plot of the draws done are written, and ``--resume`` flies only the rest."""
    import signal

    out = tmp_path / "ci"
    cmd = [sys.executable, "-m", "bridge.cli", "sweep", str(CI_SWEEP), "--out", str(out),
           "--no-paper", "--workers", "1", "--draws", "40"]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    rows_file = out / "rows.jsonl"
    for _ in range(1200):
        if rows_file.exists() and len(rows_file.read_text().splitlines()) >= 3:
            break
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert b"interrupted by SIGTERM" in err and b"--resume continues" in err
    done = len(_rows(out / "results.parquet"))
    assert 2 <= done < 40
    flown: list[int] = []
    from bridge.sweep.campaign import run_campaign

    rows = run_campaign(
        load_sweep(CI_SWEEP), out, draws=done + 1, paper=False, workers=1, progress=None,
        resume=True, on_row=lambda r: flown.append(int(r["draw"])),
    )  # fmt: skip
    assert len(rows) == done + 1 and len(flown) <= 2


@pytest.mark.slow
def test_a_leaver_still_on_its_way_at_the_end_is_flown_on_to_its_merge() -> None:
    """Draw 100 of the traffic families: deferrals push its last leaver's decision so
    late that the planned merge (155 s) falls after the draw's 143 s. The draw is flown
    again, on past that merge, and every leaver merges (the row was one never merged,
    its reason the planned merge after the run's end)."""
    from bridge.sweep.campaign import MERGE_GRACE_S, run_draw

    spec = load_sweep(ROOT / "scenarios" / "sweeps" / "traffic.yaml")
    assert parse_scenario(draw(spec, 100).text, "traffic draw 100").duration_s == 143.0
    row = run_draw(spec, 100, paper=False)
    assert row["never_merged"] == 0 and row["merged"] == 3 and row["ok"], row
    assert 155.0 + MERGE_GRACE_S <= row["duration_s"] <= 156.0 + MERGE_GRACE_S


def test_a_draw_whose_leaver_plans_its_merge_after_the_end_is_flown_on_to_it() -> None:
    """``_EDGE`` draw 46: a leaver deferred until it decided ``end`` at 148 s, its merge
    planned at 234 s, after the draw's 209 s. Counted as never merged before; the draw
    is now flown again to 15 s past that merge, and the leaver merges."""
    from bridge.sweep.campaign import MERGE_GRACE_S, run_draw

    spec = parse_sweep(_EDGE, "edge.yaml")
    drawn = parse_scenario(draw(spec, 46).text, "edge draw 46").duration_s
    row = run_draw(spec, 46, paper=False)
    assert row["never_merged"] == 0 and row["ok"], row["never_merged_reasons"]
    assert drawn < row["duration_s"] <= drawn + 200 + MERGE_GRACE_S


def test_a_merge_planned_within_the_grace_of_the_end_extends_the_flight() -> None:
    """A leaver that has not merged extends the flight when its last decision planned
    the merge after the end, or less than ``MERGE_GRACE_S`` before it (behind a lossy
    link a merge runs seconds late: faults2 spec draw 30, 35 % loss each way, planned at
    90.1 s in a 92 s draw, merged at 96.9 s); a leaver that merged, or one planned well
    before the end, does not."""
    import dataclasses

    from bridge.sweep.campaign import MERGE_GRACE_S, _late_merge_s

    sc = dataclasses.replace(
        load_scenario(ROOT / "scenarios" / "paper_case1.yaml"), duration_s=92.0
    )

    def res(merge_t_s: float, merged: bool) -> dict[str, Any]:
        events = [{"vehicle": 7, "event": "merged", "t_s": merge_t_s}] if merged else []
        decisions = [
            {"vehicle": 7, "kind": "defer", "t_s": 12.0, "merge_t_s": None},
            {"vehicle": 7, "kind": "front", "t_s": 80.6, "merge_t_s": merge_t_s},
        ]
        return {"events": events, "decisions": decisions}

    assert _late_merge_s(sc, res(90.124, merged=False)) == 90.124
    assert _late_merge_s(sc, res(150.0, merged=False)) == 150.0
    assert _late_merge_s(sc, res(92.0 - MERGE_GRACE_S - 0.5, merged=False)) is None
    assert _late_merge_s(sc, res(90.124, merged=True)) is None
