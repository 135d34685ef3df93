"""Connection strings as mavutil spells them, parsed without opening anything."""

from __future__ import annotations

from dataclasses import dataclass

from transport.base import Address, AddressError

KINDS = ("udpout", "udpin", "tcp")


@dataclass(frozen=True)
class Connection:
    kind: str
    """'udpout', 'udpin' or 'tcp'."""
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def _port(text: str, where: str) -> int:
    if not text.isdigit() or not 0 < int(text) < 65536:
        raise AddressError(f"{where}: port must be an integer in 1..65535, got {text!r}")
    return int(text)


def parse_connection(text: str) -> Connection:
    """``udpout:HOST:PORT``, ``udpin:HOST:PORT`` (``udp:`` is udpin, as in mavutil) or
    ``tcp:HOST:PORT``."""
    kind, sep, rest = text.partition(":")
    host, sep2, port = rest.rpartition(":")
    kind = "udpin" if kind == "udp" else kind
    if kind not in KINDS or not sep or not sep2 or not host:
        raise AddressError(
            f"expected a connection string udpout:HOST:PORT, udpin:HOST:PORT or "
            f"tcp:HOST:PORT, got {text!r}"
        )
    return Connection(kind, host, _port(port, text))


def parse_address(text: str) -> Address:
    """``HOST:PORT`` (optionally prefixed ``udp:``, ``udpout:`` or ``udpin:``)."""
    body = text
    for prefix in ("udpout:", "udp:", "udpin:"):
        if body.startswith(prefix):
            body = body[len(prefix) :]
    host, sep, port = body.rpartition(":")
    if not sep or not host:
        raise AddressError(f"expected HOST:PORT (for example 127.0.0.1:14550), got {text!r}")
    return host, _port(port, text)
