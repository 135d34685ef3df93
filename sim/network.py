"""The simulator's ports: which transport serves which vehicles (the socket edge).

A port is a transport (``transport.UdpServer``, ``TcpServer`` or a loopback end) with
the vehicles it serves and a MAVLink frame reader of its own. ``open_ports`` builds the
UDP or TCP servers a configuration asks for; tests and in-process runs pass loopback
ends instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, cast

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from mavcodec import FrameReader, Rows
from mavcodec.signing import Signer, Verifier
from transport import Address, TcpServer, Transport, UdpServer, parse_address

_TIMESYNC_ID = mavlink.MAVLINK_MSG_ID_TIMESYNC
_TIMESYNC = mavlink.MAVLink_timesync_message.unpacker


@dataclass(slots=True)
class Timesync:
    """A TIMESYNC as the simulator reads it (a lockstep station answers every frame with
    one), unpacked with one ``struct`` call rather than made a pymavlink message: its
    fields, and its sender as the message's accessors give it."""

    tc1: int
    ts1: int
    src_system: int
    src_component: int

    def get_type(self) -> str:
        return "TIMESYNC"

    def get_srcSystem(self) -> int:
        return self.src_system

    def get_srcComponent(self) -> int:
        return self.src_component


@dataclass
class Received:
    msg: Any
    raw: bytes
    peer: Address | None
    datagram: int = 0
    """Which datagram of the read it came in (its answers leave together)."""


@dataclass
class ReceivedRows:
    """A datagram's run of frames of one message as rows (``mavcodec.Rows``): a
    station's commands to a fleet on one port, read without a message made for each."""

    rows: Rows
    peer: Address | None
    datagram: int = 0


@dataclass
class Port:
    transport: Transport
    vehicles: list[int]
    """Indices (into the fleet) of the vehicles this port serves."""
    reader: FrameReader = field(default_factory=FrameReader)
    signer: Signer | None = None
    """With a signing key: what the port sends is signed ..."""
    verifier: Verifier | None = None
    """... and only frames signed with it are taken (no unsigned, no replays)."""

    @property
    def port(self) -> int:
        return int(getattr(self.transport, "port", 0))

    @property
    def host(self) -> str:
        bind = getattr(self.transport, "bind", ("127.0.0.1", 0))
        return str(bind[0])

    @property
    def has_listener(self) -> bool:
        """Whether what this port sends reaches anyone yet."""
        if isinstance(self.transport, UdpServer):
            return bool(self.transport.peers)
        if isinstance(self.transport, TcpServer):
            return self.transport.clients > 0
        return True

    def receive(self) -> list[Received]:
        """The messages that have arrived, each with its frame's bytes."""
        return cast(list[Received], self.receive_items(None))  # no rows asked for

    def receive_items(self, rows_of: int | None) -> list[Received | ReceivedRows]:
        """``receive``, but each long datagram's run of ``ROWS_MIN`` or more frames of
        message ``rows_of`` as one ``ReceivedRows`` (``FrameReader.items``), and each
        shorter run of them too (one frame: one row), without a message made or a
        frame's raw bytes (the telemetry log wants them: read with ``receive`` then);
        a signed port checks every frame, so it reads frames."""
        reader, verifier = self.reader, self.verifier
        if verifier is not None:
            rows_of = None
        out: list[Received | ReceivedRows] = []
        for k, dg in enumerate(self.transport.receive()):
            items = (
                reader.frames(dg.data, dg.stream)
                if rows_of is None
                else reader.items(dg.data, dg.stream, rows_of)
            )
            run: Rows | None = None  # a short run of ``rows_of`` going on
            for item in items:
                if type(item) is Rows:
                    out.append(ReceivedRows(item, dg.source, k))
                    run = None
                    continue
                assert not isinstance(item, Rows)
                if item.msg_id == rows_of:
                    # A short run (a frame's few commands): rows too, not messages, the
                    # frames of one run in one ``Rows`` as a long run's are.
                    if run is None:
                        run = Rows(item.msg_id, [], b"", [], [])
                        out.append(ReceivedRows(run, dg.source, k))
                    run.sysids.append(item.sysid)
                    run.payloads += item.payload
                    run.compids.append(item.compid)
                    run.seqs.append(item.seq)
                    continue
                run = None
                if verifier is not None and not verifier.check(item):
                    continue
                if item.msg_id == _TIMESYNC_ID:
                    fields = _TIMESYNC.unpack(item.payload)  # tc1, ts1 (then any extensions)
                    m: Any = Timesync(fields[0], fields[1], item.sysid, item.compid)
                else:
                    m = reader.decode(item)
                if m is not None:
                    out.append(Received(m, item.raw, dg.source, k))
        return out

    def send(self, packet: bytes) -> None:
        self.transport.send(packet if self.signer is None else self.signer.sign(packet))


def open_ports(
    count: int,
    host: str,
    base_port: int,
    port_step: int = 10,
    single_port: bool = False,
    tcp: bool = False,
    outs: list[Address] | None = None,
) -> list[Port]:
    """UDP (or TCP) servers: vehicle k on ``base_port + port_step * k`` (0: any free
    port), or every vehicle on ``base_port`` with ``single_port``."""
    ports: list[Port] = []

    def server(port: int, vehicles: list[int]) -> Transport:
        try:
            if tcp:
                return TcpServer((host, port))
            return UdpServer((host, port), list(outs or []))
        except OSError as exc:
            for p in ports:
                p.transport.close()
            raise OSError(f"{exc} (vehicle(s) {vehicles})") from exc

    if single_port:
        return [Port(server(base_port, list(range(count))), list(range(count)))]
    for i in range(count):
        port = 0 if base_port == 0 else base_port + port_step * i
        ports.append(Port(server(port, [i]), [i]))
    return ports


__all__ = ["Port", "Received", "open_ports", "parse_address"]
