"""Waiting for any of several transports, until an absolute deadline."""

from __future__ import annotations

import contextlib
import selectors
import socket

from transport.base import MonotonicClock, Transport


class Poller:
    """``wait(deadline_s)`` returns the transports that may have data, as soon as one
    has, or an empty list once the clock reaches ``deadline_s``. In-memory transports
    with data count at once; with nothing to wait on, the clock sleeps to the deadline
    (a stepped clock just moves there)."""

    def __init__(self, clock: MonotonicClock) -> None:
        self.clock = clock
        self._selector = selectors.DefaultSelector()
        self._transports: list[Transport] = []
        self._registered: dict[int, tuple[Transport, set[socket.socket], int]] = {}

    @property
    def transports(self) -> list[Transport]:
        return list(self._transports)

    def add(self, transport: Transport) -> None:
        self._transports.append(transport)
        self._registered[id(transport)] = (transport, set(), -1)
        self._sync(transport)

    def remove(self, transport: Transport) -> None:
        if transport not in self._transports:
            return
        self._transports.remove(transport)
        _, socks, _ = self._registered.pop(id(transport))
        for sock in socks:
            self._unregister(sock)

    def _unregister(self, sock: socket.socket) -> None:
        with contextlib.suppress(KeyError, ValueError, OSError):
            self._selector.unregister(sock)

    def _sync(self, transport: Transport) -> None:
        _, had, gen = self._registered[id(transport)]
        now_gen = getattr(transport, "generation", 0)
        if had and gen == now_gen:
            return
        now = set(transport.sockets())
        for sock in had - now:
            self._unregister(sock)
        for sock in now - had:
            self._selector.register(sock, selectors.EVENT_READ, transport)
        self._registered[id(transport)] = (transport, now, now_gen)

    def wait(self, deadline_s: float) -> list[Transport]:
        ready = [t for t in self._transports if t.pending]
        if ready:
            return ready
        for t in self._transports:
            if getattr(t, "generation", None) is not None:
                self._sync(t)
        if not self._selector.get_map():
            self.clock.sleep_until(deadline_s)
            return []
        timeout = max(0.0, deadline_s - self.clock.monotonic_s())
        seen: dict[int, Transport] = {}
        for key, _ in self._selector.select(timeout=timeout):
            ready_t: Transport = key.data
            seen[id(ready_t)] = ready_t
        return list(seen.values())

    def close(self) -> None:
        self._selector.close()
