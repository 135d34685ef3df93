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


def test_unacknowledged_commands_are_retried_and_a_lossy_link_gets_copies() -> None:
    sent: list[Any] = []
    c = _commander(sent, [])
    c.set_speed(0.0, 25.0)
    assert len(sent) == 1 and c.copies == 1
    c.retry(0.05)
    assert len(sent) == 1  # not due yet
    c.retry(0.1)
    assert len(sent) == 2 and sent[-1].param2 == 25.0 and c.retries == 1
    t = 0.1
    while c.copies == 1:  # nothing ever acknowledged: the link counts as lossy
        t += 0.1
        c.retry(t)
    assert c.miss_rate >= 0.05
    n = len(sent)
    c.set_speed(t + 0.1, 20.0)
    assert len(sent) == n + 2 and sent[-1].param2 == sent[-2].param2 == 20.0
    while c.copies < 3:
        t += 0.1
        c.retry(t)
    # Acknowledged again: back to single commands, and the round trip is measured.
    for k in range(60):
        t += 0.1
        c.set_speed(t, 20.0 + (k % 2))
        c.on_ack(t + 0.04, Ack(M.MAV_CMD_GUIDED_CHANGE_SPEED, M.MAV_RESULT_ACCEPTED))
    assert c.copies == 1 and abs(c.rtt_s - 0.04) < 0.005


def test_a_changed_setpoint_is_confirmed_on_a_delaying_link_only() -> None:
    """Over jitter an older command can arrive after a newer one and hold the vehicle
    on it until the next keep-alive (faults campaign draw 247: a leader capped for one
    frame at 22.4 m/s, released at once, flew the cap for 1.3 s and came within 0.95 m
    of d_s of its follower). On a link where a change took 0.3 s to be acknowledged,
    a change goes out once more that long after it (the newest value, once: a cap
    released a frame later is confirmed as released); in lockstep on a clean link (every
    ACK read before the next frame) nothing more is sent."""
    speed = M.MAV_CMD_GUIDED_CHANGE_SPEED
    now = [0.0]

    def flown(delay_s: float) -> tuple[list[tuple[float, float]], Commander]:
        sent: list[tuple[float, float]] = []
        c = Commander(7, ANCHOR, lambda m: sent.append((now[0], round(m.param2, 2))), print)
        now[0] = 0.0
        c.set_speed(0.0, 25.0)
        c.on_ack(delay_s, Ack(speed, M.MAV_RESULT_ACCEPTED))
        for t, v in ((1.0, 22.4), (1.1, 26.0)):  # a one-frame cap, released
            now[0] = t
            c.set_speed(t, v)
            c.on_ack(t, Ack(speed, M.MAV_RESULT_ACCEPTED))
            c.retry(t)
        for k in range(12, 20):
            now[0] = round(0.1 * k, 1)
            c.retry(now[0])
            c.on_ack(now[0], Ack(speed, M.MAV_RESULT_ACCEPTED))
        return sent, c

    sent, c = flown(0.0)
    assert sent == [(0.0, 25.0), (1.0, 22.4), (1.1, 26.0)] and c.confirms == 0
    sent, c = flown(0.3)
    assert sent == [(0.0, 25.0), (1.0, 22.4), (1.1, 26.0), (1.4, 26.0)]
    assert c.confirms == 1


def test_keep_alive_repeats_the_last_setpoints_and_a_retry_does_not_delay_it() -> None:
    """A vehicle whose telemetry is lost keeps its last setpoints alive (the uplink may
    still work): heading then speed, each a keep-alive period after it last went out
    whole. A retry resends without moving that time; a forgotten setpoint is not sent."""
    sent: list[Any] = []
    c = _commander(sent, [])
    c.set_course(0.0, 90.0, 6.0)
    c.set_speed(0.0, 24.0, 0.5)
    c.on_ack(0.05, Ack(M.MAV_CMD_GUIDED_CHANGE_HEADING, M.MAV_RESULT_ACCEPTED))
    c.retry(0.1)  # the speed command was not acknowledged: sent again
    assert [(m.command, m.param2) for m in sent[2:]] == [(M.MAV_CMD_GUIDED_CHANGE_SPEED, 24.0)]
    c.on_ack(0.15, Ack(M.MAV_CMD_GUIDED_CHANGE_SPEED, M.MAV_RESULT_ACCEPTED))
    assert c.copies == 1  # one retry in two commands, then an ACK: one copy each
    c.keep_alive(0.9)
    assert len(sent) == 3  # neither is due
    c.keep_alive(1.0)  # both are, the retry at 0.1 s notwithstanding
    assert [(m.command, m.param2, m.param3) for m in sent[3:]] == [
        (M.MAV_CMD_GUIDED_CHANGE_HEADING, 90.0, 6.0),
        (M.MAV_CMD_GUIDED_CHANGE_SPEED, 24.0, 0.5),
    ]
    c.keep_alive(1.5)
    assert len(sent) == 5  # sent whole at 1.0 s: due again at 2.0 s
    c.forget()
    c.keep_alive(5.0)
    c.retry(5.0)
    assert len(sent) == 5  # nothing known to send


def test_a_wire_float_is_numpys_float32_cast() -> None:
    """``wire_float`` (struct's float32) rounds as numpy's cast does, to the bit, and
    past float32's range gives numpy's infinities."""
    import math
    import random

    import numpy as np

    from bridge.edge import wire_float

    rng = random.Random(5)
    values = [rng.uniform(-400.0, 400.0) for _ in range(20_000)]
    values += [rng.uniform(-1.0, 1.0) * 10.0 ** rng.randint(-50, 50) for _ in range(5_000)]
    values += [0.0, -0.0, 1e-46, 3.4028235e38, 3.4028236e38, 1e39, -1e39, math.inf, -math.inf]
    with np.errstate(over="ignore"):
        for v in values:
            want = float(np.float32(v))
            assert math.copysign(1.0, wire_float(v)) == math.copysign(1.0, want)
            assert wire_float(v) == want, v
    assert math.isnan(wire_float(math.nan))


def test_a_setpoints_parameters_are_each_a_wire_float() -> None:
    """``command_long`` casts a setpoint's three parameters in one ``struct`` call: each
    is ``wire_float`` of its value to the bit (NaN, the infinities past float32's
    range, -0.0), with one of them out of range too, and the packed frame is the same."""
    import math
    import random

    from bridge.edge import command_long, wire_float

    rng = random.Random(8)
    odd = [0, 2, -0.0, math.nan, math.inf, -math.inf, 3.4028236e38, -1e39, 1e-46, 1e300]
    codec = M.MAVLink(None, 255, 190)
    for _ in range(20_000):
        params = [
            rng.choice(odd)
            if rng.random() < 0.2
            else rng.uniform(-1, 1) * 10.0 ** rng.randint(-45, 45)
            for _ in range(3)
        ]
        msg = command_long(7, M.MAV_CMD_GUIDED_CHANGE_HEADING, *params)
        got = (msg.param1, msg.param2, msg.param3)
        for g, v in zip(got, params, strict=True):
            want = wire_float(v)
            assert (math.isnan(g) and math.isnan(want)) or (
                g == want and math.copysign(1.0, g) == math.copysign(1.0, want)
            ), (params, got)
        assert (msg.param4, msg.param5, msg.param6, msg.param7) == (0.0, 0.0, 0.0, 0.0)
        one_by_one = M.MAVLink_command_long_message(
            7, 1, M.MAV_CMD_GUIDED_CHANGE_HEADING, 0, *map(wire_float, params), 0, 0, 0, 0
        )
        assert msg.pack(codec) == one_by_one.pack(codec)


def test_a_keep_alive_resends_the_message_sent_but_never_twice_in_a_frame() -> None:
    """A keep-alive of an unchanged setpoint sends the same message object again (no
    new one made); a second send of one command in the same frame is a new object (a
    link takes a second send of one object for a copy and sends it apart); a changed
    setpoint is a new message."""
    sent: list[Any] = []
    c = _commander(sent, [])
    c.set_speed(0.0, 25.0)
    c.set_speed(1.0, 25.0)  # keep-alive: the same message
    assert sent[1] is sent[0]
    c._send(1.0, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 25.0, 0.0)  # again at 1.0 s: new
    assert sent[2] is not sent[1] and sent[2].param2 == sent[1].param2 == 25.0
    c.set_speed(1.1, 22.0)  # changed
    assert sent[3] is not sent[2] and sent[3].param2 == 22.0
    c.set_course(1.1, 90.0, 3.0)  # another command: its own message
    c.set_course(2.1, 90.0, 3.0)
    assert sent[5] is sent[4] and sent[4].command == M.MAV_CMD_GUIDED_CHANGE_HEADING
    c.set_speed(2.2, 22.0)  # 1.1 s on: the speed's keep-alive, the 22 m/s message
    assert sent[6] is sent[3]
