"""Byte transports shared by ``sim`` and ``bridge`` (a leaf: it imports neither).

One interface, ``Transport``: ``send(bytes)`` to the peer(s), ``receive()`` everything
that has arrived (never blocks), ``close()``. Implementations:

- ``UdpClient``: a ground station's UDP link, ``udpout`` (send to a vehicle that
  listens) or ``udpin`` (listen for a vehicle that sends; answer the address it sends
  from);
- ``UdpServer``: a vehicle's UDP port, answering every peer it has heard (as ArduPilot
  SITL's UDP ports do) and fixed ``--out`` addresses;
- ``TcpClient`` and ``TcpServer`` (like ArduPilot SITL's SERIAL0 on 5760);
- ``loopback_pair()``: two in-memory ends for one process, no sockets.

``Poller`` waits until any transport has data or an absolute deadline on an injected
clock passes (a lockstep loop's wait may spin first, ``LOCKSTEP_SPIN_S``). Errors
derive from ``TransportError``; ``TransportClosed`` means the other side hung up.
"""

from transport.base import (
    DATAGRAM_BYTES,
    Address,
    AddressError,
    Datagram,
    MonotonicClock,
    Transport,
    TransportClosed,
    TransportError,
    coalesce,
)
from transport.clock import SteppedClock, WallClock
from transport.connection import Connection, parse_address, parse_connection
from transport.loopback import LoopbackEnd, loopback_pair
from transport.poller import LOCKSTEP_SPIN_S, Poller
from transport.sockets import (
    ReconnectingTcpClient,
    TcpClient,
    TcpServer,
    UdpClient,
    UdpServer,
    open_client,
)

__all__ = [
    "DATAGRAM_BYTES",
    "LOCKSTEP_SPIN_S",
    "Address",
    "AddressError",
    "Connection",
    "Datagram",
    "LoopbackEnd",
    "MonotonicClock",
    "Poller",
    "ReconnectingTcpClient",
    "SteppedClock",
    "TcpClient",
    "TcpServer",
    "Transport",
    "TransportClosed",
    "TransportError",
    "UdpClient",
    "UdpServer",
    "WallClock",
    "coalesce",
    "loopback_pair",
    "open_client",
    "parse_address",
    "parse_connection",
]
