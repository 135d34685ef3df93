"""A pymavlink ground station against the simulator over real UDP on 127.0.0.1."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from tests.mavclient import Gcs
from tests.simproc import SimProcess, running_sim

pytestmark = pytest.mark.slow

LISTED = [
    "HEARTBEAT",
    "GLOBAL_POSITION_INT",
    "LOCAL_POSITION_NED",
    "ATTITUDE",
    "VFR_HUD",
    "SYS_STATUS",
    "GPS_RAW_INT",
    "EXTENDED_SYS_STATE",
]


@pytest.fixture(scope="module")
def sim() -> Iterator[SimProcess]:
    args = ["--count", "2", "--base-port", "0", "--speedup", "4", "--param", "SIM_SP_TIMEOUT=0"]
    with running_sim(args, count=2) as s:
        yield s


@pytest.fixture()
def gcs(sim: SimProcess) -> Iterator[Gcs]:
    with Gcs(sim.port(1)) as g:
        g.connect()
        yield g


def test_every_listed_message_arrives(gcs: Gcs) -> None:
    gcs.collect(2.0)
    kinds = {m.get_type() for m in gcs.seen}
    assert set(LISTED) <= kinds
    hb = next(m for m in gcs.seen if m.get_type() == "HEARTBEAT")
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == M.MAV_TYPE_FIXED_WING and hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == 15 and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    ess = next(m for m in gcs.seen if m.get_type() == "EXTENDED_SYS_STATE")
    assert ess.landed_state == M.MAV_LANDED_STATE_IN_AIR
    assert all(m.get_header().mlen > 0 for m in gcs.seen)  # MAVLink 2 framing
    assert gcs.seen[0].get_msgbuf()[0] == 0xFD


def test_home_autopilot_version_and_request_message(gcs: Gcs) -> None:
    ack = gcs.command_long(1, M.MAV_CMD_GET_HOME_POSITION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    home = gcs.wait("HOME_POSITION")
    assert home.latitude == pytest.approx(21.25e7, abs=1)
    ack = gcs.command_long(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    av = gcs.wait("AUTOPILOT_VERSION")
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    ack = gcs.command_long(1, M.MAV_CMD_REQUEST_MESSAGE, 9999)
    assert ack.result == M.MAV_RESULT_DENIED


def test_speed_and_heading_commands_show_in_telemetry(gcs: Gcs) -> None:
    ack = gcs.command_long(1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 30.0, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    ack = gcs.command_long(1, M.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 180.0, 5.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    gpi = None
    for _ in range(400):
        gpi = gcs.wait("GLOBAL_POSITION_INT")
        if abs(math.hypot(gpi.vx, gpi.vy) - 3000) < 5 and abs(gpi.hdg - 18000) <= 20:
            break
    assert gpi is not None
    assert gpi.hdg == pytest.approx(18000, abs=20)
    hud = gcs.wait("VFR_HUD", fresh=True)
    assert hud.groundspeed == pytest.approx(30.0, abs=0.05)
    assert hud.heading == pytest.approx(180, abs=1)
    assert math.hypot(gpi.vx, gpi.vy) == pytest.approx(3000, abs=10)
    assert gpi.vx < 0  # heading south: negative north velocity


def test_refusals_use_arduplane_result_codes(gcs: Gcs) -> None:
    assert gcs.command_long(1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 80.0, 0).result == (
        M.MAV_RESULT_FAILED
    )
    assert gcs.command_long(1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 1, 20.0, 0).result == (
        M.MAV_RESULT_DENIED
    )
    assert gcs.command_long(1, M.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 400.0, 0).result == (
        M.MAV_RESULT_DENIED
    )
    assert gcs.command_long(1, M.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, 21e7, 81e7, 100).result == (
        M.MAV_RESULT_UNSUPPORTED  # only as COMMAND_INT, like ArduPlane
    )
    assert gcs.command_long(1, M.MAV_CMD_NAV_TAKEOFF).result == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command_long(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_FAILED


def test_outside_guided_speed_commands_fail(gcs: Gcs) -> None:
    ack = gcs.command_long(1, M.MAV_CMD_DO_SET_MODE, 1, 12)  # LOITER
    assert ack.result == M.MAV_RESULT_ACCEPTED
    gcs.wait("HEARTBEAT", custom_mode=12)
    assert gcs.command_long(1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 20.0, 0).result == (
        M.MAV_RESULT_FAILED
    )
    assert gcs.command_long(1, M.MAV_CMD_GUIDED_CHANGE_HEADING, 0, 90.0, 0).result == (
        M.MAV_RESULT_FAILED
    )
    ack = gcs.command_long(1, M.MAV_CMD_DO_SET_MODE, 1, 15)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    gcs.wait("HEARTBEAT", custom_mode=15)


def test_command_for_another_sysid_is_neither_acted_on_nor_acked(sim: SimProcess) -> None:
    with Gcs(sim.port(1)) as g:
        g.connect()
        g.send(
            M.MAVLink_command_long_message(
                2, 1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, 33.0, 0, 0, 0, 0, 0
            )
        )
        msgs = g.collect(1.5)
        assert not [m for m in msgs if m.get_type() == "COMMAND_ACK"]
        hud = g.wait("VFR_HUD", fresh=True)
        assert hud.groundspeed != pytest.approx(33.0, abs=0.5)
    with Gcs(sim.port(2)) as g2:
        g2.connect()
        hud = g2.wait("VFR_HUD")
        assert hud.groundspeed == pytest.approx(25.0, abs=0.01)


def test_parameters_and_message_interval(gcs: Gcs) -> None:
    gcs.send(M.MAVLink_param_request_read_message(1, 1, b"AIRSPEED_MAX", -1))
    pv = gcs.wait("PARAM_VALUE", param_id="AIRSPEED_MAX")
    assert pv.param_value == pytest.approx(35.0)
    gcs.send(M.MAVLink_param_set_message(1, 1, b"AIRSPEED_MAX", 32.0, M.MAV_PARAM_TYPE_REAL32))
    pv = gcs.wait("PARAM_VALUE", param_id="AIRSPEED_MAX")
    assert pv.param_value == pytest.approx(32.0)
    assert gcs.command_long(1, M.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 33.0, 0).result == (
        M.MAV_RESULT_FAILED
    )
    gcs.send(M.MAVLink_param_set_message(1, 1, b"AIRSPEED_MAX", 35.0, M.MAV_PARAM_TYPE_REAL32))
    gcs.wait("PARAM_VALUE", param_id="AIRSPEED_MAX")
    gcs.send(M.MAVLink_param_request_list_message(1, 1))
    names = set()
    for _ in range(60):
        for m in gcs.collect(0.1):
            if m.get_type() == "PARAM_VALUE":
                names.add(m.param_id)
        if {"SYSID_THISMAV", "AIRSPEED_MIN", "AIRSPEED_MAX"} <= names:
            break
    assert {"SYSID_THISMAV", "AIRSPEED_MIN", "AIRSPEED_MAX"} <= names
    # 2 Hz ATTITUDE: at most a few in one simulated second (speedup 4: 0.25 s wall).
    ack = gcs.command_long(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 1e6)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    gcs.collect(0.3)
    msgs = gcs.collect(2.0)  # 8 simulated seconds
    n_att = sum(m.get_type() == "ATTITUDE" for m in msgs)
    n_gpi = sum(m.get_type() == "GLOBAL_POSITION_INT" for m in msgs)
    assert 6 <= n_att <= 10
    assert n_gpi > 60
    ack = gcs.command_long(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
