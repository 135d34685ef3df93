"""A minimal pymavlink ground station for tests: own UDP socket, one codec per peer."""

from __future__ import annotations

import socket
import time
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink


class Gcs:
    def __init__(self, port: int, host: str = "127.0.0.1", sysid: int = 255) -> None:
        self.addr = (host, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.seen: list[Any] = []
        self.pending: list[Any] = []

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> Gcs:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def send(self, msg: Any) -> None:
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sock.sendto(buf, self.addr)

    def heartbeat(self) -> None:
        self.send(
            mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3
            )
        )

    def _take(self, data: bytes, out: list[Any]) -> None:
        for m in self.parser.parse_buffer(data) or []:
            if m.get_type() != "BAD_DATA":
                out.append(m)
                self.seen.append(m)
                self.pending.append(m)
        if len(self.pending) > 5000:
            del self.pending[:-2000]

    def recv(self, timeout_s: float = 0.05) -> list[Any]:
        """What arrives within ``timeout_s``: returns once something has arrived and
        nothing more is waiting."""
        out: list[Any] = []
        self.sock.settimeout(max(timeout_s, 1e-4))
        try:
            data, _ = self.sock.recvfrom(65536)
        except TimeoutError:
            return out
        self._take(data, out)
        self.sock.setblocking(False)
        try:
            while True:
                data, _ = self.sock.recvfrom(65536)
                self._take(data, out)
        except BlockingIOError:
            return out
        finally:
            self.sock.settimeout(0.05)

    def collect(self, duration_s: float) -> list[Any]:
        """Everything that arrives during ``duration_s``."""
        out: list[Any] = []
        end = time.monotonic() + duration_s
        while (left := end - time.monotonic()) > 0:
            out += self.recv(left)
        return out

    def wait(self, kind: str, timeout_s: float = 5.0, fresh: bool = False, **match: Any) -> Any:
        """The first message of ``kind`` matching the fields, received or to come
        (``fresh``: only one that arrives from now on)."""
        if fresh:
            self.recv(0.0)
            self.pending.clear()
        end = time.monotonic() + timeout_s
        while True:
            for k, m in enumerate(self.pending):
                if m.get_type() == kind and all(getattr(m, f) == v for f, v in match.items()):
                    del self.pending[k]
                    return m
            if time.monotonic() >= end:
                break
            self.recv(0.05)
        raise TimeoutError(f"no {kind} {match} within {timeout_s} s")

    def command_long(
        self, target: int, command: int, *params: float, timeout_s: float = 3.0
    ) -> Any:
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        self.send(mavlink.MAVLink_command_long_message(target, 1, command, 0, *p))
        return self.wait("COMMAND_ACK", timeout_s, command=command)

    def connect(self, timeout_s: float = 5.0) -> Any:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.heartbeat()
            for m in self.recv(0.2):
                if m.get_type() == "HEARTBEAT":
                    return m
        raise TimeoutError("no HEARTBEAT from the vehicle")
