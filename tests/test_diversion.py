"""Incoming diversion and operator commands through the operator desk, in process and
in lockstep (deterministic): a main-lane UAV diverted into a free slot reaches I on
time and keeps its slot, can be reinserted again, and the refusals say why; then a
seeded campaign of random operator command sequences (reinsert, divert, cancel, hold,
resume at random times) over random traffic, every one held to d_s on the simulator's
truth, every command answered and in the audit log."""

from __future__ import annotations

import dataclasses
import os
import random
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from bridge.in_process import fly_in_process
from bridge.scenario import Scenario, ScenarioError, load_scenario, parse_scenario
from bridge.serve.audit import AuditLog, read_audit
from bridge.serve.desk import Answer, OperatorDesk
from bridge.station import Station

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "scenarios" / "serve" / "sim.yaml"


def fly(
    sc: Scenario,
    script: dict[int, tuple[str, int | None]],
    audit: Path,
    early: bool = False,
) -> tuple[Any, list[tuple[float, str, int | None, Answer]]]:
    """Fly ``sc`` in process, giving the desk ``script[step] = (command, vehicle)``
    after that guidance step; the run and every answer. ``early``: stop once the
    guidance has been settled for 5 s after the script's last command (a campaign's
    early stop: from then on the separation cannot fall)."""
    answers: list[tuple[float, str, int | None, Answer]] = []
    desk: list[OperatorDesk] = []

    def on_step(st: Station) -> None:
        if not desk:
            desk.append(OperatorDesk(st, AuditLog(audit)))
        if st.steps in script:
            cmd, vehicle = script[st.steps]
            fn: Callable[..., Answer] = getattr(desk[0], cmd)
            answers.append((st.t, cmd, vehicle, fn() if vehicle is None else fn(vehicle)))

    with open(os.devnull, "w") as quiet:
        run = fly_in_process(
            sc,
            on_step=on_step,
            log=quiet,
            stop_when_settled_s=5.0 if early else None,
            settled_from_s=max(script, default=0) * 0.1,
        )
    if desk:
        desk[0].audit.close()
    return run, answers


def events(run: Any, name: str, vehicle: int | None = None) -> list[dict[str, Any]]:
    return [
        e.to_json()
        for e in run.station.report.events
        if e.event == name and (vehicle is None or e.vehicle == vehicle)
    ]


def test_a_diverted_uav_enters_its_free_slot_on_time_and_can_leave_again(tmp_path: Path) -> None:
    sc = dataclasses.replace(load_scenario(CONFIG, service=True), duration_s=170.0)
    d_s = sc.design.params.safety_distance_m
    script: dict[int, tuple[str, int | None]] = {
        20: ("divert", 11),  # a loiter vehicle: refused
        50: ("divert", 6),  # 53 m ahead of 7: turning off at E would bring 7 within d_s
        60: ("divert", 7),
        70: ("divert", 7),  # diverted already
        900: ("divert", 1),  # past E
    }
    run, answers = fly(sc, script, tmp_path / "audit.jsonl")
    by = {(cmd, v, round(t)): a for t, cmd, v, a in answers}
    assert not by[("divert", 11, 2)].accepted and "loiter vehicle" in by[("divert", 11, 2)].reason
    refused6 = by[("divert", 6, 5)]
    assert not refused6.accepted and "no plan keeps d_s + buffer" in refused6.reason
    assert "asked again" in refused6.reason and "before E" in refused6.reason
    assert any("6 and 7" in r for r in refused6.detail["rejected"])
    ok7 = by[("divert", 7, 6)]
    assert ok7.accepted, ok7.reason
    assert "diverted already" in by[("divert", 7, 7)].reason
    assert "past E" in by[("divert", 1, 90)].reason
    (diverted,) = events(run, "diverted", 7)
    (left,) = events(run, "left_main_lane", 7)
    (entered,) = events(run, "entered_loiter", 7)
    assert abs(left["t_s"] - diverted["leave_main_t_s"]) < 0.5
    assert entered["slot"] == ok7.detail["slot"] == diverted["slot"]
    assert abs(entered["t_s"] - entered["planned_t_s"]) < 0.5
    assert abs(entered["along_error_m"]) < 3.0 and abs(entered["cross_track_m"]) < 3.0
    track = run.station.loiter_tracking()[7]
    assert track["slot_error_max_m"] < 5.0 and track["cross_track_max_m"] < 3.0
    assert run.simulator.closest is not None and run.simulator.closest[0] >= d_s
    # Every answer in the audit log.
    audit = [a for a in read_audit(tmp_path / "audit.jsonl") if a["record"] == "command"]
    assert [(a["command"], a["vehicle"], a["accepted"]) for a in audit] == [
        (cmd, v, a.accepted) for _, cmd, v, a in answers
    ]


def test_a_diverted_uav_is_reinserted_later(tmp_path: Path) -> None:
    sc = dataclasses.replace(load_scenario(CONFIG, service=True), duration_s=150.0)
    script: dict[int, tuple[str, int | None]] = {60: ("divert", 7), 700: ("reinsert", 7)}
    run, answers = fly(sc, script, tmp_path / "audit.jsonl")
    assert all(a.accepted for _, _, _, a in answers), [a.reason for *_, a in answers]
    assert events(run, "entered_loiter", 7) and events(run, "left_loiter", 7)
    (merged,) = events(run, "merged", 7)
    assert abs(merged["t_s"] - merged["planned_t_s"]) < 1.0
    assert run.simulator.closest[0] >= sc.design.params.safety_distance_m


def test_no_free_slot_no_diversion(tmp_path: Path) -> None:
    doc = yaml.safe_load(CONFIG.read_text())
    doc["vehicles"] += [
        {"id": 15, "lane": "loiter", "slot": 1},
        {"id": 16, "lane": "loiter", "slot": 4},
    ]
    doc["duration_s"] = 10
    sc = parse_scenario(yaml.safe_dump(doc), "full.yaml")
    _, answers = fly(sc, {5: ("divert", 6), 6: ("hold", None), 7: ("divert", 7)}, tmp_path / "a")
    assert "no free slot" in answers[0][3].reason and not answers[0][3].accepted
    assert "asked again until t = " in answers[0][3].reason
    assert "held" in answers[2][3].reason and not answers[2][3].accepted


# -- the campaign ----------------------------------------------------------------------


def random_scenario(rng: random.Random) -> Scenario:
    """A corridor like the paper's with random traffic: 6-12 main-lane UAVs, spacing from
    d_s + 0.5 to 2 d_s and some larger gaps, 1-5 loiter UAVs in random slots."""
    d_s = rng.choice([40.0, 50.0])
    n_slots = rng.choice([6, 8])
    vehicles: list[dict[str, Any]] = []
    x = rng.uniform(-500.0, -250.0)
    for i in range(rng.randint(6, 12)):
        vehicles.append({"id": i + 1, "lane": "main", "x_m": round(x, 2)})
        gap = rng.uniform(d_s + 0.5, 2.0 * d_s) if rng.random() < 0.8 else rng.uniform(150, 400)
        x -= gap
    slots = rng.sample(range(n_slots), rng.randint(1, min(5, n_slots - 1)))
    for k, slot in enumerate(slots):
        vehicles.append({"id": 50 + k, "lane": "loiter", "slot": slot})
    doc = {
        "name": "operator-campaign",
        "duration_s": 150,
        "corridor": {
            "origin": {"lat_deg": 21.25, "lon_deg": 81.63, "alt_m": 100},
            "main_lane_bearing_deg": round(rng.uniform(0, 360), 1),
            "slots": n_slots,
            "safety_distance_m": d_s,
            "speed_min_m_s": 15,
            "speed_max_m_s": 35,
            "main_lane_speed_m_s": 25,
            "slot_speed_m_s": 25,
            "transit_link_radius_m": 80,
            "patch_length_m": 420,
            "slot_phase_deg": round(rng.uniform(0, 360), 2),
        },
        "vehicles": vehicles,
    }
    return parse_scenario(yaml.safe_dump(doc), "campaign.yaml")


def random_script(rng: random.Random, sc: Scenario) -> dict[int, tuple[str, int | None]]:
    """4-10 commands at random steps: reinsert and cancel of loiter UAVs, divert of
    main-lane UAVs, hold and resume (unknown states included: a command on a vehicle in
    any phase, a resume while not held)."""
    loiter = [v.id for v in sc.vehicles if v.lane == "loiter"]
    main = [v.id for v in sc.vehicles if v.lane == "main"]
    script: dict[int, tuple[str, int | None]] = {}
    for _ in range(rng.randint(4, 10)):
        step = rng.randint(1, 1100)
        kind = rng.choices(["reinsert", "divert", "cancel", "hold", "resume"], [4, 4, 1, 1, 1])[0]
        if kind in ("hold", "resume"):
            script[step] = (kind, None)
        elif kind == "divert":
            script[step] = (kind, rng.choice(main + loiter[:1]))
        else:
            script[step] = (kind, rng.choice(loiter + main[:1]))
    return script


CAMPAIGN = 100


@pytest.mark.slow
@pytest.mark.timeout(900)  # minutes of draws, beside the other tests in CI
def test_random_operator_sequences_keep_separation(tmp_path: Path) -> None:
    lost: list[str] = []
    accepted = {"reinsert": 0, "divert": 0}
    diverted = entered = merged = stopped = 0
    flown = 0.0
    for seed in range(CAMPAIGN):
        rng = random.Random(seed)
        sc = random_scenario(rng)
        script = random_script(rng, sc)
        audit = tmp_path / f"audit{seed}.jsonl"
        run, answers = fly(sc, script, audit, early=True)
        if run.stopped is not None:
            # Settled for 5 s, counted from the script's last command on.
            assert run.stopped[0] >= max(script) * 0.1 + 5.0 - 1e-6, (seed, run.stopped)
            stopped += 1
            flown += run.stopped[0]
        else:
            flown += sc.duration_s
        d_s = sc.design.params.safety_distance_m
        closest = run.simulator.closest
        if closest is not None and closest[0] < d_s - 0.5:
            lost.append(f"seed {seed}: {closest} (d_s {d_s:g})")
        # Every command answered, and in the audit log in order.
        assert len(answers) == len(script)
        logged = [a for a in read_audit(audit) if a["record"] == "command"] if answers else []
        assert [(a["command"], a.get("vehicle")) for a in logged] == [
            (cmd, v) for _, cmd, v, _ in answers
        ], seed
        for _, cmd, _, a in answers:
            assert a.reason, (seed, cmd)
            if a.accepted and cmd in accepted:
                accepted[cmd] += 1
        diverted += len(events(run, "diverted"))
        entered += len(events(run, "entered_loiter"))
        merged += len(events(run, "merged"))
        assert not run.station.report.refusals, seed
    print(
        f"{CAMPAIGN} sequences: {accepted} accepted, {diverted} diverted, {entered} entered the "
        f"loiter, {merged} merged; {stopped} stopped early, {flown:.0f} s flown; lost: {lost}"
    )
    assert not lost
    assert accepted["divert"] >= 20 and accepted["reinsert"] >= 20  # the campaign bites


def test_scripted_diversions_in_scenario_files() -> None:
    base = yaml.safe_load((ROOT / "scenarios" / "divert.yaml").read_text())
    sc = parse_scenario(yaml.safe_dump(base), "divert.yaml")
    assert [(d.vehicle, d.divert_after_s) for d in sc.diversions] == [(8, 4.0), (10, 6.0)]
    assert [r.vehicle for r in sc.requests] == [21]
    for bad, key in [
        ({"vehicle": 21, "divert_after_s": 3}, "only main-lane vehicles can be diverted"),
        ({"vehicle": 1, "reinsert_after_s": 3}, "only loiter vehicles can be reinserted"),
        ({"vehicle": 8, "reinsert_after_s": 3}, "only loiter vehicles"),
        ({"vehicle": 10, "divert_after_s": -1}, "expected a number >= 0"),
        ({"vehicle": 10, "divert_after_s": 1, "reinsert_after_s": 1}, "unknown key"),
    ]:
        doc = dict(base, requests=[*base["requests"][:1], bad])
        with pytest.raises(ScenarioError, match=key):
            parse_scenario(yaml.safe_dump(doc), "divert.yaml")
    dup = dict(base, requests=[*base["requests"], {"vehicle": 10, "divert_after_s": 9}])
    with pytest.raises(ScenarioError, match="already has a request"):
        parse_scenario(yaml.safe_dump(dup), "divert.yaml")


def test_the_shipped_diversion_scenario(tmp_path: Path) -> None:
    sc = load_scenario(ROOT / "scenarios" / "divert.yaml")
    run, _ = fly(sc, {}, tmp_path / "audit.jsonl")
    refused = events(run, "divert_refused", 8)
    assert refused and "no plan keeps" in refused[0]["reason"]
    assert "from E" in refused[-1]["reason"]  # tried until too close to E
    (entered,) = events(run, "entered_loiter", 10)
    assert abs(entered["t_s"] - entered["planned_t_s"]) < 0.5
    assert events(run, "merged", 21)
    assert run.simulator.closest[0] >= sc.design.params.safety_distance_m
