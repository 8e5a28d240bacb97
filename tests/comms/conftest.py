"""Fixtures for the bus contract suite: one ``net`` per transport, each yielding connected buses.

``net.bus()`` is one process's connection: the shared hub for ``memory``, a new client session
to a module-wide router on a free 127.0.0.1 port for ``zenoh`` (multicast scouting off). Every
test gets its own fleet id, so tests sharing the router never see each other's data.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest


from comms_net import Net, _fleet_ids  # noqa: E402,F401
from helpers import zenoh_router  # noqa: E402


@pytest.fixture(scope="module")
def router_endpoint() -> Iterator[str]:
    """A zenoh router listening on a free 127.0.0.1 port, shared by the module's tests."""
    with zenoh_router() as endpoint:
        yield endpoint


@pytest.fixture
def fleet() -> str:
    """A fleet id unique within the test run."""
    return f"t{next(_fleet_ids)}"


@pytest.fixture(params=["memory", pytest.param("zenoh", marks=pytest.mark.zenoh),
                        "memory-queued", pytest.param("zenoh-queued", marks=pytest.mark.zenoh)])
def net(request: pytest.FixtureRequest, fleet: str) -> Iterator[Net]:
    """Connected buses of one transport; the contract suite runs once per transport, and again with
    the agents' states queued for the reader (``queued_states``, what a companion flies with)."""
    kind, _, queued = request.param.partition("-")
    endpoint = request.getfixturevalue("router_endpoint") if kind == "zenoh" else None
    network = Net(kind, fleet, endpoint, queued=bool(queued))
    try:
        yield network
    finally:
        network.close()
