"""MAVLink 2 signing: the frame codec against pymavlink's, key files, the simulator
taking only signed, fresh commands over real UDP, a signed run end to end, and MAVProxy
with the same passphrase commanding a signed vehicle."""

from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.runner import Loop, RunOptions, run_scenario
from bridge.scenario import ScenarioError, load_scenario, parse_scenario
from mavcodec import FrameReader
from mavcodec.signing import Signer, SigningError, SigningKey, Verifier, signing_timestamp
from tests.simproc import running_sim
from tests.test_sim_mavproxy import start_mavproxy

ROOT = Path(__file__).resolve().parent.parent
PASSPHRASE = "correct-horse-battery-staple"


def _key_file(tmp_path: Path, text: str = PASSPHRASE, mode: int = 0o600) -> Path:
    f = tmp_path / "signing.key"
    f.write_text(text + "\n")
    f.chmod(mode)
    return f


def _pymavlink(key: SigningKey, sysid: int, sign: bool = True) -> M.MAVLink:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=190)
    mav.signing.secret_key = key.secret
    mav.signing.sign_outgoing = sign
    mav.signing.timestamp = signing_timestamp(time.time())
    return mav


def test_our_signatures_and_pymavlinks_check_each_other() -> None:
    key = SigningKey.from_passphrase(PASSPHRASE)
    plain = M.MAVLink(None, srcSystem=1, srcComponent=1)
    raw = M.MAVLink_heartbeat_message(1, 3, 0, 15, 4, 3).pack(plain)
    signed = Signer(key, time.time).sign(raw + raw)
    rx = _pymavlink(key, 255, sign=False)
    assert [m.get_type() for m in rx.parse_buffer(signed) or []] == ["HEARTBEAT"] * 2
    assert rx.signing.goodsig_count == 2 and rx.signing.badsig_count == 0

    tx = _pymavlink(key, 255)
    cmd = M.MAVLink_command_long_message(1, 1, 43000, 0, 0, 22, 0, 0, 0, 0, 0).pack(tx)
    reader = FrameReader()
    v = Verifier(key, time.time)
    assert [v.check(f) for f in reader.frames(cmd)] == [True]
    assert [v.check(f) for f in reader.frames(cmd)] == [False] and v.replays == 1  # replay
    other = Verifier(SigningKey.from_passphrase("another"), time.time)
    assert [other.check(f) for f in reader.frames(cmd)] == [False] and other.bad_signatures == 1
    assert [v.check(f) for f in reader.frames(raw)] == [False] and v.unsigned == 1
    # A stream first heard with a timestamp more than a minute old is a replay too.
    stale = _pymavlink(key, 254)
    stale.signing.timestamp = signing_timestamp(time.time() - 120)
    old = M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(stale)
    assert [v.check(f) for f in reader.frames(old)] == [False] and v.replays == 2


def test_key_files(tmp_path: Path) -> None:
    # A passphrase gives MAVProxy's key: SHA-256 of it.
    key = SigningKey.from_file(_key_file(tmp_path))
    assert key.secret == hashlib.sha256(PASSPHRASE.encode("ascii")).digest()
    hexkey = "ab" * 32
    assert SigningKey.from_file(_key_file(tmp_path, hexkey)).secret == bytes.fromhex(hexkey)
    for text, mode, message in [
        (PASSPHRASE, 0o644, "may be read by others (mode 644); chmod 600"),
        ("two words", 0o600, "one passphrase without spaces"),
        ("", 0o600, "one passphrase without spaces"),
    ]:
        with pytest.raises(SigningError, match=message.replace("(", r"\(").replace(")", r"\)")):
            SigningKey.from_file(_key_file(tmp_path, text, mode))
    with pytest.raises(SigningError, match="cannot read"):
        SigningKey.from_file(tmp_path / "missing.key")


def test_a_scenario_names_an_external_vehicles_key(tmp_path: Path) -> None:
    text = (ROOT / "scenarios" / "sitl_arduplane.yaml").read_text()
    assert "connection:" in text
    _key_file(tmp_path)
    signed = text.replace("connection:", "signing_key: signing.key, connection:", 1)
    sc = parse_scenario(signed, "s.yaml", tmp_path / "s.yaml")
    (ext,) = [v for v in sc.vehicles if v.signing_key is not None]
    assert ext.external and ext.signing_key == SigningKey.from_passphrase(PASSPHRASE)
    os.chmod(tmp_path / "signing.key", 0o640)
    with pytest.raises(ScenarioError, match=r"signing_key: .*may be read by others"):
        parse_scenario(signed, "s.yaml", tmp_path / "s.yaml")


def _acks(conn: mavutil.mavfile, command: int, wait_s: float) -> list[int]:
    out = []
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        m = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
        if m is not None and m.command == command:
            out.append(int(m.result))
    return out


@pytest.mark.slow
def test_a_signed_simulator_takes_only_signed_fresh_commands(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("MAVLINK20", "1")  # mavutil speaks MAVLink 1 (unsignable) without it
    keyfile = _key_file(tmp_path)
    key = SigningKey.from_file(keyfile)
    args = ["--count", "1", "--base-port", "0", "--signing-key", str(keyfile)]
    with running_sim(args, count=1) as sim:
        port = sim.port(1)
        unsigned = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
        signed = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
        try:
            for c in (unsigned, signed):
                c.mav.heartbeat_send(6, 8, 0, 0, 4)  # refused, but the port learns the peer
            # mavutil switches to MAVLink 2 on the first frame it hears, with a new codec:
            # the key goes on after that.
            assert signed.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
            signed.setup_signing(key.secret, sign_outgoing=True)
            # The signed link hears signed telemetry; the unsigned one's commands go unheard.
            hb = signed.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
            assert hb is not None
            check = Verifier(key, time.time)
            assert [check.check(f) for f in FrameReader().frames(bytes(hb.get_msgbuf()))] == [True]
            unsigned.mav.command_long_send(1, 1, 43000, 0, 0, 21.0, 0, 0, 0, 0, 0)
            assert _acks(signed, 43000, 1.0) == []
            # Signed: accepted, within a second.
            t0 = time.monotonic()
            signed.mav.command_long_send(1, 1, 43000, 0, 0, 22.0, 0, 0, 0, 0, 0)
            assert _acks(signed, 43000, 1.0)[:1] == [M.MAV_RESULT_ACCEPTED]
            assert time.monotonic() - t0 < 1.5
            # A replay of a captured signed frame, and a frame signed with another key.
            captured = signed.mav.command_long_encode(1, 1, 43000, 0, 0, 23.0, 0, 0, 0, 0, 0)
            raw = captured.pack(signed.mav)
            signed.write(raw)
            assert _acks(signed, 43000, 1.0)[:1] == [M.MAV_RESULT_ACCEPTED]
            signed.write(raw)
            forged = _pymavlink(SigningKey.from_passphrase("not-the-key"), 255)
            signed.write(
                M.MAVLink_command_long_message(1, 1, 43000, 0, 0, 30, 0, 0, 0, 0, 0).pack(forged)
            )
            assert _acks(signed, 43000, 1.0) == []
        finally:
            unsigned.close()
            signed.close()
        sim.proc.send_signal(2)
        sim.proc.wait(timeout=30)
        err = sim.stderr()
    assert "signing: refused" in err and "1 replayed" in err, err


@pytest.mark.slow
@pytest.mark.parametrize("loop", [Loop.UDP, Loop.LOOPBACK])
def test_a_signed_run_flies_as_the_unsigned_one(loop: Loop, tmp_path: Path) -> None:
    sc = load_scenario(ROOT / "scenarios" / "paper_case1.yaml")
    plain = run_scenario(sc, RunOptions(loop=loop, quiet=True)).results
    signed = run_scenario(
        sc, RunOptions(loop=loop, quiet=True, signing_key=_key_file(tmp_path))
    ).results
    assert signed["ok"], signed["problems"]
    assert signed["decisions"] == plain["decisions"]
    assert signed["events"] == plain["events"]
    assert signed["min_separation"] == plain["min_separation"]


@pytest.mark.slow
def test_mavproxy_with_the_passphrase_commands_a_signed_vehicle(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("MAVLINK20", "1")
    keyfile = _key_file(tmp_path)
    args = ["--count", "1", "--base-port", "0", "--param", "SIM_SP_TIMEOUT=0"]
    args += ["--signing-key", str(keyfile)]
    with running_sim(args, count=1) as sim:
        port = sim.port(1)
        proc = start_mavproxy(
            port,
            tmp_path,
            f"module load signing; signing key {PASSPHRASE}; repeat add 2 setspeed 21",
        )
        watcher = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250)
        try:
            watcher.mav.heartbeat_send(6, 8, 0, 0, 4)
            assert watcher.recv_match(type="HEARTBEAT", blocking=True, timeout=5) is not None
            watcher.setup_signing(SigningKey.from_file(keyfile).secret, sign_outgoing=True)
            speed = None
            deadline = time.monotonic() + 90  # MAVProxy's first start compiles its modules
            while time.monotonic() < deadline and proc.poll() is None:
                hud = watcher.recv_match(type="VFR_HUD", blocking=True, timeout=2)
                if hud is not None:
                    speed = hud.airspeed
                    if abs(speed - 21.0) < 0.01:
                        break
                watcher.mav.heartbeat_send(6, 8, 0, 0, 4)
            assert speed == pytest.approx(21.0, abs=0.01), proc.poll()
        finally:
            watcher.close()
            proc.terminate()
            out, _ = proc.communicate(timeout=20)
    assert "DO_CHANGE_SPEED: ACCEPTED" in out, out[-2000:]
