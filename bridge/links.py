"""MAVLink links to vehicles, by connection string as mavutil spells them (the I/O edge).

- ``udpout:HOST:PORT``: send to a vehicle that listens (the simulator, ArduPilot
  SITL's UDP ports); heartbeats go out first so it learns where to answer.
- ``udpin:HOST:PORT``: listen for vehicles that send to us (``--out`` targets, a
  telemetry radio); answer the address they send from.
- ``tcp:HOST:PORT``: connect to a vehicle that serves TCP (ArduPilot SITL's 5760).

Each link has its own MAVLink 2 codec (sysid 255 by default) and parser.
"""

from __future__ import annotations

import contextlib
import socket
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER


class LinkError(OSError):
    pass


def parse_connection(text: str) -> tuple[str, str, int]:
    kind, sep, rest = text.partition(":")
    host, sep2, port = rest.rpartition(":")
    if kind not in ("udpout", "udpin", "udp", "tcp") or not sep or not sep2 or not port.isdigit():
        raise ValueError(
            f"expected a connection string udpout:HOST:PORT, udpin:HOST:PORT or "
            f"tcp:HOST:PORT, got {text!r}"
        )
    return ("udpin" if kind == "udp" else kind), host, int(port)


@dataclass
class Link:
    connection: str
    sysid: int = GCS_SYSID
    compid: int = GCS_COMPID
    sock: socket.socket = field(init=False)
    codec: Any = field(init=False)
    parser: Any = field(init=False)
    peer: tuple[str, int] | None = field(init=False, default=None)
    kind: str = field(init=False)
    bytes_in: int = field(init=False, default=0)
    bytes_out: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        self.kind, host, port = parse_connection(self.connection)
        try:
            if self.kind == "tcp":
                self.sock = socket.create_connection((host, port), timeout=10)
                self.peer = (host, port)
            else:
                self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
                if self.kind == "udpin":
                    self.sock.bind((host, port))
                else:
                    self.sock.bind(
                        ("0.0.0.0" if host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0)
                    )
                    self.peer = (host, port)
        except OSError as exc:
            raise LinkError(f"{self.connection}: {exc.strerror or exc}") from exc
        self.sock.setblocking(False)
        self.codec = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, msg: Any) -> bytes:
        buf: bytes = msg.pack(self.codec)
        self.codec.seq = (self.codec.seq + 1) % 256
        self.send_raw(buf)
        return buf

    def send_raw(self, buf: bytes) -> None:
        if self.peer is None:
            return  # udpin: nobody has spoken yet
        with contextlib.suppress(BlockingIOError, ConnectionRefusedError):
            if self.kind == "tcp":
                self.sock.sendall(buf)
            else:
                self.sock.sendto(buf, self.peer)
            self.bytes_out += len(buf)

    def receive(self) -> list[tuple[Any, bytes]]:
        out: list[tuple[Any, bytes]] = []
        while True:
            try:
                if self.kind == "tcp":
                    data = self.sock.recv(65536)
                    if not data:
                        raise LinkError(f"{self.connection}: closed by the vehicle")
                else:
                    data, addr = self.sock.recvfrom(65536)
                    if self.kind == "udpin":
                        self.peer = addr
            except (BlockingIOError, ConnectionRefusedError):
                return out
            self.bytes_in += len(data)
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    out.append((m, bytes(m.get_msgbuf())))

    def close(self) -> None:
        self.sock.close()
