"""Port blocks and fleet ids of two supervisors on one machine do not collide."""

from __future__ import annotations

import random
import socket
from pathlib import Path

import pytest

from mass_fleet.free_ports import BELOW_EPHEMERAL, free_port
from mass_fleet.launch.errors import PortAllocationError
from mass_fleet.launch.ports import BLOCK_RANGE, new_fleet_id, reserve_udp_block


def test_that_a_reserved_block_is_contiguous_held_and_free_after_release() -> None:
    block = reserve_udp_block(4)
    try:
        assert block.ports == tuple(range(block.base, block.base + 4))
        assert BLOCK_RANGE[0] <= block.base and block.ports[-1] <= BLOCK_RANGE[1]
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        with pytest.raises(OSError):
            probe.bind(("127.0.0.1", block.ports[2]))  # held: nobody else can take it
        probe.close()
    finally:
        block.release()
    block.release()  # twice is fine
    for port in block.ports:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind(("127.0.0.1", port))


def test_that_two_supervisors_get_disjoint_blocks_even_from_the_same_random_draws() -> None:
    # Given two allocators drawing the same bases (worst case), while the first holds its block
    first = reserve_udp_block(7, rng=random.Random(42))
    try:
        second = reserve_udp_block(7, rng=random.Random(42))
        try:
            # Then the second skips the taken ports
            assert set(first.ports).isdisjoint(second.ports)
            assert len(second.ports) == 7
        finally:
            second.release()
    finally:
        first.release()


def test_that_fleet_ids_are_unique_and_valid_zenoh_key_chunks() -> None:
    from mass_fleet.comms.keys import validate_fleet

    ids = [new_fleet_id() for _ in range(3)]
    assert len(set(ids)) == 3
    for fleet in ids:
        assert validate_fleet(fleet) == fleet
        assert fleet.startswith("f")


@pytest.mark.parametrize("kind", [socket.SOCK_STREAM, socket.SOCK_DGRAM])
def test_that_free_ports_are_bindable_and_below_the_ephemeral_range(kind: int) -> None:
    # given the kernel's ephemeral range, where :0 binds and outgoing connections take their ports
    low, _high = (int(n) for n in Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split())
    for _ in range(20):
        # when a free port is drawn / then it is below that range, and the caller can bind it
        port = free_port(kind)
        assert BELOW_EPHEMERAL[0] <= port <= BELOW_EPHEMERAL[1] < low
        with socket.socket(socket.AF_INET, kind) as sock:
            sock.bind(("127.0.0.1", port))


class _Draws(random.Random):
    """A generator that draws the given ports, in order."""

    def __init__(self, ports: list[int]) -> None:
        super().__init__(0)
        self._ports = iter(ports)

    def randint(self, a: int, b: int) -> int:
        return next(self._ports)


def test_that_a_taken_port_is_passed_over_and_too_many_give_a_clear_error() -> None:
    # given a block of four UDP ports held, and a port free beside it
    held = reserve_udp_block(4)
    try:
        free = free_port(socket.SOCK_DGRAM)
        # when the draws hit the held ports first / then the free one is returned
        assert free_port(socket.SOCK_DGRAM, rng=_Draws([*held.ports, free])) == free
        # and when every try hits a held port / then the error names the host and the range
        with pytest.raises(OSError, match=r"no free port on 127.0.0.1 in 20000-32000 after 4 tries"):
            free_port(socket.SOCK_DGRAM, attempts=4, rng=_Draws(list(held.ports)))
    finally:
        held.release()


def test_that_an_impossible_block_raises_our_error() -> None:
    with pytest.raises(PortAllocationError, match="no block of"):
        reserve_udp_block(BLOCK_RANGE[1] - BLOCK_RANGE[0] + 10, attempts=1)
