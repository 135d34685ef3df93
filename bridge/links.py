"""A MAVLink link over a transport: the ground station's codec (sysid 255) and frame
reader for one transport (UDP, TCP or loopback; see ``transport``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from bridge.edge import GCS_COMPID, GCS_SYSID
from mavcodec import Frame, FrameReader, Rows, plain
from mavcodec.signing import Signer, SigningKey, Verifier
from transport import (
    DATAGRAM_BYTES,
    Transport,
    TransportError,
    WallClock,
    open_client,
    parse_connection,
)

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
        self._held: list[bytes] | None = None
        self._held_bytes = 0
        self._held_msgs: dict[int, Any] = {}
        """The message objects in the held run by id (a copy of one starts the next
        run), kept alive while held so that no new message can take a freed one's id."""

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
        held = self._held
        if held is None:
            self.transport.send(buf)
        else:
            copy = id(msg) in self._held_msgs
            if held and (copy or self._held_bytes + len(buf) > DATAGRAM_BYTES):
                # A full datagram leaves at once: the vehicles start on their commands
                # while the station works on (a fleet on one link). So does one that
                # holds the message this is a copy of (the Commander's copies on a
                # lossy link): a copy is only worth sending in another datagram.
                self.transport.send(b"".join(held))
                held.clear()
                self._held_msgs.clear()
                self._held_bytes = 0
            held.append(buf)
            self._held_msgs[id(msg)] = msg
            self._held_bytes += len(buf)
        return buf

    def hold(self) -> None:
        """Keep what is sent from now on until ``release``, but for each full datagram
        (``transport.DATAGRAM_BYTES``), which leaves as it fills."""
        if self._held is None:
            self._held, self._held_bytes = [], 0
            self._held_msgs.clear()

    def release(self) -> None:
        """Send what is kept since ``hold``, in order, in one datagram: a guidance
        step's commands to the vehicles on a link, and the lockstep answer after them,
        leave together, not one datagram a command."""
        held, self._held = self._held, None
        self._held_msgs.clear()
        if held:
            self.transport.send(b"".join(held))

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

    def receive_items(self, rows_of: int | tuple[int, ...]) -> list[Frame | Rows]:
        """``receive_frames``, with each datagram's runs of message ``rows_of`` as
        ``Rows`` (``FrameReader.items``); a signed link checks every frame, so it
        gives frames only."""
        if self.verifier is not None:
            return list(self.receive_frames())
        out: list[Frame | Rows] = []
        items = self.reader.items
        for dg in self.transport.receive():
            out.extend(items(dg.data, dg.stream, rows_of))
        return out

    def close(self) -> None:
        self.transport.close()


__all__ = ["Link", "LinkError", "parse_connection"]
