"""The transport-neutral bus interface the companion, the world and the supervisor use.

A :class:`Bus` is one process's connection to the fleet network (a Zenoh session, or a handle on
the in-process :class:`~mass_fleet.comms.memory.InMemoryBus` hub). Roles get endpoints from it::

    with ZenohBus.open(ZenohEndpoint(connect=("tcp/127.0.0.1:7447",))) as bus:
        with bus.agent_endpoint("demo", 3, neighbours={1, 2, 4}, leader_id=1) as ep:
            ep.publish_state(state)
            missing = ep.wait_neighbours_at(tick=k, timeout_s=0.5)
            table = ep.snapshot()

Endpoints share all receive logic (:mod:`mass_fleet.comms.endpoints`), so the contract tests in
``tests/comms`` hold for every bus. Closing a bus releases its network; close its endpoints first
(closing either twice never raises).
"""

from __future__ import annotations

import time
from collections.abc import Iterable

from mass_fleet.comms.endpoints import (
    AgentEndpoint,
    Clock,
    OnUpdate,
    Received,
    SupervisorEndpoint,
    WorldEndpoint,
)
from mass_fleet.comms.plausibility import PlausibilityLimits
from mass_fleet.comms.transport import Transport

__all__ = ["AgentEndpoint", "Bus", "Clock", "OnUpdate", "Received", "SupervisorEndpoint", "WorldEndpoint"]


class Bus(Transport):
    """A transport plus the role factories; subclasses implement only the raw transport."""

    def agent_endpoint(
        self,
        fleet: str,
        agent_id: int,
        neighbours: Iterable[int],
        *,
        leader_id: int | None = None,
        clock: Clock = time.monotonic,
        on_update: OnUpdate | None = None,
        hook_on_states: bool = True,
        truth: bool = True,
        plausibility: PlausibilityLimits | None = None,
        queued_states: bool = False,
    ) -> AgentEndpoint:
        """Endpoint of agent ``agent_id`` receiving only ``neighbours`` (and ``leader_id``)."""
        return AgentEndpoint(
            self, fleet, agent_id, neighbours, leader_id=leader_id, clock=clock, on_update=on_update,
            hook_on_states=hook_on_states, truth=truth, plausibility=plausibility, queued_states=queued_states,
        )

    def world_endpoint(self, fleet: str) -> WorldEndpoint:
        """Endpoint of the world / lockstep conductor."""
        return WorldEndpoint(self, fleet)

    def supervisor_endpoint(
        self, fleet: str, *, clock: Clock = time.monotonic, on_update: OnUpdate | None = None,
        states_of: tuple[int, ...] | None = None,
    ) -> SupervisorEndpoint:
        """Endpoint watching every agent of ``fleet`` (the states of ``states_of`` only, if given)."""
        return SupervisorEndpoint(self, fleet, clock=clock, on_update=on_update, states_of=states_of)
