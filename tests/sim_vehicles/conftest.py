"""Fixtures for the sim_vehicles suite: an in-process fleet on an external clock."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator

import pytest

sys.path.insert(0, os.path.dirname(__file__))
from sv_helpers import Harness  # noqa: E402


@pytest.fixture
def sim() -> Iterator[Harness]:
    """One PX4-profile vehicle, external clock, client on its API link."""
    h = Harness(1)
    yield h
    h.close()


@pytest.fixture
def make_sim() -> Iterator:
    """Factory for other counts/configs; every harness is closed at teardown."""
    made: list[Harness] = []

    def factory(count: int = 1, **cfg: object) -> Harness:
        h = Harness(count, **cfg)
        made.append(h)
        return h

    yield factory
    for h in made:
        h.close()
