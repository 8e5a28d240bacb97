"""The comms tests' network harness (in its own module: test folders share one ``conftest`` name)."""

from __future__ import annotations

import itertools

from mass_fleet.comms import AgentEndpoint, Bus, InMemoryBus, SupervisorEndpoint, WorldEndpoint

WAIT_S = 5.0
"""Upper bound for waits that must succeed; they return as soon as the event happens."""

_fleet_ids = itertools.count()


class Net:
    """A test's network: makes buses (one per simulated process) and closes them all at the end."""

    def __init__(self, kind: str, fleet: str, router_endpoint: str | None, *, queued: bool = False) -> None:
        self.kind = kind
        self.queued = queued
        """Agents take their neighbours' states from queues (``queued_states``)."""
        self.fleet = fleet
        self._router_endpoint = router_endpoint
        self._hub = InMemoryBus() if kind == "memory" else None
        self._buses: list[Bus] = []
        self._endpoints: list[AgentEndpoint | WorldEndpoint | SupervisorEndpoint] = []
        self._observer: SupervisorEndpoint | None = None

    def bus(self) -> Bus:
        """A new connection to this network."""
        if self._hub is not None:
            return self._hub
        from mass_fleet.comms.zenoh_bus import ZenohBus
        from mass_fleet.comms.zenoh_config import client_endpoint

        assert self._router_endpoint is not None
        bus = ZenohBus.open(client_endpoint(self._router_endpoint))
        self._buses.append(bus)
        return bus

    def agent(self, agent_id: int, neighbours: set[int], **kwargs: object) -> AgentEndpoint:
        """Agent ``agent_id`` on its own connection."""
        kwargs.setdefault("queued_states", self.queued)
        endpoint = self.bus().agent_endpoint(self.fleet, agent_id, neighbours, **kwargs)  # type: ignore[arg-type]
        self._endpoints.append(endpoint)
        return endpoint

    def agents(self, graph: dict[int, set[int]]) -> dict[int, AgentEndpoint]:
        """One agent per node of ``graph``, returned once each sees all its neighbours alive."""
        endpoints = {i: self.agent(i, nbrs) for i, nbrs in graph.items()}
        for i, endpoint in endpoints.items():
            expected = graph[i] & endpoints.keys()
            ok = endpoint.wait(lambda _s, e=endpoint, x=expected: x <= e.alive_neighbours(), WAIT_S)
            assert ok, f"agent {i} did not see neighbours {expected} alive"
        self.settle(set(endpoints))
        return endpoints

    def settle(self, agent_ids: set[int], watcher: SupervisorEndpoint | None = None) -> None:
        """Wait until an observer (``watcher``, if the test has one) sees every agent's token.

        A token is declared after the endpoint's subscriptions, and the router forwards it only
        after processing those, so once it is seen, puts from any connection reach the agents.
        A watcher of the test's own must be the observer: the router handles each connection's
        declarations on its own, so another observer's token proves nothing of the watcher's
        subscriptions (a state put before the router had them was lost, once, on a loaded machine).
        """
        if watcher is None and self._observer is None:
            self._observer = self.supervisor()
        observer = watcher or self._observer
        assert observer is not None
        ok = observer.wait(lambda o: agent_ids <= o.alive_agents(), WAIT_S)
        assert ok, f"agents {agent_ids - observer.alive_agents()} never became alive"

    def world(self) -> WorldEndpoint:
        """The world / conductor on its own connection."""
        endpoint = self.bus().world_endpoint(self.fleet)
        self._endpoints.append(endpoint)
        return endpoint

    def supervisor(self, **kwargs: object) -> SupervisorEndpoint:
        """A supervisor on its own connection."""
        endpoint = self.bus().supervisor_endpoint(self.fleet, **kwargs)  # type: ignore[arg-type]
        self._endpoints.append(endpoint)
        return endpoint

    def close(self) -> None:
        for endpoint in reversed(self._endpoints):
            endpoint.close()
        for bus in reversed(self._buses):
            bus.close()
        if self._hub is not None:
            self._hub.close()
