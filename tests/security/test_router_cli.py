"""`mass-fleet router --secrets DIR`: only the fleet's users get a session."""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest

from mass_fleet.comms.errors import BusConnectError
from mass_fleet.comms.zenoh_bus import ZenohBus
from mass_fleet.comms.zenoh_config import client_endpoint, free_tcp_endpoint
from mass_fleet.security import FleetSecrets
from security_helpers import WAIT_S

pytestmark = [pytest.mark.slow, pytest.mark.zenoh]
STARTUP_S = 30.0


def test_that_the_router_command_admits_only_the_fleet_s_users(fleet_secrets: FleetSecrets) -> None:
    # given `mass-fleet router --listen EP --secrets DIR`, once it says it is listening
    endpoint = free_tcp_endpoint()
    proc = subprocess.Popen([sys.executable, "-m", "mass_fleet", "router", "--listen", endpoint,
                             "--secrets", str(fleet_secrets.directory)], stderr=subprocess.PIPE, text=True)
    listening = threading.Event()
    lines: list[str] = []

    def pump() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            if line.startswith("router listening on"):
                listening.set()

    threading.Thread(target=pump, daemon=True).start()
    try:
        assert listening.wait(STARTUP_S), f"router never listened: {lines}"
        assert "access control" in lines[-1]
        # when an anonymous client and then agent 2 connect
        with pytest.raises(BusConnectError):
            ZenohBus.open(client_endpoint(endpoint))
        with ZenohBus.open(client_endpoint(endpoint, fleet_secrets.agent_credentials(2))) as bus:
            # then only agent 2 gets a session, and it works (its own token comes back to it)
            watcher = bus.supervisor_endpoint("f")
            agent = bus.agent_endpoint("f", 2, set())
            assert watcher.wait(lambda s: 2 in s.alive_agents(), WAIT_S)
            agent.close()
            watcher.close()
    finally:
        proc.terminate()
        try:
            proc.wait(WAIT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(WAIT_S)
