"""The seeded fault layer, and the guidance flying through it: loss, duplication,
reordering, delay and jitter each way, and blackouts, with separation measured on the
simulator's truth."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.edge import command_long
from bridge.launch import SIM_LOG, read_connections
from bridge.runner import Loop, RunOptions, run_scenario
from bridge.scenario import load_scenario
from mavcodec import FrameReader
from transport import loopback_pair
from transport.faults import FaultSpecError, FaultyTransport, parse_faults

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


def _frame(sysid: int, msg: object, seq: int = 0) -> bytes:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.seq = seq
    data: bytes = msg.pack(mav)  # type: ignore[attr-defined]
    return data


def _gpi(sysid: int, t_ms: int) -> bytes:
    return _frame(sysid, M.MAVLink_global_position_int_message(t_ms, 0, 0, 0, 0, 0, 0, 0, 0))


class Now:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_spec_text_round_trips_and_bad_keys_are_named() -> None:
    spec = parse_faults("loss=0.3,jitter_ms=200,blackout=5:20-25;6:1-2,seed=7,up.duplicate=0.1")
    assert spec.up.loss == spec.down.loss == 0.3
    assert spec.up.duplicate == 0.1 and spec.down.duplicate == 0.0
    assert [(b.vehicle, b.start_s, b.end_s) for b in spec.blackouts] == [(5, 20, 25), (6, 1, 2)]
    assert parse_faults(str(spec)) == spec
    for bad, message in [
        ("loss=1.5", "loss: expected a number in [0, 1]"),
        ("loss=nan", "loss: expected a number in [0, 1]"),
        ("sideways.loss=0.1", "unknown key 'sideways.loss'"),
        ("blackout=5:25-20", "blackout: expected VEHICLE:START-END"),
        ("jitter", "expected KEY=VALUE"),
        ("seed=x", "seed: expected a whole number"),
    ]:
        with pytest.raises(FaultSpecError, match=message.replace("[", r"\[").replace("]", r"\]")):
            parse_faults(bad)


def test_loss_duplication_and_delay_are_seeded_and_near_their_rates() -> None:
    counts = []
    for _ in range(2):
        station, vehicle = loopback_pair("f")
        now = Now()
        link = FaultyTransport(station, parse_faults("down.loss=0.3,duplicate=0.1,seed=3"), now)
        got = 0
        for k in range(5000):
            vehicle.send(_gpi(1, k))
            got += len(link.receive())
        counts.append((got, link.dropped["down"]))
    assert counts[0] == counts[1]  # the same seed, the same faults
    got, dropped = counts[0]
    assert 1350 < dropped < 1650  # 30 % of 5000
    assert 3700 < got < 3950  # 70 % arrive, a tenth of them twice

    station, vehicle = loopback_pair("d")
    now = Now()
    link = FaultyTransport(station, parse_faults("down.delay_ms=250"), now)
    vehicle.send(_gpi(1, 0))
    assert link.receive() == [] and not link.pending
    now.t = 0.249
    assert link.receive() == []
    now.t = 0.25
    assert link.pending and len(link.receive()) == 1


def test_what_the_station_sends_before_it_hears_anything_is_not_delayed() -> None:
    """A lockstep simulator starts its clock once it has heard from the station; a delay
    on that clock before it starts would hold the station's first datagrams for ever
    (a UDP lockstep run with any uplink delay never started). Until something comes
    in, what goes out is lost at its rate but not late; then it is delayed."""
    station, vehicle = loopback_pair("h")
    now = Now()
    link = FaultyTransport(station, parse_faults("up.delay_ms=250,up.loss=0.5,seed=2"), now)
    for k in range(400):
        link.send(_gpi(255, k))
    early = len(vehicle.receive())
    assert 150 < early < 250 and early + link.dropped["up"] == 400  # lost maybe, never late
    vehicle.send(_gpi(1, 0))
    assert len(link.receive()) == 1  # heard from the vehicle: delays from now on
    for k in range(400):
        link.send(_gpi(255, k))
    assert vehicle.receive() == []
    now.t = 0.25
    link.receive()
    assert 150 < len(vehicle.receive()) < 250


def test_jitter_reorders_and_the_lockstep_clock_crosses_untouched() -> None:
    station, vehicle = loopback_pair("j")
    now = Now()
    link = FaultyTransport(station, parse_faults("loss=0.9,jitter_ms=500,seed=1"), now)
    for k in range(200):
        vehicle.send(_gpi(1, k))
    marker = _frame(1, M.MAVLink_timesync_message(0, 5))
    vehicle.send(marker)
    first = link.receive()
    assert [d.data for d in first] == [marker]  # the clock is not radio traffic
    now.t = 1.0
    times = []
    reader = FrameReader()
    for d in link.receive():
        for f in reader.frames(d.data, 0):
            times.append(reader.decode(f).time_boot_ms)
    assert 5 < len(times) < 40 and times != sorted(times)


def test_a_blackout_cuts_one_vehicle_both_ways_for_its_window() -> None:
    station, vehicle = loopback_pair("b")
    now = Now()
    link = FaultyTransport(station, parse_faults("blackout=2:10-15"), now)
    cmd = command_long(2, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 25.0, 0.0)
    other = command_long(3, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 25.0, 0.0)
    for t, through in [(9.9, True), (10.0, False), (14.99, False), (15.0, True)]:
        now.t = t
        vehicle.send(_gpi(2, int(t * 1000)))
        vehicle.send(_gpi(3, int(t * 1000)))
        got = link.receive()
        assert len(got) == (2 if through else 1), t
        link.send(_frame(255, cmd))
        link.send(_frame(255, other))
        assert len(vehicle.receive()) == (2 if through else 1), t
    assert link.blacked_out == {"up": 2, "down": 2}


def test_in_lockstep_what_goes_out_waits_for_the_end_of_the_frame() -> None:
    """In lockstep the station's datagrams leave only at ``flush`` (its end of a frame,
    before the answer that lets the simulator run on): one sent mid-frame, as the
    station reads, reaches the simulator at the next frame's first tick however the two
    processes' timing goes."""
    station, vehicle = loopback_pair("l")
    now = Now()
    link = FaultyTransport(station, parse_faults("up.delay_ms=100,seed=1"), now, lockstep=True)
    vehicle.send(_gpi(1, 0))
    link.receive()  # heard: delays from now on
    cmd = _frame(255, command_long(1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 25.0, 0.0))
    link.send(cmd)
    now.t = 0.1
    link.receive()
    link.send(cmd)
    assert vehicle.receive() == []  # due, but not flushed
    link.flush()
    assert len(vehicle.receive()) == 1  # the first; the second is due at 0.2 s
    now.t = 0.2
    link.flush()
    assert len(vehicle.receive()) == 1

    free = FaultyTransport(station, parse_faults("up.delay_ms=100,seed=1"), now)
    vehicle.send(_gpi(1, 0))
    free.receive()
    free.send(cmd)
    now.t = 0.35
    free.receive()  # free-running: released as the next datagrams cross
    assert len(vehicle.receive()) == 1


def test_wall_timed_datagrams_do_not_move_the_other_draws() -> None:
    """The station's heartbeat and parameter requests go out on the wall clock: however
    many a run sends, the commands' fates are the same (they draw from a stream of
    their own, and each direction from its own)."""
    cmd = _frame(255, command_long(1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 25.0, 0.0))
    heartbeat = _frame(255, M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    fates = []
    for beats in (0, 1, 3):
        station, vehicle = loopback_pair("w")
        now = Now()
        link = FaultyTransport(station, parse_faults("loss=0.5,seed=4"), now, key="vehicles 1")
        vehicle.send(_gpi(1, 0))
        link.receive()
        arrived = []
        for k in range(200):
            for _ in range(beats if k % 7 == 0 else 0):
                link.send(heartbeat)
                vehicle.send(_gpi(1, k))  # the vehicle's side draws in its own order
                link.receive()
            link.send(cmd)
            arrived.append(len([d for d in vehicle.receive() if d.data == cmd]))
        fates.append(arrived)
    assert fates[0] == fates[1] == fates[2]
    assert 70 < sum(fates[0]) < 130  # half of the commands lost


@pytest.mark.slow
@pytest.mark.parametrize(
    ("scenario", "faults", "loop"),
    [
        ("paper_case1.yaml", "loss=0.3,jitter_ms=200,seed=1", Loop.LOOPBACK),
        ("two_leaving.yaml", "loss=0.3,jitter_ms=200,seed=2", Loop.LOOPBACK),
        ("outside_neighbour.yaml", "loss=0.3,jitter_ms=200,duplicate=0.05,seed=3", Loop.LOOPBACK),
        ("paper_case1.yaml", "blackout=3:10-15,seed=4", Loop.LOOPBACK),
        ("two_leaving.yaml", "blackout=2:20-25,loss=0.1,seed=5", Loop.LOOPBACK),
        ("paper_case1.yaml", "loss=0.3,jitter_ms=200,seed=1", Loop.UDP),
        ("two_leaving.yaml", "up.delay_ms=50,down.jitter_ms=100,seed=6", Loop.UDP),
    ],
)
def test_scenarios_keep_separation_through_faults_in_lockstep(
    scenario: str, faults: str, loop: Loop
) -> None:
    """30 % loss and 0-200 ms jitter each way, or a 5 s blackout of a main-lane UAV:
    no separation lost (a deferral is allowed), a blackout detected within 3 s and
    recovered. Over UDP too, where the simulator's clock waits for the station: an
    uplink delay once kept that run from starting, then held each frame's answer
    (sent with the delayed commands) until the simulator asked again."""
    sc = load_scenario(SCENARIOS / scenario)
    spec = parse_faults(faults)
    res = run_scenario(sc, RunOptions(loop=loop, quiet=True, faults=spec))
    r = res.results
    d_s = sc.design.params.safety_distance_m
    assert r["min_separation"]["m"] >= d_s - 0.5, r["min_separation"]
    assert r["ok"], r["problems"]
    assert not r["refusals"]
    for b in spec.blackouts:
        lost = [e for e in r["events"] if e["event"] == "link_lost" and e["vehicle"] == b.vehicle]
        back = [e for e in r["events"] if e["event"] == "link_recovered"]
        assert len(lost) == 1 and b.start_s < lost[0]["t_s"] <= b.start_s + 3.2
        assert len(back) == 1 and b.end_s <= back[0]["t_s"] <= b.end_s + 0.5
    if spec.up.loss > 0 and spec.up.jitter_ms > 0:
        # What the link cost the commands is in the results: retries, and changes
        # confirmed once the link's change-to-ACK time had passed.
        cost = r["run"]["faults"]
        assert cost["command_retries"] > 0 and cost["setpoint_confirms"] > 0, cost


@pytest.mark.slow
def test_a_seeded_lossy_lockstep_run_is_the_same_over_udp_every_time_and_over_loopback() -> None:
    """A fault seed names a run: over UDP (the simulator its own process, each vehicle
    on a port the system picks) twice, and over in-memory links, the same results file.
    Before, the links' random streams were named by their ports, and delayed commands
    reached the simulator at ticks of the two processes' timing."""
    sc = load_scenario(SCENARIOS / "paper_case2.yaml")
    spec = parse_faults("loss=0.2,duplicate=0.05,reorder=0.1,delay_ms=30,jitter_ms=120,seed=11")
    got = []
    for loop in (Loop.UDP, Loop.UDP, Loop.LOOPBACK):
        res = run_scenario(sc, RunOptions(loop=loop, quiet=True, faults=spec))
        assert res.ok, res.results["problems"]
        got.append({k: v for k, v in res.results.items() if k != "run"})
    assert got[0] == got[1] == got[2]
    clean = run_scenario(sc, RunOptions(loop=Loop.LOOPBACK, quiet=True)).results
    assert clean["events"] != got[0]["events"]  # the faults did change the flight


@pytest.mark.slow
@pytest.mark.parametrize("case", ["faults_speeding_up", "faults_late_speed_changes"])
def test_faults_sweep_draws_that_lost_separation_keep_it(case: str) -> None:
    """Faults sweep draws that once lost separation, each flown through its own faults
    (the file's comment): a follower still speeding up, caught by the spacing guard;
    two leavers whose speed changes landed late, planned for the links' latency."""
    path = ROOT / "tests" / "cases" / f"{case}.yaml"
    line = next(ln for ln in path.read_text().splitlines() if "--faults" in ln)
    spec = parse_faults(line.split("--faults", 1)[1].strip())
    sc = load_scenario(path)
    res = run_scenario(sc, RunOptions(loop=Loop.LOOPBACK, quiet=True, faults=spec))
    r = res.results
    assert r["min_separation"]["m"] >= sc.design.params.safety_distance_m - 0.5, r["min_separation"]
    assert r["ok"], r["problems"]


@pytest.mark.slow
@pytest.mark.timeout(150)
def test_a_fleet_blacked_out_again_and_again_is_not_held_up_by_the_simulators_log() -> None:
    """101 vehicles each blacked out six times over UDP: each time every vehicle's
    autopilot says it has lost its setpoints and then that they resumed, about 77 kB
    of the simulator's diagnostics in all. Written to a pipe nobody read, they stopped
    the simulator at 64 kB (its write blocked), and the lockstep run with it, for good
    (so it was before 2026-12-21); to a file, the run flies to its end."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from fleet_scale import scenario

    n, windows = 101, [(5 + 12 * k, 12 + 12 * k) for k in range(6)]
    blackouts = ";".join(f"{v}:{a}-{b}" for v in range(1, n + 1) for a, b in windows)
    spec = parse_faults(f"blackout={blackouts},seed=1")
    res = run_scenario(scenario(n, 76.0), RunOptions(quiet=True, single_port=True, faults=spec))
    r = res.results
    assert r["ok"], r["problems"]
    assert r["run"]["simulator_exit_code"] == 0
    lost = [e for e in r["events"] if e["event"] == "link_lost"]
    assert len(lost) >= 5 * n  # every vehicle, window after window
    assert r["min_separation"]["m"] >= 50.0 - 0.5  # the truth's, against d_s (50 m here)


def test_a_simulator_that_dies_at_start_is_reported_with_its_last_words(tmp_path: Path) -> None:
    """``read_connections`` on a process that exits before its connection lines: its
    exit code and the end of its diagnostics (a file, ``start_process``) in the error."""
    log = tmp_path / SIM_LOG
    with log.open("w") as err:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-c",
                "import sys; print('port 14550 in use', file=sys.stderr); sys.exit(3)",
            ],
            stdout=subprocess.PIPE,
            stderr=err,
            text=True,
        )
    with pytest.raises(RuntimeError, match=r"exit code 3\): port 14550 in use"):
        read_connections(proc, 1, log)
    assert proc.stdout is not None
    proc.stdout.close()
