"""A MAVLink link over a transport: the ground station's codec (sysid 255) and frame
reader for one transport (UDP, TCP or loopback; see ``transport``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridge.edge import GCS_COMPID, GCS_SYSID
from mavcodec import Frame, FrameReader, plain
from mavcodec.signing import Signer, SigningKey, Verifier
from transport import Transport, TransportError, WallClock, open_client, parse_connection

LinkError = TransportError


class Link:
    def __init__(
        self,
        transport: Transport | str,
        sysid: int = GCS_SYSID,
        compid: int = GCS_COMPID,
        signing: SigningKey | None = None,
        unix_s: Callable[[], float] | None = None,
    ) -> None:
        """``signing``: sign what is sent and take only frames signed with the key
        (``unix_s``, the clock the signing timestamps come from: the wall clock's)."""
        self.transport = open_client(transport) if isinstance(transport, str) else transport
        self.codec = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.reader = FrameReader()
        clock = unix_s or WallClock().unix_s
        self.signer = Signer(signing, clock) if signing is not None else None
        self.verifier = Verifier(signing, clock) if signing is not None else None

    @property
    def connection(self) -> str:
        return self.transport.name

    def send(self, msg: Any) -> bytes:
        codec = self.codec
        buf = plain.pack(msg, codec.seq, codec.srcSystem, codec.srcComponent)
        if buf is None:
            buf = msg.pack(codec)
        codec.seq = (codec.seq + 1) % 256
        if self.signer is not None:
            buf = self.signer.sign(buf)
        self.transport.send(buf)
        return buf

    def receive(self) -> list[Any]:
        """Decoded messages that have arrived (``TransportError`` once closed)."""
        out: list[Any] = []
        for frame in self.receive_frames():
            msg = self.reader.decode(frame)
            if msg is not None:
                out.append(msg)
        return out

    def receive_frames(self) -> list[Frame]:
        """Checked frames that have arrived, not yet decoded (``TransportError`` once
        closed); ``reader.decode`` gives the pymavlink message of one."""
        out: list[Frame] = []
        verifier = self.verifier
        for dg in self.transport.receive():
            frames = self.reader.frames(dg.data, dg.stream)
            if verifier is not None:
                frames = [f for f in frames if verifier.check(f)]
            out.extend(frames)
        return out

    def close(self) -> None:
        self.transport.close()


__all__ = ["Link", "LinkError", "parse_connection"]
