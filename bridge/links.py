"""A MAVLink link over a transport: the ground station's codec (sysid 255) and frame
reader for one transport (UDP, TCP or loopback; see ``transport``)."""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridge.edge import GCS_COMPID, GCS_SYSID
from mavcodec import Frame, FrameReader
from transport import Transport, TransportError, open_client, parse_connection

LinkError = TransportError


class Link:
    def __init__(
        self, transport: Transport | str, sysid: int = GCS_SYSID, compid: int = GCS_COMPID
    ) -> None:
        self.transport = open_client(transport) if isinstance(transport, str) else transport
        self.codec = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.reader = FrameReader()

    @property
    def connection(self) -> str:
        return self.transport.name

    def send(self, msg: Any) -> bytes:
        buf: bytes = msg.pack(self.codec)
        self.codec.seq = (self.codec.seq + 1) % 256
        self.transport.send(buf)
        return buf

    def receive(self) -> list[Any]:
        """Decoded messages that have arrived (``TransportError`` once closed)."""
        out: list[Any] = []
        for dg in self.transport.receive():
            out.extend(self.reader.datagram(dg.data, dg.stream))
        return out

    def receive_frames(self) -> list[Frame]:
        """Checked frames that have arrived, not yet decoded (``TransportError`` once
        closed); ``reader.decode`` gives the pymavlink message of one."""
        out: list[Frame] = []
        for dg in self.transport.receive():
            out.extend(self.reader.frames(dg.data, dg.stream))
        return out

    def close(self) -> None:
        self.transport.close()


__all__ = ["Link", "LinkError", "parse_connection"]
