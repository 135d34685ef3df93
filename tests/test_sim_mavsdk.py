"""MAVSDK-Python 4 (the ctypes API) against the simulator over real UDP."""

from __future__ import annotations

import asyncio
import json
import socket

import pytest

from tests.simproc import running_sim

pytestmark = pytest.mark.slow

mavsdk = pytest.importorskip("mavsdk")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def _exercise(port: int) -> dict[int, dict[str, object]]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.mavlink_direct import MavlinkMessage

    drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        await drone.add_any_connection(f"udpin://127.0.0.1:{port}")
        systems = []
        for _ in range(100):
            systems = await drone.get_systems()
            if len(systems) >= 3:
                break
            await asyncio.sleep(0.1)
        out: dict[int, dict[str, object]] = {}
        for system in systems:
            sid = await system.get_system_id()
            telemetry = TelemetryAsync(system)
            stream = []
            async for p in telemetry.subscribe_position():
                stream.append(p)
                if len(stream) == 5:
                    break
            pos = stream[-1]
            action = ActionAsync(system)
            await action.set_current_speed(27.0)
            direct = MavlinkDirectAsync(system)
            fields = {
                "target_system": sid,
                "target_component": 1,
                "command": 43002,
                "confirmation": 0,
                "param1": 0,
                "param2": 200.0,
                "param3": 5.0,
                "param4": 0,
                "param5": 0,
                "param6": 0,
                "param7": 0,
            }
            ack = await direct.send_command(
                MavlinkMessage(
                    message_name="COMMAND_LONG",
                    target_system_id=sid,
                    target_component_id=1,
                    fields_json=json.dumps(fields),
                )
            )
            out[sid] = {"position": pos, "ack": json.loads(ack.fields_json)}
        return out
    finally:
        drone.destroy()


def test_mavsdk_discovers_streams_and_commands_three_vehicles() -> None:
    port = free_udp_port()
    args = [
        "--count",
        "3",
        "--base-port",
        "0",
        "--out",
        f"127.0.0.1:{port}",
        "--param",
        "SIM_SP_TIMEOUT=0",
    ]
    with running_sim(args, count=3):
        result = asyncio.run(asyncio.wait_for(_exercise(port), timeout=60))
    assert sorted(result) == [1, 2, 3]
    for sid, r in result.items():
        pos = r["position"]
        assert pos is not None
        assert pos.latitude_deg == pytest.approx(21.25, abs=0.01), sid  # type: ignore[attr-defined]
        assert pos.longitude_deg == pytest.approx(81.63, abs=0.02), sid  # type: ignore[attr-defined]
        ack = r["ack"]
        assert isinstance(ack, dict)
        assert ack["command"] == 43002 and ack["result"] == 0, ack
