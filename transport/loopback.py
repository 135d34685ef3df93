"""Two in-memory transport ends for one process: what one sends, the other receives."""

from __future__ import annotations

import socket
from collections import deque

from transport.base import Datagram, TransportClosed


class LoopbackEnd:
    def __init__(self, name: str) -> None:
        self._name = name
        self._inbox: deque[bytes] = deque()
        self._peer: LoopbackEnd | None = None
        self._closed = False
        self.bytes_in = 0
        self.bytes_out = 0

    @property
    def name(self) -> str:
        return self._name

    def send(self, data: bytes) -> None:
        peer = self._peer
        if peer is None or peer._closed or self._closed:
            return  # nobody listening: dropped, as on a radio link
        peer._inbox.append(data)
        self.bytes_out += len(data)

    def receive(self) -> list[Datagram]:
        inbox = self._inbox
        if not inbox:
            if self._peer is not None and self._peer._closed:
                raise TransportClosed(f"{self._name}: closed by the other end")
            return []
        out = [Datagram(data) for data in inbox]
        inbox.clear()
        self.bytes_in += sum(len(d.data) for d in out)
        return out

    def sockets(self) -> list[socket.socket]:
        return []

    @property
    def pending(self) -> bool:
        return bool(self._inbox)

    def close(self) -> None:
        self._closed = True
        self._inbox.clear()


def loopback_pair(name: str = "loopback") -> tuple[LoopbackEnd, LoopbackEnd]:
    """(a, b): bytes sent on a arrive at b and the other way round."""
    a, b = LoopbackEnd(f"{name}:a"), LoopbackEnd(f"{name}:b")
    a._peer, b._peer = b, a
    return a, b
