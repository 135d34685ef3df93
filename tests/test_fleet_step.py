"""The station and its fleet-guidance step without sockets: typed values in, setpoints
and events out, on a stepped clock (no test here sleeps on the wall clock)."""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.edge import MODE_GUIDED, Ack, Fix, Heartbeat
from bridge.guidance.fleet import Estimate, Phase
from bridge.runner import run_in_process
from bridge.scenario import load_scenario
from bridge.station import Station
from transport import SteppedClock

ROOT = Path(__file__).resolve().parent.parent
CASE1 = ROOT / "scenarios" / "paper_case1.yaml"


class Recorder:
    def __init__(self) -> None:
        self.sent: list[tuple[int, Any]] = []

    def send(self, sysid: int, msg: Any) -> None:
        self.sent.append((sysid, msg))


def _station() -> tuple[Station, Recorder]:
    rec = Recorder()
    sc = load_scenario(CASE1)
    return Station(sc, rec, clock=SteppedClock(), log=io.StringIO()), rec


def _ideal_fix(st: Station, sid: int, t: float) -> Fix:
    """Where the scenario puts a vehicle at t, flying its lane ideally."""
    sc = st.sc
    spec = next(v for v in sc.vehicles if v.id == sid)
    x, y, _course, speed = sc.initial_pose(spec)
    if spec.lane == "main":
        return Fix(t, x + speed * t, y, 0.0, speed, 0.0)
    r = math.hypot(x, y)
    a = math.atan2(y, x) + speed * t / r
    return Fix(t, r * math.cos(a), r * math.sin(a), 0.0, speed, a + math.pi / 2)


def test_the_decision_is_taken_when_the_slot_reaches_d() -> None:
    st, rec = _station()
    t = 0.0
    while t < 12.45:
        for v in st.sc.vehicles:
            st.deliver(v.id, _ideal_fix(st, v.id, t))
        st.step(t)
        t = round(t + 0.1, 10)
    (dec,) = st.report.decisions
    assert dec.vehicle == 7 and dec.kind.value == "gap"
    assert dec.t_out_s is not None and abs(dec.t_out_s - 25.10) < 0.02
    assert st.phases[7] is Phase.OUTGOING
    left = [e for e in st.report.events if e.event == "left_loiter"]
    assert len(left) == 1 and abs(left[0].t_s - 12.32) < 0.01
    # Every vehicle is commanded (43000 and 43002) and only the ones in the scenario.
    commanded = {sid for sid, m in rec.sent if m.command == M.MAV_CMD_GUIDED_CHANGE_SPEED}
    assert commanded == {v.id for v in st.sc.vehicles}


def test_no_decision_while_a_vehicle_has_no_estimate() -> None:
    """A plan that leaves a vehicle out is not verified against it: defer instead."""
    st, _ = _station()
    t = 0.0
    while t < 12.45:
        for v in st.sc.vehicles:
            if v.id != 3:  # never heard from
                st.deliver(v.id, _ideal_fix(st, v.id, t))
        st.step(t)
        t = round(t + 0.1, 10)
    (dec,) = st.report.decisions
    assert dec.kind.value == "defer" and "no current estimate of 1 vehicle(s) (3)" in dec.reason
    assert st.phases[7] is Phase.LOITER


def test_a_silent_vehicle_is_lost_after_3_s_and_no_longer_commanded() -> None:
    st, _ = _station()
    for k in range(80):
        t = k * 0.1
        for v in st.sc.vehicles:
            if v.id != 3 or t < 2.0:
                st.deliver(v.id, _ideal_fix(st, v.id, t))
        st.step(t)
    lost = [e for e in st.report.events if e.event == "link_lost"]
    assert [(e.vehicle, e.detail["silent_s"]) for e in lost] == [(3, 3.1)]
    assert abs(lost[0].t_s - 5.0) < 1e-9  # last fix at 1.9 s, silent more than 3 s
    assert st.commanders[3].speed_sent_t_s < 5.0  # never commanded once lost


def test_a_vehicle_that_leaves_guided_is_reported_and_left_alone() -> None:
    st, rec = _station()
    for v in st.sc.vehicles:
        st.deliver(v.id, _ideal_fix(st, v.id, 0.0))
    st.deliver(2, Heartbeat(12, M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_TYPE_FIXED_WING))
    st.step(0.0)
    assert [e.event for e in st.report.events if e.vehicle == 2] == ["left_guided"]
    assert 2 not in {sid for sid, _ in rec.sent}
    st.deliver(2, Heartbeat(MODE_GUIDED, M.MAV_AUTOPILOT_ARDUPILOTMEGA, M.MAV_TYPE_FIXED_WING))
    st.step(0.1)
    assert [e.event for e in st.report.events if e.vehicle == 2][-1] == "guided_again"
    assert 2 in {sid for sid, _ in rec.sent}


def test_refusals_are_booked() -> None:
    st, _ = _station()
    st.deliver(4, Ack(M.MAV_CMD_GUIDED_CHANGE_SPEED, M.MAV_RESULT_FAILED))
    assert [r.vehicle for r in st.report.refusals] == [4]


def test_guidance_estimates_extrapolate_to_the_frame() -> None:
    est = Estimate(1.0, 0.0, 0.0, 10.0, math.pi / 2)
    x, y = est.at(1.5)
    assert abs(x) < 1e-12 and abs(y - 5.0) < 1e-12


def test_case1_in_process_gives_the_paper_timeline() -> None:
    r = run_in_process(load_scenario(CASE1))
    assert r["ok"], r["problems"]
    ev = {e["event"]: e["t_s"] for e in r["events"] if e["vehicle"] == 7}
    assert abs(ev["left_loiter"] - 12.32) < 0.01 and abs(ev["merged"] - 37.42) < 0.1
    assert r["min_separation"]["m"] >= 50.0 - 0.5
