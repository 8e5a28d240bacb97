"""Free ports on 127.0.0.1 and fleet ids, so that two fleets on one machine never collide.

Ports are found by binding (a random port or base, :mod:`mass_fleet.free_ports`) and the sockets are
*held* in a :class:`PortReservation` until just before the child that needs the port starts. While
one supervisor holds a block, another supervisor's probe of the same ports fails and it moves on,
so concurrent ``mass-fleet up`` runs get disjoint blocks. Blocks are drawn below the Linux ephemeral
range (32768-60999) so that the kernel never hands one of them to a ``:0`` bind in between.
"""

from __future__ import annotations

import itertools
import os
import random
import socket
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from mass_fleet.free_ports import BELOW_EPHEMERAL
from mass_fleet.launch.errors import PortAllocationError

HOST = "127.0.0.1"
BLOCK_RANGE = BELOW_EPHEMERAL
"""Where contiguous UDP blocks are drawn from (below the ephemeral range, as single free ports)."""

_fleet_counter = itertools.count()


def new_fleet_id() -> str:
    """A fleet id unique on this machine while the process lives: ``f<pid>``, then ``f<pid>-<k>``."""
    k = next(_fleet_counter)
    return f"f{os.getpid()}" if k == 0 else f"f{os.getpid()}-{k}"


@dataclass
class PortReservation:
    """Ports bound on 127.0.0.1 and held until :meth:`release` (idempotent)."""

    ports: tuple[int, ...]
    _sockets: list[socket.socket] = field(default_factory=list, repr=False)

    @property
    def base(self) -> int:
        """First port of the block."""
        return self.ports[0]

    def release(self) -> None:
        """Close the held sockets so a child can bind the ports."""
        sockets, self._sockets = self._sockets, []
        for sock in sockets:
            sock.close()

    def __enter__(self) -> PortReservation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def reserve_udp_block(count: int, *, attempts: int = 200, rng: random.Random | None = None) -> PortReservation:
    """Bind ``count`` contiguous UDP ports on 127.0.0.1 and hold them.

    Raises :class:`PortAllocationError` after ``attempts`` random bases were all partly taken.
    """
    if count < 1:
        raise ValueError(f"count must be at least 1 (got {count})")
    rng = rng or random.Random()
    low, high = BLOCK_RANGE
    if count > high - low:
        raise PortAllocationError(f"no block of {count} UDP ports fits in {low}-{high}")
    for _ in range(attempts):
        base = rng.randint(low, high - count)
        held: list[socket.socket] = []
        try:
            for port in range(base, base + count):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                held.append(sock)
                sock.bind((HOST, port))
        except OSError:
            for sock in held:
                sock.close()
            continue
        return PortReservation(tuple(range(base, base + count)), held)
    raise PortAllocationError(f"no block of {count} free UDP ports in {low}-{high} after {attempts} tries")


def reserve_instances(count: int, ports_of: Callable[[int], Sequence[tuple[int, int]]], candidates: range, *,
                      rng: random.Random | None = None) -> tuple[list[int], PortReservation]:
    """``count`` SITL instance numbers whose ports are all free now, with those ports held.

    A SITL derives its ports from its instance number (ArduPilot: TCP 5760 + 10 I, ...; PX4: UDP
    14580 + i, ...); ``ports_of(n)`` lists them as (socket kind, port). Instances are drawn at random
    from ``candidates`` so that two fleets on one machine pick apart, and each is probed by binding.
    """
    rng = rng or random.Random()
    pool = list(candidates)
    rng.shuffle(pool)
    chosen: list[int] = []
    held: list[socket.socket] = []
    taken: set[tuple[int, int]] = set()
    for n in pool:
        if len(chosen) == count:
            break
        wanted = list(ports_of(n))
        if taken & set(wanted):
            continue
        mine: list[socket.socket] = []
        try:
            for kind, port in wanted:
                sock = socket.socket(socket.AF_INET, kind)
                mine.append(sock)
                if kind == socket.SOCK_STREAM:
                    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the SITL binds it
                sock.bind((HOST, port))
        except OSError:
            for sock in mine:
                sock.close()
            continue
        chosen.append(n)
        held += mine
        taken |= set(wanted)
    if len(chosen) < count:
        for sock in held:
            sock.close()
        raise PortAllocationError(f"only {len(chosen)} of {count} SITL instances in {candidates.start}-"
                                  f"{candidates.stop - 1} have all their ports free")
    return chosen, PortReservation(tuple(p for _, p in sorted(taken)), held)
