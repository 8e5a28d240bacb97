"""Every zenoh config we build: multicast off, explicit loopback endpoints, gossip as documented."""

from __future__ import annotations

import json

import pytest

from mass_fleet.comms import BusConnectError, EndpointError
from mass_fleet.comms.zenoh_config import (RouterAccess, ZenohEndpoint, client_endpoint, free_tcp_endpoint, open_session,
                                           router_config)


def _get(config: object, key: str) -> object:
    return json.loads(config.get_json(key))  # type: ignore[attr-defined]


def test_that_a_client_config_has_multicast_and_gossip_off_and_no_listener() -> None:
    # given a client of a router on loopback
    config = ZenohEndpoint(mode="client", connect=("tcp/127.0.0.1:27447",)).to_config()
    # when / then
    assert _get(config, "mode") == "client"
    assert _get(config, "connect/endpoints") == ["tcp/127.0.0.1:27447"]
    assert _get(config, "listen/endpoints") == []
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "scouting/gossip/enabled") is False


def test_that_a_router_config_listens_only_where_told_and_never_autoconnects() -> None:
    # given a router on a loopback port
    config = router_config(["tcp/127.0.0.1:7450"])
    # when / then its listen list replaces Zenoh's default (all interfaces, its well-known port)
    assert _get(config, "mode") == "router"
    assert _get(config, "listen/endpoints") == ["tcp/127.0.0.1:7450"]
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "scouting/gossip/autoconnect") == {"router": [], "peer": []}


def test_that_a_peer_gossips_only_when_asked() -> None:
    # given two peers, one with gossip
    plain = ZenohEndpoint(mode="peer", listen=("tcp/127.0.0.1:0",)).to_config()
    mesh = ZenohEndpoint(mode="peer", listen=("tcp/127.0.0.1:0",), connect=("tcp/127.0.0.1:27447",), gossip=True)
    # when / then
    assert _get(plain, "scouting/gossip/enabled") is False
    assert _get(mesh.to_config(), "scouting/gossip/enabled") is True
    assert _get(mesh.to_config(), "scouting/multicast/enabled") is False


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"mode": "client", "connect": ("tcp/192.0.2.2:27447",)}, "is not on loopback"),
        ({"mode": "client", "connect": ("tcp/0.0.0.0:27447",)}, "is a wildcard address"),
        ({"mode": "router", "listen": ("tcp/[::]:27447",)}, "is a wildcard address"),
        ({"mode": "client"}, "needs at least one connect endpoint"),
        ({"mode": "client", "connect": ("tcp/127.0.0.1:1",), "listen": ("tcp/127.0.0.1:0",)}, "does not listen"),
        ({"mode": "router"}, "needs at least one listen endpoint"),
        ({"mode": "client", "connect": ("127.0.0.1:27447",)}, "must look like tcp/127.0.0.1:PORT"),
        ({"mode": "client", "connect": ("tcp/127.0.0.1:99999",)}, "port must be at most 65535"),
        ({"mode": "client", "connect": ("tcp/127.0.0.1:1",), "gossip": True}, "only applies to mode='peer'"),
        ({"mode": "broker", "connect": ("tcp/127.0.0.1:1",)}, "must be client, peer or router"),
    ],
)
def test_that_endpoints_breaking_the_network_rules_are_rejected(kwargs: dict[str, object], message: str) -> None:
    # given / when / then
    with pytest.raises(EndpointError, match=message):
        ZenohEndpoint(**kwargs)  # type: ignore[arg-type]


def test_that_a_non_loopback_endpoint_is_accepted_only_when_allowed() -> None:
    # given an airframe-style address with loopback_only off / when built / then it is kept
    endpoint = ZenohEndpoint(mode="client", connect=("tcp/198.51.100.5:27447",), loopback_only=False)
    assert _get(endpoint.to_config(), "connect/endpoints") == ["tcp/198.51.100.5:27447"]


def test_that_a_router_and_a_client_across_machines_keep_multicast_off() -> None:
    # given the multi-machine layout: a router on a LAN address, a client dialling it by address or name
    router = router_config(["tcp/127.0.0.1:27447", "tcp/198.51.100.1:27447"], loopback_only=False)
    by_address = client_endpoint("tcp/198.51.100.1:27447", loopback_only=False).to_config()
    by_name = client_endpoint("tcp/ground-station.example:27447", loopback_only=False).to_config()
    # when / then the endpoints are exactly the given ones and no config scouts by multicast
    assert _get(router, "listen/endpoints") == ["tcp/127.0.0.1:27447", "tcp/198.51.100.1:27447"]
    assert _get(by_address, "connect/endpoints") == ["tcp/198.51.100.1:27447"]
    assert _get(by_name, "connect/endpoints") == ["tcp/ground-station.example:27447"]
    for config in (router, by_address, by_name):
        assert _get(config, "scouting/multicast/enabled") is False
    assert _get(by_address, "scouting/gossip/enabled") is False


@pytest.mark.parametrize(
    ("endpoint", "message"),
    [
        ("tcp/0.0.0.0:27447", "is a wildcard address"),
        ("tcp/0:27447", "is a wildcard address"),
        ("tcp/[::]:27447", "is a wildcard address"),
        ("tcp/[::ffff:0:0]:27447", "is a wildcard address"),
        ("udp/224.0.0.224:27446", "is a multicast or broadcast address"),
        ("udp/[ff02::1]:27446", "is a multicast or broadcast address"),
        ("udp/255.255.255.255:27446", "is a multicast or broadcast address"),
    ],
)
def test_that_a_wildcard_multicast_or_broadcast_endpoint_is_refused_even_off_loopback(endpoint: str, message: str) -> None:
    # given loopback_only off (a fleet across machines) / when / then only one named address is accepted
    with pytest.raises(EndpointError, match=message):
        ZenohEndpoint(mode="router", listen=(endpoint,), loopback_only=False)
    with pytest.raises(EndpointError, match=message):
        client_endpoint(endpoint, loopback_only=False)


def test_that_a_free_endpoint_is_on_loopback_with_a_real_port() -> None:
    # given / when
    endpoint = free_tcp_endpoint()
    # then
    assert endpoint.startswith("tcp/127.0.0.1:")
    assert 1024 <= int(endpoint.rsplit(":", 1)[1]) <= 65535


@pytest.mark.zenoh
def test_that_opening_a_client_with_no_router_fails_with_a_connect_error() -> None:
    # given a loopback port nobody listens on
    from mass_fleet.comms import ZenohBus

    endpoint = free_tcp_endpoint()
    # when / then opening fails fast with our error type
    with pytest.raises(BusConnectError, match="cannot open zenoh client session"):
        ZenohBus.open(ZenohEndpoint(mode="client", connect=(endpoint,)))


def test_that_only_a_router_takes_access_rules_and_its_config_carries_them(tmp_path) -> None:  # noqa: ANN001
    # given a dictionary file and one writer
    users = tmp_path / "users.txt"
    users.write_text("agent-1:secret\n")
    access = RouterAccess.of(users, {"agent-1": ("mass/f/agent/1/**",)})
    # when a router is given them, then its config has them, with the network rules kept
    config = ZenohEndpoint(mode="router", listen=("tcp/127.0.0.1:7450",), access=access).to_config()
    assert _get(config, "transport/auth/usrpwd/dictionary_file") == str(users)
    assert _get(config, "access_control")["default_permission"] == "deny"  # type: ignore[index]
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "listen/endpoints") == ["tcp/127.0.0.1:7450"]
    # and a client cannot be given them
    with pytest.raises(EndpointError, match="access only applies to mode='router'"):
        ZenohEndpoint(mode="client", connect=("tcp/127.0.0.1:7450",), access=access)


@pytest.mark.zenoh
def test_that_a_router_that_cannot_listen_fails_with_a_connect_error_naming_the_endpoint() -> None:
    # given a router already listening on a loopback port
    endpoint = free_tcp_endpoint()
    first = open_session(ZenohEndpoint(mode="router", listen=(endpoint,)))
    try:
        # when a second router is opened there, then it fails naming the endpoint
        with pytest.raises(BusConnectError, match=f"cannot open the zenoh router on {endpoint}: "):
            open_session(ZenohEndpoint(mode="router", listen=(endpoint,)))
    finally:
        first.close()  # type: ignore[no-untyped-call]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["router", "--listen", "tcp/127.0.0.1:27447", "--listen", "tcp/0.0.0.0:27447"], "is a wildcard address"),
        (["world", "scenario.yaml", "--zenoh", "tcp/[::]:27447"], "is a wildcard address"),
        (["agent", "scenario.yaml", "--id", "1", "--zenoh", "udp/224.0.0.224:27446"], "is a multicast or broadcast address"),
        (["agent", "scenario.yaml", "--id", "1", "--zenoh", "198.51.100.1:27447"], "must look like tcp/127.0.0.1:PORT"),
    ],
)
def test_that_the_command_line_refuses_an_endpoint_that_is_not_one_address(argv: list[str], message: str) -> None:
    # given the command line, which takes another machine's address for a fleet across machines
    from click.testing import CliRunner

    from mass_fleet.cli import main

    # when an endpoint names every interface, a multicast group or no host
    done = CliRunner().invoke(main, argv)
    # then it stops before opening anything, naming the option and the endpoint
    assert done.exit_code == 2, done.output
    assert message in done.output and "Invalid value for '--" in done.output
    assert done.exception is None or isinstance(done.exception, SystemExit)
