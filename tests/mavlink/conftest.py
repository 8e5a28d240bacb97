"""Fixtures for the MAVLink client suite: the sim_vehicles stub as a subprocess on free ports."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from helpers import free_udp_port  # noqa: F401
from stub_process import Stub


@pytest.fixture
def start_stub() -> Iterator[Callable[..., Stub]]:
    """Factory: start_stub(api_port, *extra_args) -> Stub; every stub is stopped at teardown."""
    made: list[Stub] = []

    def factory(api_port: int, *extra: str) -> Stub:
        stub = Stub.single(api_port, *extra)
        made.append(stub)
        return stub

    yield factory
    for stub in made:
        stub.stop()
