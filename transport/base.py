"""The transport interface and its errors."""

from __future__ import annotations

import socket
from bisect import bisect_right
from dataclasses import dataclass
from itertools import accumulate
from typing import Protocol

Address = tuple[str, int]


class TransportError(OSError):
    """Something failed in a transport; the message names the link."""


class TransportClosed(TransportError):
    """The other side closed the link (a TCP peer hung up)."""


class AddressError(TransportError, ValueError):
    """A connection string or address that cannot be used; the message says what is
    expected."""


@dataclass(frozen=True, slots=True)
class Datagram:
    """Bytes as they arrived.

    ``stream`` is 0 for a self-contained datagram (UDP, loopback): whole packets, parsed
    alone. A stream transport (TCP) numbers each connection from 1: its bytes continue
    the previous ``Datagram`` of the same stream, and a parser keeps state per stream.
    """

    data: bytes
    source: Address | None = None
    stream: int = 0


DATAGRAM_BYTES = 1400
"""The most a coalesced datagram carries: whole packets only, and under the 1,472 bytes
of UDP payload an Ethernet frame holds, so a datagram is never fragmented on the way."""


def coalesce(packets: list[bytes], limit: int = DATAGRAM_BYTES) -> list[bytes]:
    """``packets`` joined, in order, into as few datagrams as fit in ``limit`` bytes
    each; a packet is never split (one longer than ``limit`` goes alone). MAVLink
    readers (pymavlink, MAVSDK, MAVProxy, this project's) parse every frame in a
    datagram."""
    if len(packets) <= 1:
        return list(packets)
    # Greedy, as packet-by-packet filling would be, but each datagram's end found by a
    # search of the running byte count (a simulator's tick at 251 vehicles: 250 packets,
    # five datagrams): the last packet that still fits, or one alone that does not.
    ends = [0, *accumulate(map(len, packets))]
    out: list[bytes] = []
    start, count = 0, len(packets)
    while start < count:
        stop = max(bisect_right(ends, ends[start] + limit) - 1, start + 1)
        out.append(b"".join(packets[start:stop]))
        start = stop
    return out


class MonotonicClock(Protocol):
    """What a transport's waiting needs of a clock (each package's clock module has one)."""

    def monotonic_s(self) -> float: ...

    def sleep_until(self, deadline_s: float) -> None: ...


class Transport(Protocol):
    @property
    def name(self) -> str:
        """How a user would name the link (a connection string)."""
        ...

    def send(self, data: bytes) -> None:
        """To the peer(s). A full buffer or an absent peer drops it, as a radio would."""
        ...

    def receive(self) -> list[Datagram]:
        """Everything that has arrived; never blocks. ``TransportClosed`` once the peer
        has hung up (after the last data)."""
        ...

    def sockets(self) -> list[socket.socket]:
        """The sockets to wait on (none for an in-memory transport)."""
        ...

    @property
    def pending(self) -> bool:
        """True when ``receive`` has data without waiting on a socket (in-memory)."""
        ...

    def close(self) -> None: ...
