"""Zenoh over TLS with client certificates: only a client holding a certificate of the fleet CA
gets a session, the refusal is a clear error in bounded time, and TLS adds to the user/password
and access control rather than replacing them (a role needs both its password and its certificate).
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from mass_fleet.comms.errors import BusConnectError, EndpointError
from mass_fleet.comms.zenoh_bus import ZenohBus
from mass_fleet.comms.zenoh_config import (ZenohAuth, ZenohEndpoint, check_merged, client_endpoint, free_tcp_endpoint,
                                           open_session)
from mass_fleet.comms.zenoh_tls import ZenohTls
from mass_fleet.security import FleetSecrets, generate_secrets
from security_helpers import WAIT_S

pytestmark = pytest.mark.zenoh
REFUSAL_S = 5.0
"""A refused client must have its error within this (measured: 0.1-0.2 s on loopback)."""


class TlsRouter:
    """The fleet's router on a free ``tls/127.0.0.1`` port: users, access control and mutual TLS."""

    def __init__(self, secrets: FleetSecrets) -> None:
        self.secrets = secrets
        self.endpoint = free_tcp_endpoint(scheme="tls")
        self.session = open_session(ZenohEndpoint(mode="router", listen=(self.endpoint,), access=secrets.router_access(),
                                                  tls=secrets.router_tls(("127.0.0.1",))))
        self.sessions: list[zenoh.Session] = []

    def client(self, auth: ZenohAuth | None, tls: ZenohTls | None) -> zenoh.Session:
        session = open_session(client_endpoint(self.endpoint, auth, tls=tls))
        self.sessions.append(session)
        return session

    def close(self) -> None:
        for session in reversed(self.sessions):
            session.close()
        self.session.close()


@pytest.fixture
def router(fleet_secrets: FleetSecrets) -> Iterator[TlsRouter]:
    one = TlsRouter(fleet_secrets)
    yield one
    one.close()


@pytest.fixture
def foreign(tmp_path: Path) -> FleetSecrets:
    """Another fleet's secrets: another CA, the same role names."""
    return generate_secrets(tmp_path / "foreign", 3)


def _refused(router: TlsRouter, auth: ZenohAuth | None, tls: ZenohTls) -> tuple[str, float]:
    started = time.monotonic()
    with pytest.raises(BusConnectError) as caught:
        router.client(auth, tls)
    return str(caught.value), time.monotonic() - started


def test_that_a_client_with_the_fleet_s_certificate_and_password_gets_a_working_session(router: TlsRouter) -> None:
    # given agent 2's password and certificate
    secrets = router.secrets
    # when it joins over tls/ as a bus, then its own liveliness token comes back through the router
    with ZenohBus.open(client_endpoint(router.endpoint, secrets.agent_credentials(2), tls=secrets.zenoh_tls("agent-2"))) as bus:
        watcher = bus.supervisor_endpoint("f")
        agent = bus.agent_endpoint("f", 2, set())
        assert watcher.wait(lambda s: 2 in s.alive_agents(), WAIT_S)
        agent.close()
        watcher.close()


def test_that_a_stock_zenoh_client_without_a_certificate_is_refused(router: TlsRouter) -> None:
    # given any zenoh client that trusts the fleet CA and knows agent 1's password, but has no certificate
    auth = router.secrets.agent_credentials(1)
    config = zenoh.Config()
    for key, value in {"mode": "client", "connect/endpoints": [router.endpoint], "scouting/multicast/enabled": False,
                       "transport/link/tls/root_ca_certificate": str(router.secrets.directory / "zenoh-ca.pem"),
                       "transport/auth/usrpwd/user": auth.user, "transport/auth/usrpwd/password": auth.password}.items():
        config.insert_json5(key, json.dumps(value))
    # when it connects, then zenoh refuses it at once
    started = time.monotonic()
    with pytest.raises(zenoh.ZError, match="Unable to connect"):
        zenoh.open(config)
    assert time.monotonic() - started < REFUSAL_S
    # and mass-fleet's own client refuses to dial tls/ without a certificate, saying what to give
    with pytest.raises(EndpointError, match=r"is tls/ but no TLS certificate was given \(--secrets DIR"):
        client_endpoint(router.endpoint, auth)
    # and the same client with agent 1's certificate gets in (so the refusal above can fail)
    assert router.client(auth, router.secrets.zenoh_tls("agent-1")) is not None


def test_that_a_client_with_another_ca_s_certificate_is_refused_by_the_router(router: TlsRouter,
                                                                              foreign: FleetSecrets) -> None:
    # given agent 1's password, trusting the fleet CA, but with another keygen's agent-1 certificate
    theirs = foreign.zenoh_tls("agent-1")
    tls = ZenohTls(router.secrets.zenoh_tls("agent-1").root_ca_certificate, theirs.certificate, theirs.private_key)
    # when it connects, then the session fails in bounded time, the message naming the refused certificate
    message, took_s = _refused(router, router.secrets.agent_credentials(1), tls)
    assert took_s < REFUSAL_S, took_s
    assert f"cannot open zenoh client session ({router.endpoint}, as agent-1): Unable to connect" in message
    assert f"TLS: the router refused this client's certificate {theirs.certificate} (tlsv1 alert unknown ca)" in message
    assert "Traceback" not in message and "\n" not in message and ".rs:" not in message


def test_that_a_client_of_another_fleet_does_not_trust_the_router(router: TlsRouter, foreign: FleetSecrets) -> None:
    # given another fleet's complete identity (its CA, its certificate)
    message, took_s = _refused(router, router.secrets.agent_credentials(1), foreign.zenoh_tls("agent-1"))
    # then the client refuses the router's certificate, and says against which CA it checked it
    assert took_s < REFUSAL_S, took_s
    assert (f"TLS: the router's certificate failed this client's check against {foreign.directory / 'zenoh-ca.pem'}"
            in message)


def test_that_tls_adds_to_the_password_check(router: TlsRouter) -> None:
    # given agent 1's certificate with a wrong password, then the router still refuses the session
    secrets = router.secrets
    good = secrets.agent_credentials(1)
    message, took_s = _refused(router, ZenohAuth(good.user, good.password + "x"), secrets.zenoh_tls("agent-1"))
    assert "accepted each other's certificates, so the router refused the session after TLS" in message
    assert took_s < REFUSAL_S, took_s
    # and so it does without any password
    _refused(router, None, secrets.zenoh_tls("agent-1"))


@pytest.mark.parametrize(("cert_role", "published"), [("agent-1", True), ("agent-2", False)])
def test_that_a_role_needs_its_own_certificate_as_well_as_its_password(router: TlsRouter, cert_role: str,
                                                                        published: bool) -> None:
    # given a session with agent 1's password and agent 1's (or agent 2's) certificate
    secrets = router.secrets
    session = router.client(secrets.agent_credentials(1), secrets.zenoh_tls(cert_role))
    witness = router.client(secrets.agent_credentials(3), secrets.zenoh_tls("agent-3"))
    # when it declares agent 1's liveliness token, then asks the router (a round trip on the same link,
    # so the router has handled the declaration once the answer is back)
    token = session.liveliness().declare_token("mass/tls/agent/1/alive")
    list(session.liveliness().get("mass/tls/agent/1/alive", timeout=WAIT_S))
    # then another agent sees the token only if certificate and password are the same role's
    seen = [str(r.ok.key_expr) for r in witness.liveliness().get("mass/tls/agent/*/alive", timeout=WAIT_S) if r.ok]
    assert seen == (["mass/tls/agent/1/alive"] if published else []), seen
    token.undeclare()


def test_that_a_tls_endpoint_is_all_or_nothing_and_checked_after_any_config_file(fleet_secrets: FleetSecrets,
                                                                                  tmp_path: Path) -> None:
    tls = fleet_secrets.zenoh_tls("agent-1")
    # a tcp/ endpoint with certificates, or a router mixing tls/ and tcp/, is refused
    with pytest.raises(EndpointError, match=r"'tcp/127.0.0.1:27447' is not tls/: with the fleet's TLS certificates"):
        client_endpoint("tcp/127.0.0.1:27447", tls=tls)
    with pytest.raises(EndpointError, match="is not tls/"):
        ZenohEndpoint(mode="router", listen=("tls/127.0.0.1:27447", "tcp/127.0.0.1:27448"), tls=tls)
    # a missing file is named before zenoh sees it
    with pytest.raises(EndpointError, match=r"zenoh TLS private key file .*nowhere.key does not exist"):
        ZenohTls(tls.root_ca_certificate, tls.certificate, str(tmp_path / "nowhere.key"))
    # the built config is mutual TLS with the name checked, and a config weakened after the build is refused
    endpoint = client_endpoint("tls/127.0.0.1:27447", tls=tls)
    config = endpoint.to_config()
    assert json.loads(config.get_json("transport/link/tls/enable_mtls")) is True
    assert json.loads(config.get_json("transport/link/tls/verify_name_on_connect")) is True
    assert json.loads(config.get_json("transport/link/tls/connect_certificate")) == tls.certificate
    for key, value in (("verify_name_on_connect", False), ("enable_mtls", False),
                       ("root_ca_certificate", str(tmp_path / "ca.pem"))):
        weakened = endpoint.to_config()
        weakened.insert_json5(f"transport/link/tls/{key}", json.dumps(value))
        with pytest.raises(EndpointError, match=f"breaks a rule: transport/link/tls/{key} is "):
            check_merged(weakened, endpoint)


@pytest.mark.parametrize("text", [
    "{ transport: { link: { tls: { verify_name_on_connect: false } } } }",
    "{ transport: { link: { tls: { enable_mtls: false } } } }",
    '{ transport: { link: { tls: { root_ca_certificate: "/etc/ssl/certs/ca-certificates.crt" } } } }',
    '{ transport: { link: { tls: { connect_certificate_base64: "AAAA" } } } }',
])
def test_that_a_config_file_cannot_set_what_tls_checks(tmp_path: Path, fleet_secrets: FleetSecrets, text: str) -> None:
    # given a user's zenoh config file touching a TLS key mass-fleet sets
    path = tmp_path / "zenoh.json5"
    path.write_text(text)
    key = text.split("tls: { ")[1].split(":")[0]
    # then every session built on it is refused, naming the file and the key
    with pytest.raises(EndpointError, match=f"zenoh config file {path}: transport/link/tls/{key} is set by --secrets"):
        client_endpoint("tls/127.0.0.1:27447", config_file=path, tls=fleet_secrets.zenoh_tls("agent-1"))
    # while a file tuning the TLS socket buffers is the base as any other tuning
    path.write_text("{ transport: { link: { tls: { so_sndbuf: 65536 } } } }")
    config = client_endpoint("tls/127.0.0.1:27447", config_file=path, tls=fleet_secrets.zenoh_tls("agent-1")).to_config()
    assert json.loads(config.get_json("transport/link/tls/so_sndbuf")) == 65536


def test_that_a_client_refuses_a_router_whose_certificate_does_not_name_the_dialled_host(
        fleet_secrets: FleetSecrets) -> None:
    # given the fleet's router listening on 127.0.0.2, a host its certificate does not name (only
    # `mass-fleet router`'s own check would have stopped this)
    endpoint = free_tcp_endpoint("127.0.0.2", scheme="tls")
    session = open_session(ZenohEndpoint(mode="router", listen=(endpoint,), loopback_only=False,
                                         tls=fleet_secrets.zenoh_tls("router")))
    try:
        # when agent 1 dials it there, then its name check refuses the router, saying why
        with pytest.raises(BusConnectError, match=r"failed this client's check against .*zenoh-ca.pem: IP address "
                                                  r"mismatch, certificate is not valid for '127.0.0.2'"):
            open_session(client_endpoint(endpoint, fleet_secrets.agent_credentials(1), loopback_only=False,
                                         tls=fleet_secrets.zenoh_tls("agent-1")))
    finally:
        session.close()
