"""`mass-fleet router --secrets DIR`: only the fleet's users get a session."""

from __future__ import annotations

import pytest

from mass_fleet.comms.errors import BusConnectError
from mass_fleet.comms.zenoh_bus import ZenohBus
from mass_fleet.comms.zenoh_config import client_endpoint, free_tcp_endpoint
from mass_fleet.security import FleetSecrets
from security_helpers import WAIT_S, RouterProcess

pytestmark = [pytest.mark.slow, pytest.mark.zenoh]


def test_that_the_router_command_admits_only_the_fleet_s_users(fleet_secrets: FleetSecrets) -> None:
    # given `mass-fleet router --listen EP --secrets DIR`, once it says it is listening
    router = RouterProcess(free_tcp_endpoint(), str(fleet_secrets.directory))
    try:
        assert any(line.startswith("router listening on") and "access control" in line for line in router.lines)
        # when an anonymous client and then agent 2 connect
        with pytest.raises(BusConnectError):
            ZenohBus.open(client_endpoint(router.endpoint))
        with ZenohBus.open(client_endpoint(router.endpoint, fleet_secrets.agent_credentials(2))) as bus:
            # then only agent 2 gets a session, and it works (its own token comes back to it)
            watcher = bus.supervisor_endpoint("f")
            agent = bus.agent_endpoint("f", 2, set())
            assert watcher.wait(lambda s: 2 in s.alive_agents(), WAIT_S)
            agent.close()
            watcher.close()
    finally:
        router.stop()
