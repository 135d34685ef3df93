"""The operator service (``loiter-sitl serve``): its configuration, its token, its HTTP
API and WebSocket against a real service (the simulator as its own process over UDP,
sped up), its audit log, and the command line stopped by SIGTERM. Separation is held
on the simulator's truth."""

from __future__ import annotations

import json
import os
import signal
import socket
import stat
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from fastapi.testclient import TestClient

from bridge.report import truth_separation
from bridge.scenario import ScenarioError, load_scenario
from bridge.serve.app import create_app
from bridge.serve.audit import read_audit
from bridge.serve.service import Service, ServiceOptions, read_or_make_token
from sim.logs import read_truth

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "scenarios" / "serve" / "sim.yaml"
TOKEN = "test-token-0123456789abcdef"
SPEEDUP = 5.0


def test_a_service_config_has_no_duration_and_no_requests(tmp_path: Path) -> None:
    scenario = (ROOT / "scenarios" / "paper_case1.yaml").read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(scenario)
    with pytest.raises(ScenarioError) as err:
        load_scenario(bad, service=True)
    assert "duration_s" in str(err.value) and "bad.yaml" in str(err.value)
    sc = load_scenario(CONFIG, service=True)
    assert sc.duration_s == float("inf") and not sc.requests
    with pytest.raises(ScenarioError, match="duration_s"):
        load_scenario(CONFIG)  # and it is not a scenario: it has no end


@pytest.mark.parametrize(
    "path", sorted((ROOT / "scenarios" / "serve").glob("*.yaml")), ids=lambda p: p.name
)
def test_shipped_service_configs_load(path: Path) -> None:
    sc = load_scenario(path, service=True)
    assert sc.vehicles and not sc.requests and not sc.diversions


def test_token_file_made_private_or_read(tmp_path: Path) -> None:
    path = tmp_path / "token"
    token, made = read_or_make_token(path)
    assert made and len(token) >= 16
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert read_or_make_token(path) == (token, False)
    short = tmp_path / "short"
    short.write_text("abc\n")
    with pytest.raises(ValueError, match="at least 16"):
        read_or_make_token(short)


@pytest.fixture
def service(tmp_path: Path) -> Iterator[Service]:
    sc = load_scenario(CONFIG, service=True)
    opts = ServiceOptions(
        speedup=SPEEDUP, audit_path=tmp_path / "audit.jsonl", truth_path=tmp_path / "truth"
    )
    svc = Service(sc, opts, open(os.devnull, "w"))  # noqa: SIM115
    svc.start()
    try:
        yield svc
    finally:
        svc.stop("test over")


def wait_for(what: Callable[[], Any], timeout_s: float = 60.0, every_s: float = 0.1) -> Any:
    """Poll ``what`` until it returns something truthy (the service runs in real time)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = what()
        if got:
            return got
        time.sleep(every_s)
    raise AssertionError(f"not within {timeout_s} s")


def auth(token: str = TOKEN) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@pytest.mark.slow
def test_api_answers_every_command_and_a_reinsertion_merges(
    service: Service, tmp_path: Path
) -> None:
    client = TestClient(create_app(service, TOKEN))
    corridor = client.get("/api/corridor").json()
    assert corridor["slots"] == 6 and set(corridor["lanes"]) >= {"main", "loiter", "out_link"}

    def all_heard() -> dict[str, Any] | None:
        st: dict[str, Any] = client.get("/api/state").json()
        return st if all(v["heard"] for v in st["vehicles"]) else None

    state = wait_for(all_heard)
    assert state["running"]
    assert len(state["slots"]) == 6
    # OpenAPI and its docs page.
    paths = client.get("/openapi.json").json()["paths"]
    assert {"/api/vehicles/{vehicle}/reinsert", "/api/hold", "/api/resume"} <= set(paths)
    assert client.get("/docs").status_code == 200
    # Tokens.
    assert client.post("/api/hold").status_code == 401
    r = client.post("/api/hold", headers=auth("not-the-token-at-all"))
    assert r.status_code == 401 and r.json()["detail"] == "wrong token"
    # Bad bodies and unknown vehicles: clear 4xx answers that say what was wrong.
    r = client.post("/api/vehicles/11/reinsert", headers=auth(), json={"after_s": -1})
    assert r.status_code == 422 and "after_s" in r.json()["detail"]
    r = client.post("/api/vehicles/11/reinsert", headers=auth(), json={"at": 3})
    assert r.status_code == 422 and "at" in r.json()["detail"]
    r = client.post(
        "/api/vehicles/11/reinsert",
        headers={**auth(), "Content-Type": "application/json"},
        content=b"{not json",
    )
    assert r.status_code == 422 and "JSON" in r.json()["detail"]
    r = client.post("/api/vehicles/99/reinsert", headers=auth())
    assert r.status_code == 404 and "no vehicle 99" in r.json()["detail"]
    r = client.post("/api/vehicles/x/cancel", headers=auth())
    assert r.status_code == 422 and "vehicle" in r.json()["detail"]
    # Refusals with reasons.
    r = client.post("/api/vehicles/1/reinsert", headers=auth())
    assert r.status_code == 409 and "main lane" in r.json()["reason"]
    r = client.post("/api/vehicles/13/cancel", headers=auth())
    assert r.status_code == 409 and "no pending request" in r.json()["reason"]
    r = client.post(
        "/api/vehicles/11/reinsert", headers=auth(), json={"after_s": 1, "not_before_s": 5}
    )
    assert r.status_code == 409 and "not both" in r.json()["reason"]
    # Hold: a request waits; resume lets it through.
    assert client.post("/api/hold", headers=auth()).json()["accepted"]
    assert client.post("/api/hold", headers=auth()).status_code == 409
    r = client.post("/api/vehicles/12/reinsert", headers=auth())
    assert r.status_code == 200 and "held" in r.json()["reason"]
    assert client.get("/api/state").json()["held"]
    # A pass of D goes by while held: no decision.
    t_pass = r.json()["next_pass_t_s"]
    wait_for(lambda: client.get("/api/state").json()["t_s"] > t_pass + 1.0)
    assert not [e for e in client.get("/api/events").json() if e["type"] == "decision"]
    r = client.post("/api/vehicles/12/cancel", headers=auth())
    assert r.status_code == 200
    assert client.post("/api/resume", headers=auth()).json()["accepted"]
    assert client.post("/api/resume", headers=auth()).status_code == 409
    # A reinsertion: decided at the slot's pass of D, flown, merged.
    r = client.post("/api/vehicles/11/reinsert", headers=auth())
    assert r.status_code == 200, r.json()

    def merged_11() -> list[dict[str, Any]]:
        return [
            e
            for e in client.get("/api/events").json()
            if e.get("event") == "merged" and e["vehicle"] == 11
        ]

    try:
        merged = wait_for(merged_11, timeout_s=120.0)
    except AssertionError:
        raise AssertionError(client.get("/api/events").json()) from None
    assert abs(merged[0]["t_s"] - merged[0]["planned_t_s"]) < 1.0
    decisions = [e for e in client.get("/api/events").json() if e["type"] == "decision"]
    assert [d["vehicle"] for d in decisions] == [11] and decisions[0]["kind"] != "defer"
    r = client.post("/api/vehicles/11/reinsert", headers=auth())
    assert r.status_code == 409 and "reinserted" in r.json()["reason"]
    # The WebSocket: the corridor first, then the state at 10 Hz.
    with client.websocket_connect("/ws") as ws:
        first = ws.receive_json()
        second = ws.receive_json()
    assert first["corridor"]["name"] == "serve-sim" and "corridor" not in second
    assert second["state"]["t_s"] >= first["state"]["t_s"]
    # The audit log has every answer, the decision and the merge, line by line.
    audit = read_audit(tmp_path / "audit.jsonl")
    commands = [a for a in audit if a["record"] == "command"]
    assert len(commands) == 11  # every command the desk answered (4xx never reach it)
    assert [c["accepted"] for c in commands].count(True) == 5
    assert any(a["record"] == "decision" and a["vehicle"] == 11 for a in audit)
    assert any(a["record"] == "event" and a.get("event") == "merged" for a in audit)
    state = client.get("/api/state").json()
    d_s = state["safety_distance_m"]
    service.stop("checked")
    # Held on the simulator's truth.
    header, truth = read_truth(tmp_path / "truth")
    sep = truth_separation(header, truth)
    assert sep is not None and sep.m >= d_s, sep
    assert read_audit(tmp_path / "audit.jsonl")[-1]["record"] == "service_stopped"


def start_serve(tmp: Path, port: int, speedup: float, *extra: str) -> subprocess.Popen[str]:
    """``loiter-sitl serve`` on the shipped config as its own process: the token file and
    the audit log (``audit.jsonl``) in ``tmp``."""
    return subprocess.Popen(
        [sys.executable, "-m", "bridge.cli", "serve", str(CONFIG), "--port", str(port),
         "--token-file", str(tmp / "token"), "--audit", str(tmp / "audit.jsonl"),
         "--speedup", f"{speedup:g}", *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow
def test_serve_command_line_starts_serves_and_stops_on_sigterm(tmp_path: Path) -> None:
    import httpx

    port = free_port()
    audit = tmp_path / "audit.jsonl"
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # a GCS listening for --out
    gcs.bind(("127.0.0.1", 0))
    gcs.settimeout(5.0)
    out = f"udp:127.0.0.1:{gcs.getsockname()[1]}"
    proc = start_serve(tmp_path, port, 4, "--out", out)
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert "wrote a new token" in first
        banner = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}/#token=" in banner
        token = (tmp_path / "token").read_text().strip()
        assert token in banner
        base = f"http://127.0.0.1:{port}"
        page = wait_for(lambda: _get(httpx, base + "/"), timeout_s=30.0)
        assert "<canvas" in page.text
        r = httpx.post(base + "/api/hold", headers=auth(token))
        assert r.status_code == 200 and r.json()["accepted"]
        # Every vehicle's frames, forwarded to the GCS as they arrived.
        from pymavlink.dialects.v20 import common

        codec = common.MAVLink(None)
        codec.robust_parsing = True
        seen: set[int] = set()
        deadline = time.monotonic() + 20.0
        while len(seen) < 14 and time.monotonic() < deadline:
            for msg in codec.parse_buffer(gcs.recv(65536)) or []:
                if msg.get_type() == "HEARTBEAT":
                    seen.add(msg.get_srcSystem())
        assert seen == {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14}
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    finally:
        gcs.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "stopped; the audit log is" in out
    records = [a["record"] for a in read_audit(audit)]
    assert records[0] == "service_started" and "command" in records
    assert records[-2:] == ["simulator_stopped", "service_stopped"]
    assert json.loads(audit.read_text().splitlines()[-1])["why"] == "SIGTERM"


def _get(httpx: Any, url: str) -> Any:
    try:
        r = httpx.get(url)
    except httpx.TransportError:
        return None
    return r if r.status_code == 200 else None


@pytest.mark.slow
def test_an_external_vehicle_that_comes_up_later_is_joined(tmp_path: Path) -> None:
    """The service starts with its external TCP vehicle not up yet (an ArduPlane SITL
    started later): it waits, and when the vehicle comes up (the simulator's ArduPlane
    profile on that port) it is heard and joined to its slot."""
    from tests.simproc import running_sim
    from tests.test_external_join import FITTING, external_fleet

    port = free_port()
    doc = yaml.safe_load((ROOT / "scenarios" / "serve" / "sitl_arduplane.yaml").read_text())
    for v in doc["vehicles"]:
        if v.get("source") == "external":
            v["connection"] = f"tcp:127.0.0.1:{port}"
    cfg = tmp_path / "late.yaml"
    cfg.write_text(yaml.safe_dump(doc))
    sc = load_scenario(cfg, service=True)
    opts = ServiceOptions(speedup=6.0, audit_path=tmp_path / "a.jsonl")
    svc = Service(sc, opts, open(os.devnull, "w"))  # noqa: SIM115
    svc.start()
    try:
        time.sleep(1.0)
        state = svc.state()
        (plane,) = [v for v in state["vehicles"] if v["id"] == 1]
        assert not plane["heard"] and state["running"]
        args = ["--fleet", str(external_fleet(tmp_path)), "--profile", "arduplane", "--tcp",
                "--base-port", str(port), "--speedup", "6"]  # fmt: skip
        for p in FITTING:
            args += ["--param", p]
        with running_sim(args, count=1):

            def joined() -> bool:
                return any(
                    e.get("event") == "joined" and e["vehicle"] == 1 for e in svc.events_since(0)
                )

            wait_for(joined, timeout_s=60.0)
    finally:
        svc.stop("test over")


@pytest.mark.slow
def test_a_killed_service_loses_no_answer_and_leaves_no_simulator(tmp_path: Path) -> None:
    """SIGKILL (a crash): every command answered is already in the audit log, and the
    simulator it started goes with it."""
    import httpx
    import psutil

    port = free_port()
    audit = tmp_path / "audit.jsonl"
    proc = start_serve(tmp_path, port, 4)
    try:
        assert proc.stdout is not None
        while "serving" not in proc.stdout.readline():
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
        token = (tmp_path / "token").read_text().strip()
        sims = [c for c in psutil.Process(proc.pid).children() if "sim" in " ".join(c.cmdline())]
        assert sims
        base = f"http://127.0.0.1:{port}"
        answers = [
            httpx.post(base + path, headers=auth(token)).json()
            for path in ("/api/vehicles/11/reinsert", "/api/hold", "/api/vehicles/1/reinsert")
        ]
        proc.kill()
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    logged = [a for a in read_audit(audit) if a["record"] == "command"]
    assert [(a["command"], a["accepted"], a["reason"]) for a in logged] == [
        (a["command"], a["accepted"], a["reason"]) for a in answers
    ]
    psutil.wait_procs(sims, timeout=10)
    assert not any(s.is_running() and s.status() != psutil.STATUS_ZOMBIE for s in sims)
