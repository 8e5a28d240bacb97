"""`mass-fleet router --secrets DIR`: only the fleet's users get a session."""

from __future__ import annotations

import pytest

from mass_fleet.comms.errors import BusConnectError
from mass_fleet.comms.zenoh_bus import ZenohBus
from mass_fleet.comms.zenoh_config import client_endpoint, free_tcp_endpoint
from mass_fleet.security import FleetSecrets
from security_helpers import WAIT_S, RouterProcess

pytestmark = [pytest.mark.slow, pytest.mark.zenoh]



def _assert_agent_2_is_seen_alive(bus: ZenohBus) -> None:
    """The session works: agent 2's own liveliness token comes back to it through the router."""
    watcher = bus.supervisor_endpoint("f")
    agent = bus.agent_endpoint("f", 2, set())
    assert watcher.wait(lambda s: 2 in s.alive_agents(), WAIT_S)
    agent.close()
    watcher.close()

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
            _assert_agent_2_is_seen_alive(bus)
    finally:
        router.stop()


def test_that_the_router_command_over_tls_admits_only_holders_of_a_fleet_certificate(fleet_secrets: FleetSecrets,
                                                                                     tmp_path) -> None:  # noqa: ANN001
    from mass_fleet.comms.zenoh_tls import ZenohTls
    from mass_fleet.security import generate_secrets

    # given `mass-fleet router --listen tls/127.0.0.1:P --secrets DIR`
    router = RouterProcess(free_tcp_endpoint(scheme="tls"), str(fleet_secrets.directory))
    try:
        assert any(line.endswith("TLS, client certificates required)") for line in router.lines), router.lines
        auth = fleet_secrets.agent_credentials(2)
        # when agent 2 dials it with another fleet's certificate, then it is refused, saying so
        theirs = generate_secrets(tmp_path / "other", 2).zenoh_tls("agent-2")
        mine = fleet_secrets.zenoh_tls("agent-2")
        with pytest.raises(BusConnectError, match="the router refused this client's certificate"):
            ZenohBus.open(client_endpoint(router.endpoint, auth, tls=ZenohTls(mine.root_ca_certificate,
                                                                              theirs.certificate, theirs.private_key)))
        # and with its own it gets a working session
        with ZenohBus.open(client_endpoint(router.endpoint, auth, tls=mine)) as bus:
            _assert_agent_2_is_seen_alive(bus)
    finally:
        router.stop()


def test_that_the_router_command_refuses_tls_on_an_address_its_certificate_lacks(fleet_secrets: FleetSecrets) -> None:
    import subprocess
    import sys

    # given secrets whose router certificate names only loopback, when the router would listen on 127.0.0.2
    done = subprocess.run([sys.executable, "-m", "mass_fleet", "router", "--listen", "tls/127.0.0.2:27449",
                           "--secrets", str(fleet_secrets.directory)], capture_output=True, text=True, timeout=60)
    # then it exits 1 before listening, naming the certificate, the address and the fix, without a traceback
    assert done.returncode == 1, done
    assert "zenoh-router.pem names 127.0.0.1, ::1, localhost, not 127.0.0.2" in done.stderr
    assert "--router-address 127.0.0.2 --force" in done.stderr and "Traceback" not in done.stderr
    # and a tls/ listener without any secrets is refused saying what it needs
    done = subprocess.run([sys.executable, "-m", "mass_fleet", "router", "--listen", "tls/127.0.0.1:27449"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and "is tls/ but no TLS certificate was given (--secrets DIR" in done.stderr, done
