"""Build every ``zenoh.Config`` the fleet opens, from a small typed :class:`ZenohEndpoint`.

Rules enforced here, for every config (so no caller can forget them):

- multicast scouting is off;
- ``listen`` is always set explicitly (Zenoh's defaults listen on ``tcp/[::]:7447`` for a router
  and ``tcp/[::]:0`` for a peer, i.e. on every interface);
- every endpoint is ``tcp/127.0.0.1:PORT`` (or ``udp/``) unless ``loopback_only=False``;
- even then, never a wildcard (``0.0.0.0``, ``[::]``: every interface), multicast or broadcast
  address: a fleet across machines names the one address each process listens on or dials;
- gossip is off for clients; for peers it is opt-in (``gossip=True``), because a peer mesh learns
  other peers' locators from the router and then dials them, i.e. beyond its explicit endpoints.

Across machines (docs/multi_machine.md) the command line passes ``loopback_only=False`` for an
endpoint the user typed (``mass-fleet router --listen``, ``agent``/``world --zenoh``); defaults and
everything the code picks itself stay on loopback.

Recommended single-machine layout: one router (``router_config``, ``mass-fleet router``, or the
supervisor's own session in router mode) listens on ``tcp/127.0.0.1:<port>``; every agent, the
world and the supervisor open ``ZenohEndpoint(mode="client", connect=(that,))``. Measured with
zenoh 1.10: peers connected only to a router with gossip off do **not** exchange data, and peers
connected only to one peer hub do not either; clients connected to a router or to a peer do.
"""

from __future__ import annotations

import ipaddress
import json
import re
import socket
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import zenoh

from mass_fleet.comms.errors import EndpointError

Mode = Literal["client", "peer", "router"]

_ENDPOINT_RE = re.compile(r"(tcp|udp)/(?P<host>\[[0-9a-fA-F:]+\]|[A-Za-z0-9.\-]+):(?P<port>[0-9]{1,5})")
_LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "[::1]"})
_BROADCAST = ipaddress.IPv4Address("255.255.255.255")


@dataclass(frozen=True, slots=True)
class ZenohEndpoint:
    """How one process joins the fleet network."""

    mode: Mode = "client"
    connect: tuple[str, ...] = ()
    """Endpoints to dial, e.g. ``("tcp/127.0.0.1:7447",)``; required for a client."""
    listen: tuple[str, ...] = ()
    """Endpoints to listen on; port 0 picks a free port. Clients must not listen."""
    gossip: bool = False
    """Peers only: let the router's gossip tell this peer other peers to connect to directly."""
    loopback_only: bool = True
    """Reject any endpoint that is not on 127.0.0.1/localhost (our standing rule)."""

    def __post_init__(self) -> None:
        if self.mode not in ("client", "peer", "router"):
            raise EndpointError(f"zenoh mode {self.mode!r} must be client, peer or router")
        object.__setattr__(self, "connect", tuple(self.connect))
        object.__setattr__(self, "listen", tuple(self.listen))
        for endpoint in (*self.connect, *self.listen):
            check_endpoint(endpoint, loopback_only=self.loopback_only)
        if self.mode == "client" and not self.connect:
            raise EndpointError("a zenoh client needs at least one connect endpoint (scouting is off)")
        if self.mode == "client" and self.listen:
            raise EndpointError("a zenoh client does not listen; use mode='peer' or 'router'")
        if self.mode == "router" and not self.listen:
            raise EndpointError("a zenoh router needs at least one listen endpoint")
        if self.gossip and self.mode != "peer":
            raise EndpointError("gossip=True only applies to mode='peer'")

    def to_config(self) -> zenoh.Config:
        """The ``zenoh.Config`` for this endpoint, with our network rules applied."""
        config = zenoh.Config()
        _set(config, "mode", self.mode)
        _set(config, "connect/endpoints", list(self.connect))
        _set(config, "listen/endpoints", list(self.listen))
        _set(config, "scouting/multicast/enabled", False)
        if self.mode == "router":
            # Routers must gossip for peers behind them to find each other; a router itself never
            # autoconnects to what it hears.
            _set(config, "scouting/gossip/enabled", True)
            _set(config, "scouting/gossip/multihop", False)
            _set(config, "scouting/gossip/autoconnect", {"router": [], "peer": []})
        elif self.mode == "peer" and self.gossip:
            _set(config, "scouting/gossip/enabled", True)
            _set(config, "scouting/gossip/multihop", False)
            _set(config, "scouting/gossip/autoconnect", {"router": [], "peer": ["router", "peer"]})
        else:
            _set(config, "scouting/gossip/enabled", False)
        return config


def router_config(listen: Sequence[str], *, loopback_only: bool = True) -> zenoh.Config:
    """Config of a Zenoh router listening on ``listen`` (what ``mass-fleet router`` opens)."""
    return ZenohEndpoint(mode="router", listen=tuple(listen), loopback_only=loopback_only).to_config()


def client_endpoint(connect: str, *, loopback_only: bool = True) -> ZenohEndpoint:
    """The usual per-process endpoint: a client of the router at ``connect``."""
    return ZenohEndpoint(mode="client", connect=(connect,), loopback_only=loopback_only)


def check_endpoint(endpoint: str, *, loopback_only: bool = True) -> str:
    """Return ``endpoint`` if it reads ``tcp|udp/<host>:<port>`` (loopback host unless allowed).

    A host that is not one address (wildcard, multicast, broadcast) is refused either way.
    """
    match = _ENDPOINT_RE.fullmatch(endpoint) if isinstance(endpoint, str) else None
    if match is None:
        raise EndpointError(f"zenoh endpoint {endpoint!r} must look like tcp/127.0.0.1:PORT")
    if int(match["port"]) > 65535:
        raise EndpointError(f"zenoh endpoint {endpoint!r}: port must be at most 65535")
    if (why := _not_one_address(match["host"])) is not None:
        raise EndpointError(f"zenoh endpoint {endpoint!r} is {why}: give the one address to use")
    if loopback_only and match["host"] not in _LOOPBACK_HOSTS:
        raise EndpointError(f"zenoh endpoint {endpoint!r} is not on loopback (127.0.0.1)")
    return endpoint


def _not_one_address(host: str) -> str | None:
    """Why ``host`` stands for more than one interface or receiver, or None (names resolve later)."""
    try:
        address = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        try:  # the shorthands the resolver also takes: "0" and "0x0" are 0.0.0.0, "127.1" is 127.0.0.1
            address = ipaddress.IPv4Address(socket.inet_aton(host))
        except OSError:
            return None
    if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
        address = address.ipv4_mapped  # [::ffff:0:0] binds IPv4's 0.0.0.0
    if address.is_unspecified:
        return "a wildcard address (every interface)"
    if address.is_multicast or address == _BROADCAST:
        return "a multicast or broadcast address"
    return None


def free_tcp_endpoint(host: str = "127.0.0.1") -> str:
    """``tcp/<host>:<port>`` with a port that was free a moment ago (bind to 0, then release).

    Zenoh 1.10's Python API does not report the port a ``:0`` listener got, so a process that
    others must dial picks a free port this way. Another process could take it in between; the
    caller should retry on a bind failure.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        port = sock.getsockname()[1]
    return f"tcp/{host}:{port}"


def _set(config: zenoh.Config, key: str, value: object) -> None:
    config.insert_json5(key, json.dumps(value))
