"""Waiting for any of several transports, until an absolute deadline; a lockstep
loop's wait may spin before it sleeps."""

from __future__ import annotations

import contextlib
import selectors
import socket

from transport.base import MonotonicClock, Transport

LOCKSTEP_SPIN_S = 1e-3
"""How long a lockstep loop's wait for its peer spins at most (``Poller``'s
``spin_s``): longer than either side of Case 1 takes for a frame on this project's
2-core machine, over a port per vehicle too. Woken by the kernel instead, a process
here runs again about 20 us after its datagram arrives (a bare two-process UDP round
trip of 40-byte datagrams: 54 us sleeping, 15 us spinning), several times a frame."""
SPIN_PROBE_EVERY = 32
"""Waits between two tries of a spin that has stopped paying (see ``Poller``)."""
SPIN_MIN_S = 2e-5
"""A spin halved below this stops (``Poller``)."""


class Poller:
    """``wait(deadline_s)`` returns the transports that may have data, as soon as one
    has, or an empty list once the clock reaches ``deadline_s``. In-memory transports
    with data count at once; with nothing to wait on, the clock sleeps to the deadline
    (a stepped clock just moves there).

    ``spin_s`` > 0: before it sleeps, a wait polls its sockets without a timeout for up
    to that long (on the poller's clock; with a clock that does not move, such as a
    stepped one, for at most one poll a microsecond of it). That is for a lockstep loop
    whose peer answers within a fraction of a millisecond, where the wake-up after a
    sleep is a large part of the round trip. The spin adapts: a wait whose data came
    only after the spin halves the next spin (under ``SPIN_MIN_S``: none); one whose
    data came during it restores the whole spin; with none, every
    ``SPIN_PROBE_EVERY``-th wait tries the whole spin again. A peer slower than the spin
    (a 251-vehicle frame), or a spin that takes the peer's core (more processes than
    cores: campaign workers), so costs a few wasted spins, not a core."""

    def __init__(self, clock: MonotonicClock, spin_s: float = 0.0) -> None:
        self.clock = clock
        self._selector = selectors.DefaultSelector()
        self._transports: list[Transport] = []
        self._registered: dict[int, tuple[Transport, set[socket.socket], int]] = {}
        self.spin_s = max(0.0, spin_s)
        self._spin_s = self.spin_s
        """The next wait's spin (``spin_s`` at most; 0: none)."""
        self._unspun = 0
        """Waits since the spin stopped (probed at ``SPIN_PROBE_EVERY``)."""
        self.spins_caught = 0
        """Waits whose data came during the spin."""
        self.spins_missed = 0
        """Waits that spun in vain and slept."""

    @property
    def transports(self) -> list[Transport]:
        return list(self._transports)

    def watches(self, transport: Transport) -> bool:
        """Whether ``transport`` is among those waited on (added, not removed)."""
        return id(transport) in self._registered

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
        events = []
        if timeout > 0.0 and self.spin_s:
            events = self._spun(deadline_s)
            if not events:  # the spin took its time off the deadline
                timeout = max(0.0, deadline_s - self.clock.monotonic_s())
        if not events:
            events = self._selector.select(timeout=timeout)
        seen: dict[int, Transport] = {}
        for key, _ in events:
            ready_t: Transport = key.data
            seen[id(ready_t)] = ready_t
        return list(seen.values())

    def _spun(self, deadline_s: float) -> list[tuple[selectors.SelectorKey, int]]:
        """The events a spin found (none: sleep on; see the class)."""
        spin_s = self._spin_s
        if spin_s == 0.0:
            self._unspun += 1
            if self._unspun < SPIN_PROBE_EVERY:
                return []
            self._unspun, spin_s = 0, self.spin_s
        select = self._selector.select
        now = self.clock.monotonic_s
        start = now()
        until = min(start + spin_s, deadline_s)
        for _ in range(max(1, round(spin_s * 1e6))):
            events = select(0)
            if events:
                self.spins_caught += 1
                self._spin_s = self.spin_s
                return events
            if now() >= until:
                break
        self.spins_missed += 1
        self._spin_s = 0.5 * spin_s if 0.5 * spin_s >= SPIN_MIN_S else 0.0
        return []

    def close(self) -> None:
        self._selector.close()
