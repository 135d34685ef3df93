"""The edge's command sender: on change, keep-alive, and every refusal reported."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.corridor.frames import GeoAnchor
from bridge.edge import Ack, Commander, Refusal

ANCHOR = GeoAnchor(21.25, 81.63, 100.0, 90.0)


def _commander(sent: list[Any], refusals: list[Refusal]) -> Commander:
    return Commander(7, ANCHOR, sent.append, refusals.append)


def test_commands_go_out_on_change_and_at_keepalive() -> None:
    sent: list[Any] = []
    refusals: list[Refusal] = []
    c = _commander(sent, refusals)
    c.set_speed(0.0, 25.0)
    c.set_speed(0.1, 25.01)  # no change worth sending
    c.set_speed(0.2, 22.0)
    c.set_speed(1.3, 22.0)  # keep-alive after 1 s
    speeds = [m for m in sent if m.command == M.MAV_CMD_GUIDED_CHANGE_SPEED]
    assert [m.param2 for m in speeds] == [25.0, 22.0, 22.0]
    assert all(m.param1 == 0 and m.target_system == 7 for m in speeds)  # airspeed type
    c.set_course(0.0, 359.999, 6.25)
    c.set_course(0.1, 0.1, 6.25)  # 0.1 deg across north: no change
    c.set_course(0.2, 10.0, 6.25)
    courses = [m for m in sent if m.command == M.MAV_CMD_GUIDED_CHANGE_HEADING]
    assert [round(m.param2, 2) for m in courses] == [0.0, 10.0]
    assert all(0.0 <= m.param2 < 360.0 and m.param1 == 0 for m in courses)


def test_parameters_are_what_the_wire_carries() -> None:
    sent: list[Any] = []
    c = _commander(sent, [])
    c.set_speed(0.0, 17.57)
    packed = sent[0].pack(M.MAVLink(None, 255, 190))
    back = M.MAVLink(None).decode(bytearray(packed))
    assert back.param2 == sent[0].param2  # float32 already: in process == over UDP


def test_every_refusal_is_reported_with_vehicle_command_and_result() -> None:
    refusals: list[Refusal] = []
    c = _commander([], refusals)
    c.set_speed(3.0, 40.0)
    c.on_ack(3.1, Ack(M.MAV_CMD_GUIDED_CHANGE_SPEED, M.MAV_RESULT_FAILED))
    c.on_ack(3.1, Ack(M.MAV_CMD_GUIDED_CHANGE_HEADING, M.MAV_RESULT_ACCEPTED))
    assert len(refusals) == 1
    assert str(refusals[0]) == (
        "t=3.10s vehicle 7 refused MAV_CMD_GUIDED_CHANGE_SPEED: MAV_RESULT_FAILED"
    )
