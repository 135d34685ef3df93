"""Hypothesis-driven frame fuzzing of the simulator and of the ground station, over
loopback transports (every byte as over UDP): at least 10^4 frames each per run. Neither
may raise, let a non-finite value into its state, or stop answering a valid command.
``benchmarks/fuzz.py`` runs 10^6 frames with the same generator."""

from __future__ import annotations

import math
import random
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as M

from mavcodec import FrameReader
from tests.fuzzframes import (
    FROM_VEHICLE,
    TO_VEHICLE,
    DrawChooser,
    RandomChooser,
    frame,
    fuzz_simulator,
    fuzz_station,
    pack,
)

ROOT = Path(__file__).resolve().parent.parent
BATCH = 100
"""Frames per example: ``DRAWN`` drawn frame by frame from hypothesis (shrunk on a
failure), the rest from a seeded generator whose seed hypothesis draws."""
DRAWN = 3
EXAMPLES = 110
SETTINGS = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def _frames(data: st.DataObject, classes: list[Any], sysids: list[int]) -> list[bytes]:
    drawn = DrawChooser(data.draw, st)
    out = [frame(drawn, classes, sysids) for _ in range(DRAWN)]
    seeded = RandomChooser(random.Random(data.draw(st.integers(0, 2**32 - 1), label="seed")))
    out += [frame(seeded, classes, sysids) for _ in range(BATCH - DRAWN)]
    return out


class _SimUnderFuzz:
    def __init__(self) -> None:
        self.gcs, self.sim, _ = fuzz_simulator()
        self.sim.__enter__()
        self.sim.begin()
        self.frames = 0


SIM: _SimUnderFuzz | None = None


def _sim() -> _SimUnderFuzz:
    global SIM
    if SIM is None:
        SIM = _SimUnderFuzz()
    return SIM


@SETTINGS
@given(st.data())
def test_the_simulator_takes_any_frames(data: st.DataObject) -> None:
    s = _sim()
    for f in _frames(data, TO_VEHICLE, [255, 1, 2, 0, 77]):
        s.gcs.send(f)
    s.sim.advance_frame()  # handles them; must not raise
    s.frames += BATCH
    state = s.sim.fleet.state
    for a in (state.east_m, state.north_m, state.up_m, state.speed_m_s, state.course_rad):
        assert np.all(np.isfinite(a))
    lim = s.sim.fleet.limits
    assert np.all(s.sim.fleet.target_speed <= lim.speed_max_m_s + 1e-9)
    s.gcs.receive()


def test_the_simulator_still_answers_after_the_fuzz() -> None:
    s = _sim()
    assert s.frames >= 10_000
    good = pack(
        M.MAVLink_command_long_message(
            1, 1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 22.0, 0, 0, 0, 0, 0
        ),
        255,
    )
    s.gcs.receive()
    # The fuzz may have left it in any mode (SET_MODE is a valid command): GUIDED first.
    s.gcs.send(pack(M.MAVLink_set_mode_message(1, 1, 15), 255))
    s.gcs.send(good)
    s.sim.advance_frame()
    reader = FrameReader()
    got = [m for dg in s.gcs.receive() for m in reader.datagram(dg.data)]
    acks = [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == 43000]
    assert acks and acks[-1].result == M.MAV_RESULT_ACCEPTED
    s.sim.__exit__(None, None, None)


class _StationUnderFuzz:
    def __init__(self) -> None:
        self.vehicle, self.gcs, self.ids = fuzz_station()
        self.t = 0.0
        self.frames = 0


GCS: _StationUnderFuzz | None = None


def _station() -> _StationUnderFuzz:
    global GCS
    if GCS is None:
        GCS = _StationUnderFuzz()
    return GCS


@SETTINGS
@given(st.data())
def test_the_ground_station_takes_any_frames(data: st.DataObject) -> None:
    g = _station()
    for f in _frames(data, FROM_VEHICLE, [*g.ids, 0, 255, 200]):
        g.vehicle.send(f)
    g.gcs.drain()  # decodes and delivers them; must not raise
    g.gcs.station.step(g.t)
    g.t = round(g.t + 0.1, 9)
    g.frames += BATCH
    for ls in g.gcs.station.links.values():
        fix = ls.fix
        if fix is not None:
            assert all(math.isfinite(v) for v in (fix.t_s, fix.x_m, fix.y_m, fix.speed_m_s))
        assert all(math.isfinite(v) for v in ls.params.values())
    g.vehicle.receive()


def test_the_ground_station_still_works_after_the_fuzz() -> None:
    g = _station()
    assert g.frames >= 10_000
    station = g.gcs.station
    # A valid fix from vehicle 1, later than anything fuzzed (nothing stamped more than
    # a second past the station's clock was taken), is taken and commanded on.
    latest = max((ls.fix.t_s for ls in station.links.values() if ls.fix), default=0.0)
    assert latest <= g.t + 1.0
    t_s = round(max(g.t, latest) + 1.0, 1)
    station.step(t_s - 0.5)
    gpi = M.MAVLink_global_position_int_message(
        int(t_s * 1000), 212_600_000, 816_300_000, 100_000, 0, 0, 2500, 0, 9000
    )
    g.vehicle.receive()
    # The fuzz may have reported it in any mode (it is then left alone): GUIDED again.
    hb = M.MAVLink_heartbeat_message(
        M.MAV_TYPE_FIXED_WING, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 15, M.MAV_STATE_ACTIVE, 3
    )
    g.vehicle.send(pack(hb, 1))
    g.vehicle.send(pack(gpi, 1))
    g.gcs.drain()
    fix = station.links[1].fix
    assert fix is not None and fix.t_s == t_s
    station.step(t_s)
    reader = FrameReader()
    sent = [m for dg in g.vehicle.receive() for m in reader.datagram(dg.data)]
    assert any(m.get_type() == "COMMAND_LONG" and m.target_system == 1 for m in sent)
    g.gcs.close()


def test_a_signed_simulator_accepts_none_of_the_fuzz() -> None:
    """With a signing key nothing of 10^4 fuzzed frames (unsigned, or signed with a key
    that is not the simulator's) changes the vehicle: no command, mode or parameter."""
    from mavcodec.signing import Signer, SigningKey

    key = SigningKey.from_passphrase("the-simulator-key")
    gcs, sim, clock = fuzz_simulator(count=1, signing_key=key)
    forger = Signer(SigningKey.from_passphrase("a-guess"), clock.unix_s)
    c = RandomChooser(random.Random(7))
    with sim:
        sim.begin()
        before = (list(sim.fleet.mode), dict(sim.fleet.params[0]), float(sim.fleet.target_speed[0]))
        for k in range(10_000):
            f = frame(c, TO_VEHICLE, [255, 1])
            gcs.send(forger.sign(f) if k % 2 else f)
            if k % 100 == 99:
                sim.advance_frame()
                gcs.receive()
        after = (list(sim.fleet.mode), dict(sim.fleet.params[0]), float(sim.fleet.target_speed[0]))
        assert after == before
        refused = sim.signing_refused
        assert refused["bad_signature"] > 2000 and refused["unsigned"] > 2000
