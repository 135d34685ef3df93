"""UDP and TCP transports on non-blocking sockets."""

from __future__ import annotations

import contextlib
import socket

from transport.base import (
    Address,
    Datagram,
    MonotonicClock,
    Transport,
    TransportClosed,
    TransportError,
)
from transport.clock import WallClock
from transport.connection import Connection, parse_connection

BUFFER_BYTES = 1 << 21
LOCAL_HOSTS = ("127.0.0.1", "localhost")


def _bind(sock: socket.socket, addr: Address, what: str) -> None:
    try:
        sock.bind(addr)
    except (OSError, OverflowError) as exc:
        sock.close()
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise TransportError(f"cannot bind {what} {addr[0]}:{addr[1]}: {reason}") from exc


def _resolve(host: str) -> str:
    """The IPv4 address a host name stands for (datagrams arrive from an address)."""
    try:
        return socket.gethostbyname(host)
    except OSError as exc:
        raise TransportError(f"cannot resolve {host!r}: {exc}") from exc


def _udp_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, BUFFER_BYTES)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, BUFFER_BYTES)
    return sock


READ_LIMIT = 2048
"""Datagrams taken per read: a flood cannot hold a reader in one call; the rest is
``pending`` for the next."""


class _UdpSocket:
    """What both UDP transports share: a non-blocking socket, read ``READ_LIMIT``
    datagrams at a time."""

    _sock: socket.socket
    _more = False

    def _drain(self) -> list[Datagram]:
        out: list[Datagram] = []
        self._more = False
        for _ in range(READ_LIMIT):
            try:
                data, addr = self._sock.recvfrom(65536)
            except (BlockingIOError, ConnectionRefusedError):
                return out
            out.append(Datagram(data, addr))
        self._more = True
        return out

    def sockets(self) -> list[socket.socket]:
        return [self._sock]

    @property
    def pending(self) -> bool:
        return self._more

    def close(self) -> None:
        self._sock.close()


class UdpClient(_UdpSocket):
    """A ground station's UDP link: ``udpout`` sends to a listening vehicle (from a local
    port of its own); ``udpin`` listens and answers the address the vehicle sends from.
    Either way it takes datagrams from that one address only."""

    def __init__(self, connection: Connection) -> None:
        if connection.kind not in ("udpout", "udpin"):
            raise TransportError(f"{connection}: not a UDP connection")
        self.connection = connection
        self._sock = _udp_socket()
        if connection.kind == "udpin":
            _bind(self._sock, (connection.host, connection.port), "UDP")
            self._peer: Address | None = None
        else:
            local = "127.0.0.1" if connection.host in LOCAL_HOSTS else "0.0.0.0"
            _bind(self._sock, (local, 0), "UDP")
            self._peer = (_resolve(connection.host), connection.port)
        self._sock.setblocking(False)
        self.bytes_in = 0
        self.bytes_out = 0
        self.foreign_datagrams = 0
        """Datagrams from anyone but the link's peer: dropped, counted."""

    @property
    def name(self) -> str:
        return str(self.connection)

    def send(self, data: bytes) -> None:
        if self._peer is None:
            return  # udpin: nobody has spoken yet
        with contextlib.suppress(BlockingIOError, ConnectionRefusedError):
            self._sock.sendto(data, self._peer)
            self.bytes_out += len(data)

    def receive(self) -> list[Datagram]:
        """What the peer sent: ``udpout`` its vehicle's address, ``udpin`` the first
        address heard from (a second sender cannot take the link over)."""
        got = self._drain()
        if got and self._peer is None:
            self._peer = got[0].source
        out = [d for d in got if d.source == self._peer]
        self.foreign_datagrams += len(got) - len(out)
        self.bytes_in += sum(len(d.data) for d in out)
        return out


class UdpServer(_UdpSocket):
    """A vehicle's UDP port: sends to every peer it has heard from and to fixed
    ``outs`` (a ground station that listens)."""

    def __init__(self, bind: Address, outs: list[Address] | None = None) -> None:
        self._sock = _udp_socket()
        _bind(self._sock, bind, "UDP")
        self._sock.setblocking(False)
        self.bind = bind
        self.peers: list[Address] = list(outs or [])

    @property
    def port(self) -> int:
        return int(self._sock.getsockname()[1])

    @property
    def name(self) -> str:
        return f"udpout:{self.bind[0]}:{self.port}"

    def send(self, data: bytes) -> None:
        for peer in self.peers:
            # A full buffer or a closed peer port: lost, as on a radio link.
            with contextlib.suppress(BlockingIOError, ConnectionRefusedError):
                self._sock.sendto(data, peer)

    def receive(self) -> list[Datagram]:
        out = self._drain()
        for d in out:
            if d.source is not None and d.source not in self.peers:
                self.peers.append(d.source)
        return out


class TcpClient:
    """A TCP connection to a vehicle that serves TCP (ArduPilot SITL's 5760)."""

    def __init__(self, connection: Connection, timeout_s: float = 10.0) -> None:
        self.connection = connection
        try:
            self._sock = socket.create_connection(
                (connection.host, connection.port), timeout=timeout_s
            )
        except (OSError, OverflowError) as exc:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
            raise TransportError(f"{connection}: {reason}") from exc
        self._sock.setblocking(False)
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._peer: Address = (connection.host, connection.port)
        self._closed = False

    @property
    def name(self) -> str:
        return str(self.connection)

    def send(self, data: bytes) -> None:
        if self._closed:
            return
        with contextlib.suppress(BlockingIOError, BrokenPipeError, ConnectionResetError):
            self._sock.sendall(data)

    def receive(self) -> list[Datagram]:
        out: list[Datagram] = []
        self._more = False
        while not self._closed:
            if len(out) >= READ_LIMIT:
                self._more = True
                return out
            try:
                data = self._sock.recv(65536)
            except BlockingIOError:
                return out
            except ConnectionResetError:
                data = b""
            if not data:
                self._closed = True
                if out:
                    return out
                raise TransportClosed(f"{self.name}: closed by the vehicle")
            out.append(Datagram(data, self._peer, stream=1))
        raise TransportClosed(f"{self.name}: closed by the vehicle")

    def sockets(self) -> list[socket.socket]:
        return [] if self._closed else [self._sock]

    _more = False

    @property
    def pending(self) -> bool:
        return self._more and not self._closed

    def close(self) -> None:
        self._closed = True
        self._sock.close()


class TcpServer:
    """A TCP server, like ArduPilot SITL's SERIAL0: any number of clients connect, and
    each gets every packet. ``generation`` changes whenever the set of sockets does."""

    def __init__(self, bind: Address) -> None:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        _bind(self._sock, bind, "TCP")
        self._sock.listen(8)
        self._sock.setblocking(False)
        self.bind = bind
        self._clients: dict[socket.socket, int] = {}
        self._next_stream = 1
        self.generation = 0

    @property
    def port(self) -> int:
        return int(self._sock.getsockname()[1])

    @property
    def name(self) -> str:
        return f"tcp:{self.bind[0]}:{self.port}"

    @property
    def clients(self) -> int:
        return len(self._clients)

    def send(self, data: bytes) -> None:
        for client in list(self._clients):
            try:
                client.sendall(data)
            except (BlockingIOError, BrokenPipeError, ConnectionResetError):
                self._drop(client)

    def _drop(self, client: socket.socket) -> None:
        if self._clients.pop(client, None) is not None:
            self.generation += 1
        client.close()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._sock.accept()
            except BlockingIOError:
                return
            client.setblocking(False)
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._clients[client] = self._next_stream
            self._next_stream += 1
            self.generation += 1

    def receive(self) -> list[Datagram]:
        self._accept()
        out: list[Datagram] = []
        for client, stream in list(self._clients.items()):
            while True:
                try:
                    data = client.recv(65536)
                except BlockingIOError:
                    break
                except (ConnectionResetError, OSError):
                    data = b""
                if not data:
                    self._drop(client)
                    break
                try:
                    peer = client.getpeername()
                except OSError:
                    peer = None
                out.append(Datagram(data, peer, stream))
        return out

    def sockets(self) -> list[socket.socket]:
        return [self._sock, *self._clients]

    @property
    def pending(self) -> bool:
        return False

    def close(self) -> None:
        for client in list(self._clients):
            self._drop(client)
        self._sock.close()


class ReconnectingTcpClient:
    """A TCP link to a vehicle that may not be up yet, or may go away and come back (an
    ArduPlane SITL started later, or restarted): while it is down, ``receive`` returns
    nothing and sends are dropped, and a connection is tried every ``retry_s`` (each
    with a ``connect_s`` timeout). Each connection is a new stream (``Datagram.stream``
    counts them), so a reader never joins the bytes of two. For a long-running service;
    ``TcpClient`` fails at once instead."""

    def __init__(
        self,
        connection: Connection,
        clock: MonotonicClock | None = None,
        retry_s: float = 2.0,
        connect_s: float = 0.5,
    ) -> None:
        self.connection = connection
        self.clock: MonotonicClock = clock or WallClock()
        self.retry_s = retry_s
        self.connect_s = connect_s
        self._inner: TcpClient | None = None
        self._next_try = -float("inf")
        self.generation = 0
        """Bumped at every connection and loss (the poller re-reads ``sockets``)."""
        self.connections = 0
        self._closed = False
        self._try()

    @property
    def name(self) -> str:
        return str(self.connection)

    @property
    def connected(self) -> bool:
        return self._inner is not None

    def _try(self) -> None:
        now = self.clock.monotonic_s()
        if self._closed or self._inner is not None or now < self._next_try:
            return
        self._next_try = now + self.retry_s
        try:
            self._inner = TcpClient(self.connection, timeout_s=self.connect_s)
        except TransportError:
            return
        self.connections += 1
        self.generation += 1

    def _lost(self) -> None:
        if self._inner is not None:
            with contextlib.suppress(OSError):
                self._inner.close()
        self._inner = None
        self.generation += 1
        self._next_try = self.clock.monotonic_s() + self.retry_s

    def send(self, data: bytes) -> None:
        if self._inner is not None:
            self._inner.send(data)

    def receive(self) -> list[Datagram]:
        self._try()
        if self._inner is None:
            return []
        try:
            got = self._inner.receive()
        except TransportClosed:
            self._lost()
            return []
        if self._inner._closed:  # closed after the last data
            self._lost()
        n = self.connections
        return [Datagram(d.data, d.source, stream=n) for d in got]

    def sockets(self) -> list[socket.socket]:
        return [] if self._inner is None else self._inner.sockets()

    @property
    def pending(self) -> bool:
        if self._inner is None:
            # Down: "ready" when the next try is due, so the poller's caller tries it.
            return not self._closed and self.clock.monotonic_s() >= self._next_try
        return self._inner.pending

    def close(self) -> None:
        self._closed = True
        if self._inner is not None:
            self._inner.close()
            self._inner = None


def open_client(connection: str | Connection, *, reconnect: bool = False) -> Transport:
    """A ground station's link by connection string (``udpout:``, ``udpin:``, ``tcp:``);
    ``reconnect``: a TCP link that waits for its vehicle (``ReconnectingTcpClient``)."""
    conn = parse_connection(connection) if isinstance(connection, str) else connection
    if conn.kind == "tcp":
        return ReconnectingTcpClient(conn) if reconnect else TcpClient(conn)
    return UdpClient(conn)
