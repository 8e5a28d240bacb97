"""Port blocks and fleet ids of two supervisors on one machine do not collide."""

from __future__ import annotations

import random
import socket

import pytest

from mass_fleet.launch.errors import PortAllocationError
from mass_fleet.launch.ports import BLOCK_RANGE, free_port, new_fleet_id, reserve_udp_block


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


def test_that_free_tcp_ports_are_bindable() -> None:
    port = free_port()
    assert 1024 < port <= 65535
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", port))


def test_that_an_impossible_block_raises_our_error() -> None:
    with pytest.raises(PortAllocationError, match="no block of"):
        reserve_udp_block(BLOCK_RANGE[1] - BLOCK_RANGE[0] + 10, attempts=1)
