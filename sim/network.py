"""UDP and TCP endpoints for the simulated vehicles (the socket edge).

Each endpoint is a non-blocking UDP socket bound to a local address, serving one or
more vehicles. It sends to every peer it has heard from (as ArduPilot's UDP server
ports do) and to fixed ``--out`` addresses, and decodes what arrives with its own
MAVLink parser.
"""

from __future__ import annotations

import contextlib
import socket
from dataclasses import dataclass, field
from typing import Any, Union

from pymavlink.dialects.v20 import ardupilotmega as mavlink

Address = tuple[str, int]
Endpoint = Union["UdpEndpoint", "TcpEndpoint"]


def parse_address(text: str) -> Address:
    """'HOST:PORT' (optionally prefixed 'udp:' or 'udpout:') -> (host, port)."""
    body = text
    for prefix in ("udpout:", "udp:", "udpin:"):
        if body.startswith(prefix):
            body = body[len(prefix) :]
    host, sep, port = body.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"expected HOST:PORT (for example 127.0.0.1:14550), got {text!r}")
    return host, int(port)


def _bind(sock: socket.socket, addr: Address, proto: str, vehicles: list[int]) -> None:
    """Bind, or close the socket and say which vehicles could not get their port."""
    try:
        sock.bind(addr)
    except OSError as exc:
        sock.close()
        raise OSError(
            f"cannot bind {proto} {addr[0]}:{addr[1]} for vehicle(s) {vehicles}: {exc.strerror}"
        ) from exc


@dataclass
class Received:
    msg: Any
    raw: bytes
    peer: Address


@dataclass
class UdpEndpoint:
    bind: Address
    vehicles: list[int]
    outs: list[Address] = field(default_factory=list)
    sock: socket.socket = field(init=False)
    peers: list[Address] = field(init=False)
    parser: Any = field(init=False)

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 21)
        _bind(self.sock, self.bind, "UDP", self.vehicles)
        self.sock.setblocking(False)
        self.peers = list(self.outs)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def sockets(self) -> list[socket.socket]:
        return [self.sock]

    def readable(self, sock: socket.socket) -> list[Received]:
        return self.receive()

    def send(self, packet: bytes) -> None:
        for peer in self.peers:
            # A full buffer or a closed peer port: the packet is lost, as on a radio link.
            with contextlib.suppress(BlockingIOError, ConnectionRefusedError):
                self.sock.sendto(packet, peer)

    def receive(self) -> list[Received]:
        out: list[Received] = []
        while True:
            try:
                data, peer = self.sock.recvfrom(65536)
            except (BlockingIOError, ConnectionRefusedError):
                return out
            if peer not in self.peers:
                self.peers.append(peer)
            try:
                msgs = self.parser.parse_buffer(data) or []
            except mavlink.MAVError:
                continue
            for m in msgs:
                if m.get_type() != "BAD_DATA":
                    out.append(Received(m, bytes(m.get_msgbuf()), peer))

    def close(self) -> None:
        self.sock.close()


@dataclass
class TcpEndpoint:
    """A TCP server for one or more vehicles, like ArduPilot SITL's SERIAL0 on 5760:
    any number of ground stations connect; each gets every packet."""

    bind: Address
    vehicles: list[int]
    outs: list[Address] = field(default_factory=list)
    sock: socket.socket = field(init=False)
    clients: dict[socket.socket, Any] = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        _bind(self.sock, self.bind, "TCP", self.vehicles)
        self.sock.listen(8)
        self.sock.setblocking(False)

    @property
    def port(self) -> int:
        return int(self.sock.getsockname()[1])

    def sockets(self) -> list[socket.socket]:
        return [self.sock, *self.clients]

    def send(self, packet: bytes) -> None:
        for client in list(self.clients):
            try:
                client.sendall(packet)
            except (BlockingIOError, BrokenPipeError, ConnectionResetError):
                self._drop(client)

    def _drop(self, client: socket.socket) -> None:
        self.clients.pop(client, None)
        client.close()

    def readable(self, sock: socket.socket) -> list[Received]:
        if sock is self.sock:
            with contextlib.suppress(BlockingIOError):
                client, _ = self.sock.accept()
                client.setblocking(False)
                client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                parser = mavlink.MAVLink(None)
                parser.robust_parsing = True
                self.clients[client] = parser
            return []
        out: list[Received] = []
        parser = self.clients.get(sock)
        if parser is None:
            return out
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            return out
        except ConnectionResetError:
            data = b""
        if not data:
            self._drop(sock)
            return out
        peer = sock.getpeername()
        for m in parser.parse_buffer(data) or []:
            if m.get_type() != "BAD_DATA":
                out.append(Received(m, bytes(m.get_msgbuf()), peer))
        return out

    def close(self) -> None:
        for client in list(self.clients):
            self._drop(client)
        self.sock.close()
