"""The service's command sender: on change, keep-alive, and every refusal reported."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as M

from bridge.service import Commander, Refusal


class FakeLink:
    def __init__(self) -> None:
        self.sent: list[Any] = []

    def send(self, msg: Any) -> bytes:
        self.sent.append(msg)
        return b""


def test_commands_go_out_on_change_and_at_keepalive() -> None:
    link = FakeLink()
    refusals: list[Refusal] = []
    c = Commander(link, 7, refusals.append)  # type: ignore[arg-type]
    c.set_speed(0.0, 25.0)
    c.set_speed(0.1, 25.01)  # no change worth sending
    c.set_speed(0.2, 22.0)
    c.set_speed(1.3, 22.0)  # keep-alive after 1 s
    speeds = [m for m in link.sent if m.command == M.MAV_CMD_GUIDED_CHANGE_SPEED]
    assert [m.param2 for m in speeds] == [25.0, 22.0, 22.0]
    assert all(m.param1 == 0 and m.target_system == 7 for m in speeds)  # airspeed type
    c.set_course(0.0, 359.999, 6.25)
    c.set_course(0.1, 0.1, 6.25)  # 0.1 deg across north: no change
    c.set_course(0.2, 10.0, 6.25)
    courses = [m for m in link.sent if m.command == M.MAV_CMD_GUIDED_CHANGE_HEADING]
    assert [round(m.param2, 2) for m in courses] == [0.0, 10.0]
    assert all(0.0 <= m.param2 < 360.0 and m.param1 == 0 for m in courses)


def test_every_refusal_is_reported_with_vehicle_command_and_result() -> None:
    refusals: list[Refusal] = []
    c = Commander(FakeLink(), 7, refusals.append)  # type: ignore[arg-type]
    c.set_speed(3.0, 40.0)
    ack = M.MAVLink_command_ack_message(
        M.MAV_CMD_GUIDED_CHANGE_SPEED, M.MAV_RESULT_FAILED, 0, 0, 255, 190
    )
    c.on_ack(3.1, ack)
    ok = M.MAVLink_command_ack_message(
        M.MAV_CMD_GUIDED_CHANGE_HEADING, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190
    )
    c.on_ack(3.1, ok)
    assert len(refusals) == 1
    assert str(refusals[0]) == (
        "t=3.10s vehicle 7 refused MAV_CMD_GUIDED_CHANGE_SPEED: MAV_RESULT_FAILED"
    )
