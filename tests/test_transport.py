"""The transports: one test body over loopback, UDP and TCP (one parametrized fixture),
and the MAVLink frame reader against stray bytes."""

from __future__ import annotations

import socket
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import ardupilotmega as M

from mavcodec import FrameReader
from transport import (
    Datagram,
    Poller,
    ReconnectingTcpClient,
    SteppedClock,
    TcpServer,
    Transport,
    TransportClosed,
    UdpServer,
    WallClock,
    loopback_pair,
    open_client,
    parse_connection,
)


def _udp_pair() -> tuple[UdpServer, Transport]:
    """A vehicle's UDP port and a station's client of it, connected."""
    server = UdpServer(("127.0.0.1", 0))
    client = open_client(f"udpout:127.0.0.1:{server.port}")
    client.send(b"hello")  # the server answers whoever it has heard
    _receive_until(server, 1)
    return server, client


@pytest.fixture(params=["loopback", "udp", "tcp"])
def pair(request: pytest.FixtureRequest) -> Iterator[tuple[Transport, Transport]]:
    """(vehicle side, ground-station side), connected."""
    if request.param == "loopback":
        a, b = loopback_pair()
        yield a, b
    elif request.param == "udp":
        server, client = _udp_pair()
        yield server, client
        client.close()
        server.close()
    else:
        tcp = TcpServer(("127.0.0.1", 0))
        client = open_client(f"tcp:127.0.0.1:{tcp.port}")
        deadline = WallClock().monotonic_s() + 5
        while tcp.clients == 0 and WallClock().monotonic_s() < deadline:
            tcp.receive()
        yield tcp, client
        client.close()
        tcp.close()


def _receive_until(t: Transport, count: int, timeout_s: float = 5.0) -> list[bytes]:
    clock = WallClock()
    poller = Poller(clock)
    poller.add(t)
    got: list[bytes] = []
    deadline = clock.monotonic_s() + timeout_s
    while len(got) < count and clock.monotonic_s() < deadline:
        if poller.wait(min(deadline, clock.monotonic_s() + 0.05)) or t.pending:
            got.extend(d.data for d in t.receive())
    poller.close()
    return got


def _frames(sysid: int, n: int) -> list[bytes]:
    codec = M.MAVLink(None, sysid, 1)
    return [M.MAVLink_heartbeat_message(1, 3, 0, 15, 4, 3).pack(codec) for _ in range(n)]


def test_bytes_cross_both_ways_and_decode(pair: tuple[Transport, Transport]) -> None:
    vehicle, gcs = pair
    for f in _frames(7, 3):
        vehicle.send(f)
    reader = FrameReader()
    msgs = []
    clock = WallClock()
    deadline = clock.monotonic_s() + 5
    while len(msgs) < 3 and clock.monotonic_s() < deadline:
        for dg in gcs.receive():
            msgs.extend(reader.datagram(dg.data, dg.stream))
    assert [m.get_srcSystem() for m in msgs] == [7, 7, 7]
    gcs.send(b"\xfd" + b"x" * 10)
    assert b"".join(_receive_until(vehicle, 1)).startswith(b"\xfd")


def test_a_stray_datagram_never_swallows_the_next_frame() -> None:
    reader = FrameReader()
    good = _frames(3, 1)[0]
    assert reader.datagram(b"\xfd\x09\x00") == []  # 3 bytes from someone else
    assert [m.get_type() for m in reader.datagram(good)] == ["HEARTBEAT"]
    # A corrupt length inside one datagram does not hide the frames after it.
    msgs = reader.datagram(b"\xfd\xff\x00\x00" + good)
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert reader.bad_frames >= 2
    # A stream keeps a partial frame for the next bytes.
    assert reader.datagram(good[:5], stream=1) == []
    assert [m.get_type() for m in reader.datagram(good[5:], stream=1)] == ["HEARTBEAT"]


def test_loopback_close_is_reported_and_poller_waits_on_a_stepped_clock() -> None:
    a, b = loopback_pair()
    clock = SteppedClock()
    poller = Poller(clock)
    poller.add(b)
    assert poller.wait(2.5) == [] and clock.monotonic_s() == 2.5  # no wall-clock sleep
    a.send(b"x")
    assert poller.wait(10.0) == [b] and clock.monotonic_s() == 2.5
    assert [d.data for d in b.receive()] == [b"x"]
    a.close()
    with pytest.raises(TransportClosed):
        b.receive()


WAIT_S = 0.02
"""A spin test's wait deadline: twenty of its spins."""


def test_a_spinning_wait_catches_what_is_there_and_gives_up_a_spin_that_does_not_pay() -> None:
    """``Poller(spin_s=...)``: data already queued is caught by the spin (no sleep); a
    wait whose data does not come during the spin halves the next one, down to none,
    and then only every ``SPIN_PROBE_EVERY``-th wait spins (a probe). Each wait's
    deadline is ``WAIT_S``, far past the 1 ms spin: a wait whose deadline had already
    passed when it began (the process held up that long on a busy host) would not
    spin at all, and the count of missed spins would be off."""
    from transport.poller import LOCKSTEP_SPIN_S, SPIN_MIN_S, SPIN_PROBE_EVERY

    server, client = _udp_pair()
    clock = WallClock()
    poller = Poller(clock, spin_s=LOCKSTEP_SPIN_S)
    poller.add(client)
    server.send(b"x")  # on loopback, queued at the client before sendto returns
    assert poller.wait(clock.monotonic_s() + 1.0) == [client]
    assert (poller.spins_caught, poller.spins_missed) == (1, 0)
    client.receive()
    halvings = 0
    spin_s = LOCKSTEP_SPIN_S
    while spin_s >= SPIN_MIN_S:
        halvings += 1
        spin_s *= 0.5
    for _ in range(halvings):  # nothing comes: each wait spins half as long as before
        assert poller.wait(clock.monotonic_s() + WAIT_S) == []
    assert poller.spins_missed == halvings
    for _ in range(SPIN_PROBE_EVERY - 1):  # no spin now
        assert poller.wait(clock.monotonic_s() + WAIT_S) == []
    assert poller.spins_missed == halvings
    assert poller.wait(clock.monotonic_s() + WAIT_S) == []  # the probe
    assert poller.spins_missed == halvings + 1
    server.send(b"y")
    for _ in range(SPIN_PROBE_EVERY):  # the next probe catches it: the whole spin back
        if poller.wait(clock.monotonic_s() + WAIT_S):
            break
    assert poller.spins_caught == 2
    client.receive()
    assert poller.wait(clock.monotonic_s() + WAIT_S) == []
    assert poller.spins_missed == halvings + 2  # it spun again
    poller.close()
    client.close()
    server.close()


def test_a_spinning_wait_on_a_stepped_clock_ends() -> None:
    """A clock that does not move cannot end a spin by time: a poll a microsecond of the
    spin bounds it, and the wait then sleeps to its deadline as without a spin."""
    server, client = _udp_pair()
    poller = Poller(SteppedClock(), spin_s=1e-3)
    poller.add(client)
    assert poller.wait(0.01) == []
    assert poller.spins_missed == 1
    assert poller.watches(client)
    poller.remove(client)  # what the station does with a TCP link that hung up
    assert not poller.watches(client)
    poller.close()
    client.close()
    server.close()


@pytest.mark.parametrize(
    "text", ["udpout:h", "tcp:127.0.0.1:99999", "tcp:127.0.0.1:0", "serial:/dev/x:1", "udp::5"]
)
def test_bad_connection_strings_say_what_is_expected(text: str) -> None:
    with pytest.raises(ValueError, match=r"expected|port must be"):
        parse_connection(text)


def test_a_udp_link_takes_datagrams_from_its_peer_only() -> None:
    """A forged datagram from another local process never reaches the station."""
    import socket

    from transport import UdpClient, UdpServer
    from transport.connection import parse_connection

    server = UdpServer(("127.0.0.1", 0))
    port = server.sockets()[0].getsockname()[1]
    client = UdpClient(parse_connection(f"udpout:127.0.0.1:{port}"))
    client.send(b"hello")
    clock = WallClock()
    deadline = clock.monotonic_s() + 5
    while not server.receive() and clock.monotonic_s() < deadline:
        pass
    forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    forger.sendto(b"forged", client.sockets()[0].getsockname())
    server.send(b"genuine")
    got: list[bytes] = []
    deadline = clock.monotonic_s() + 5
    while b"genuine" not in got and clock.monotonic_s() < deadline:
        got += [d.data for d in client.receive()]
    assert got == [b"genuine"]
    deadline = clock.monotonic_s() + 1
    while client.foreign_datagrams == 0 and clock.monotonic_s() < deadline:
        client.receive()
    assert client.foreign_datagrams == 1
    for t in (client, server):
        t.close()
    forger.close()


def test_a_flood_is_read_a_bounded_batch_at_a_time() -> None:
    """A reader is never held in one call by a sender that does not stop: at most
    READ_LIMIT datagrams a read, the rest pending for the next."""
    import socket

    from transport import UdpServer
    from transport.sockets import READ_LIMIT

    server = UdpServer(("127.0.0.1", 0))
    addr = server.sockets()[0].getsockname()
    flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = READ_LIMIT + 500
    for _ in range(sent):
        flood.sendto(b"x" * 8, addr)
    first = server.receive()
    assert len(first) == READ_LIMIT and server.pending
    rest: list[object] = []
    clock = WallClock()
    deadline = clock.monotonic_s() + 5
    while len(rest) < sent - READ_LIMIT and clock.monotonic_s() < deadline:
        rest += server.receive()
    assert len(rest) == sent - READ_LIMIT and not server.pending
    server.close()
    flood.close()


def test_a_reconnecting_tcp_client_waits_for_its_vehicle_and_comes_back() -> None:
    """Nothing listening: no error, nothing received, sends dropped; the vehicle comes up
    and is heard (a new stream); it goes away and comes back on the same port."""
    with socket.socket() as probe:  # a free port, nothing on it
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    clock = SteppedClock()
    client = ReconnectingTcpClient(parse_connection(f"tcp:127.0.0.1:{port}"), clock, retry_s=2.0)
    assert not client.connected and client.receive() == [] and not client.pending
    client.send(b"dropped")
    for _ in range(2):
        vehicle = TcpServer(("127.0.0.1", port))
        clock.sleep_until(clock.monotonic_s() + 2.0)
        assert client.pending  # a try is due: the poller hands it over
        assert client.receive() == []  # connects
        assert client.connected
        got: list[Datagram] = []
        deadline = WallClock().monotonic_s() + 5
        while not got and WallClock().monotonic_s() < deadline:
            vehicle.receive()  # accept
            vehicle.send(b"\xfd" + bytes(20))
            got = client.receive()
        assert got and got[0].stream == client.connections
        vehicle.close()
        deadline = WallClock().monotonic_s() + 5
        while client.connected and WallClock().monotonic_s() < deadline:
            client.receive()
        assert not client.connected  # lost, tried again after retry_s
    assert client.connections == 2
    client.close()
