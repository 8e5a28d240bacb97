"""Build every ``zenoh.Config`` the fleet opens, from a small typed :class:`ZenohEndpoint`, and open it
(:func:`open_session`, the one place a session or router is opened).

Rules enforced here, for every config (so no caller can forget them):

- multicast scouting is off;
- ``listen`` is always set explicitly (Zenoh's defaults listen on ``tcp/[::]:7447`` for a router
  and ``tcp/[::]:0`` for a peer, i.e. on every interface);
- every endpoint is ``tcp/127.0.0.1:PORT`` (or ``udp/``, ``tls/``) unless ``loopback_only=False``;
- even then, never a wildcard (``0.0.0.0``, ``[::]``: every interface), multicast or broadcast
  address: a fleet across machines names the one address each process listens on or dials;
- gossip is off for clients; for peers it is opt-in (``gossip=True``), because a peer mesh learns
  other peers' locators from the router and then dials them, i.e. beyond its explicit endpoints;
- ``tls/`` endpoints come with a :class:`ZenohTls` identity and then are the only kind: mutual
  TLS, the router's name checked (zenoh_tls.py), so no session of a TLS fleet is unencrypted.

Across machines (docs/multi_machine.md) the command line passes ``loopback_only=False`` for an
endpoint the user typed (``mass-fleet router --listen``, ``agent``/``world --zenoh``); defaults and
everything the code picks itself stay on loopback.

A user's zenoh config file (``--zenoh-config FILE`` or ``ZENOH_CONFIG``; :func:`read_config_file`)
is the base the endpoint's settings go on top of: it may tune anything else (transport queues
and lease, timestamping, shared memory, ...). It must leave out what the command line decides
(:data:`COMMAND_LINE_KEYS`: mode, connect and listen endpoints, gossip, auth, access control, the
session id, the TLS certificates and checks), must not turn on multicast scouting or plugin
loading, and is refused, naming the file and the key, where it does. After the merge
:func:`check_merged` checks the rules above on the result, for every config.

Recommended single-machine layout: one router (``router_config``, ``mass-fleet router``, or the
supervisor's own session in router mode) listens on ``tcp/127.0.0.1:<port>``; every agent, the
world and the supervisor open ``ZenohEndpoint(mode="client", connect=(that,))``. Measured with
zenoh 1.10: peers connected only to a router with gossip off do **not** exchange data, and peers
connected only to one peer hub do not either; clients connected to a router or to a peer do.

Access control (zenoh 1.10, tested in tests/security/test_zenoh_auth.py): a router given a
:class:`RouterAccess` accepts only sessions that authenticate with a user/password from its
dictionary file (``transport/auth/usrpwd``); anything else cannot even open a session. With
``writers`` it also enables ``access_control`` keyed on those user names: everyone may
subscribe under ``readable``, each user may put (and declare liveliness tokens) only on its own
key expressions, everything else is denied. The router's own in-process session is not subject
to it. Over TLS each subject also names the certificate's common name
(``cert_common_names``, which zenoh ANDs with ``usernames``): a session must hold both the
password and the certificate of a role to act as it.
"""

from __future__ import annotations

import json
import os
import re
import socket
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import zenoh

from mass_fleet.addresses import not_one_address
from mass_fleet.comms.errors import BusConnectError, EndpointError
from mass_fleet.comms.zenoh_tls import TLS_BASE64_KEYS, TLS_KEYS, TLS_PREFIX, ZenohTls, diagnose, is_tls, tls_settings
from mass_fleet.free_ports import free_port

Mode = Literal["client", "peer", "router"]

COMMAND_LINE_KEYS: dict[str, str] = {
    "mode": "the command (agent and world are clients, router a router)",
    "connect/endpoints": "--zenoh or --zenoh-router",
    "listen/endpoints": "router --listen",
    "scouting/gossip": "mass-fleet (off for clients; a router gossips but never dials out)",
    "transport/auth/usrpwd": "--secrets",
    "access_control": "--secrets",
    "id": "zenoh: each process draws its own (one file serves a whole fleet)",
    **{f"{TLS_PREFIX}{key}": "--secrets (the fleet's TLS certificates; always mutual, names checked)"
       for key in (*TLS_KEYS, *TLS_BASE64_KEYS)},
}
"""What a config file must leave out, and who sets it instead."""

_ENDPOINT_RE = re.compile(r"(tcp|udp|tls)/(?P<host>\[[0-9a-fA-F:]+\]|[A-Za-z0-9.\-]+):(?P<port>[0-9]{1,5})")
_LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "[::1]"})
_USER_RE = re.compile(r"[A-Za-z0-9_.-]+")
_PASSWORD_RE = re.compile(r"[!-~]+")
"""Printable ASCII without spaces: it goes in a ``user:password`` line of the router's dictionary."""
_ACL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                 "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")


@dataclass(frozen=True, slots=True)
class ZenohAuth:
    """A session's user/password (zenoh ``transport/auth/usrpwd``); the password is never printed."""

    user: str
    password: str = field(repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.user, str) or _USER_RE.fullmatch(self.user) is None:
            raise EndpointError(f"zenoh user name {self.user!r} must match [A-Za-z0-9_.-]+")
        if not isinstance(self.password, str) or _PASSWORD_RE.fullmatch(self.password) is None:
            raise EndpointError(f"zenoh password of {self.user!r} must be non-empty printable ASCII without spaces")


@dataclass(frozen=True, slots=True)
class RouterAccess:
    """Who may use a router: the dictionary of users, and optionally what each may publish."""

    dictionary_file: str
    """``user:password`` per line; only these users can open a session."""
    writers: tuple[tuple[str, tuple[str, ...]], ...] | None = None
    """(user, key expressions it may put on / declare tokens on); None = no access control."""
    readable: tuple[str, ...] = ("mass/**",)
    """What every listed user may subscribe to (and receive)."""

    def __post_init__(self) -> None:
        if not Path(self.dictionary_file).is_file():
            raise EndpointError(f"zenoh router dictionary file {self.dictionary_file} does not exist")
        object.__setattr__(self, "dictionary_file", str(self.dictionary_file))
        if self.writers is not None:
            writers = tuple((user, tuple(keys)) for user, keys in self.writers)
            for user, _keys in writers:
                ZenohAuth(user, "x")  # validates the name
            object.__setattr__(self, "writers", writers)

    @classmethod
    def of(cls, dictionary_file: str | Path, writers: Mapping[str, tuple[str, ...]] | None = None) -> RouterAccess:
        return cls(str(dictionary_file), None if writers is None else tuple(writers.items()))

    def access_control(self, *, by_certificate: bool = False) -> dict[str, Any] | None:
        """zenoh's ``access_control`` section: default deny, read for all, write per user.

        ``by_certificate`` (a TLS router): each subject also needs the TLS certificate whose common
        name is the user name (keygen issues one per role), so a password alone is not enough.
        """
        if self.writers is None:
            return None
        users = [user for user, _ in self.writers]

        def subject(subject_id: str, names: list[str]) -> dict[str, Any]:
            return {"id": subject_id, "usernames": names, **({"cert_common_names": names} if by_certificate else {})}
        rules: list[dict[str, Any]] = [
            {"id": "subscribe", "permission": "allow", "flows": ["ingress"], "key_exprs": list(self.readable),
             "messages": ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]},
            {"id": "deliver", "permission": "allow", "flows": ["egress"], "key_exprs": list(self.readable),
             "messages": list(_ACL_MESSAGES)},
        ]
        subjects: list[dict[str, Any]] = [subject("fleet", users)]
        policies: list[dict[str, Any]] = [{"rules": ["subscribe", "deliver"], "subjects": ["fleet"]}]
        for k, (user, keys) in enumerate(self.writers):
            if not keys:
                continue
            rules.append({"id": f"write-{k}", "permission": "allow", "flows": ["ingress"], "key_exprs": list(keys),
                          "messages": ["put", "delete", "liveliness_token"]})
            subjects.append(subject(f"user-{k}", [user]))
            policies.append({"rules": [f"write-{k}"], "subjects": [f"user-{k}"]})
        return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
                "policies": policies}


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
    auth: ZenohAuth | None = None
    """Authenticate to the router with this user/password (a router with a dictionary needs it)."""
    access: RouterAccess | None = None
    """Routers only: who may open a session, and what each may publish; None = anyone, anything."""
    config_file: str | None = None
    """A user's zenoh config file (JSON5, JSON or YAML) under these settings; None = zenoh's defaults."""
    tls: ZenohTls | None = None
    """This process's certificate, key and the fleet CA; needed by ``tls/`` endpoints, and then every
    endpoint must be ``tls/`` (mutual TLS, the router's name checked)."""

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
        if self.access is not None and self.mode != "router":
            raise EndpointError("access only applies to mode='router'")
        endpoints = (*self.connect, *self.listen)
        if self.tls is None and (plain := [e for e in endpoints if is_tls(e)]):
            raise EndpointError(f"zenoh endpoint {plain[0]!r} is tls/ but no TLS certificate was given "
                                "(--secrets DIR with the fleet's certificates: mass-fleet keygen)")
        if self.tls is not None and (plain := [e for e in endpoints if not is_tls(e)]):
            raise EndpointError(f"zenoh endpoint {plain[0]!r} is not tls/: with the fleet's TLS certificates "
                                "every endpoint is tls/HOST:PORT (a tcp/ one would carry the fleet unencrypted)")
        if self.config_file is not None:
            object.__setattr__(self, "config_file", str(self.config_file))
            read_config_file(self.config_file)  # refuse a bad file before anything opens

    def to_config(self) -> zenoh.Config:
        """The ``zenoh.Config`` for this endpoint, with our network rules applied (on top of
        ``config_file`` if given, then checked: :func:`check_merged`)."""
        config = zenoh.Config() if self.config_file is None else read_config_file(self.config_file)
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
        if self.auth is not None:
            _set(config, "transport/auth/usrpwd/user", self.auth.user)
            _set(config, "transport/auth/usrpwd/password", self.auth.password)
        if self.access is not None:
            _set(config, "transport/auth/usrpwd/dictionary_file", self.access.dictionary_file)
            acl = self.access.access_control(by_certificate=self.tls is not None)
            if acl is not None:
                _set(config, "access_control", acl)
        if self.tls is not None:
            for key, value in tls_settings(self.tls).items():
                _set(config, TLS_PREFIX + key, value)
        check_merged(config, self)
        return config


ONE_LINK_RUNTIME = "(rx: (handover: app))"
"""``ZENOH_RUNTIME`` for a process with one Zenoh link (a companion: a client of the router): the
receive pool's work runs on the app pool's threads instead of two rx threads of its own, so a
sample wakes one thread fewer. Measured with ``benchmarks/bench_zenoh_floor.py`` (our endpoint,
3 states in and 1 out a round, CPU of the whole process): 375 against 440 us a round (median of
5; 343 against 412 in another run). Handing tx or acc to app as well deadlocked sessions, and a
router (many links) keeps Zenoh's default."""


def use_one_link_runtime() -> None:
    """Set :data:`ONE_LINK_RUNTIME` for this process unless the user set ``ZENOH_RUNTIME``; call
    before the process's first session opens (zenoh reads it then)."""
    os.environ.setdefault("ZENOH_RUNTIME", ONE_LINK_RUNTIME)


def open_session(endpoint: ZenohEndpoint) -> zenoh.Session:
    """Open the Zenoh session of ``endpoint`` (a client, peer or router), with our network rules.

    The one place the fleet calls ``zenoh.open``: the companions', the world's and the
    supervisor's sessions (:meth:`ZenohBus.open <mass_fleet.comms.zenoh_bus.ZenohBus.open>`), the
    supervisor's in-process router and ``mass-fleet router``. Raises :class:`BusConnectError`
    (its cause is zenoh's error) if the session cannot be opened: no router answers, or a router
    cannot listen where asked. Over TLS the message adds what :func:`~mass_fleet.comms.zenoh_tls.diagnose`
    finds (zenoh itself only says it could not connect).
    """
    try:
        return zenoh.open(endpoint.to_config())
    except zenoh.ZError as exc:
        where = (f"the zenoh router on {', '.join(endpoint.listen)}" if endpoint.mode == "router"
                 else f"zenoh {endpoint.mode} session ({', '.join(endpoint.connect) or 'no connect endpoint'}"
                      f"{', as ' + endpoint.auth.user if endpoint.auth else ''})")
        why = ""
        if endpoint.tls is not None and endpoint.mode != "router" and endpoint.connect:
            why = f" (TLS: {diagnose(endpoint.connect[0], endpoint.tls)})"
        raise BusConnectError(f"cannot open {where}: {_one_line(exc)}{why}") from exc


def router_config(listen: Sequence[str], *, loopback_only: bool = True,
                  access: RouterAccess | None = None, config_file: str | Path | None = None) -> zenoh.Config:
    """Config of a Zenoh router listening on ``listen`` (what ``mass-fleet router`` opens).

    With ``access``, only the users in its dictionary can open a session (and, with writers, each
    may publish only on its own keys).
    """
    return ZenohEndpoint(mode="router", listen=tuple(listen), loopback_only=loopback_only, access=access,
                         config_file=None if config_file is None else str(config_file)).to_config()


def client_endpoint(connect: str, auth: ZenohAuth | None = None, *, loopback_only: bool = True,
                    config_file: str | Path | None = None, tls: ZenohTls | None = None) -> ZenohEndpoint:
    """The usual per-process endpoint: a client of the router at ``connect`` (authenticated with ``auth``,
    and with ``tls`` for a ``tls/`` endpoint), on the user's ``config_file`` if given."""
    return ZenohEndpoint(mode="client", connect=(connect,), auth=auth, loopback_only=loopback_only,
                         config_file=None if config_file is None else str(config_file), tls=tls)


def read_config_file(path: str | Path) -> zenoh.Config:
    """The user's zenoh config file, parsed by zenoh, once it keeps to the rules (module docstring).

    Raises :class:`EndpointError` naming the file (and the key) for a file that is missing or
    malformed (zenoh's own message, on one line), sets a key of :data:`COMMAND_LINE_KEYS`, or turns
    on multicast scouting or plugin loading.
    """
    if not Path(path).is_file():
        raise EndpointError(f"zenoh config file {path} does not exist")
    try:
        config = zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise EndpointError(f"zenoh config file {path} is not valid: {_one_line(exc)}") from None
    defaults = zenoh.Config()
    for key, who in COMMAND_LINE_KEYS.items():
        value = _get(config, key)
        if value == _get(defaults, key):
            continue
        for endpoint in _endpoints_in(value) if key.endswith("/endpoints") else []:
            try:  # a wildcard, multicast or broadcast address is named as such
                check_endpoint(endpoint, loopback_only=False)
            except EndpointError as exc:
                raise EndpointError(f"zenoh config file {path}: {key}: {exc}") from None
        raise EndpointError(f"zenoh config file {path}: {key} is set by {who}; leave it out of the file")
    if _get(config, "scouting/multicast/enabled") is True:
        raise EndpointError(f"zenoh config file {path}: scouting/multicast/enabled is true, but multicast "
                            "scouting is always off (it sends to 224.0.0.224:7446 and finds sessions nobody "
                            "named); set it false or leave it out")
    if _get(config, "plugins_loading/enabled") is True:
        raise EndpointError(f"zenoh config file {path}: plugins_loading/enabled is true, but plugins (REST, "
                            "storages) open ports of their own, outside these rules; leave it out")
    return config


def check_merged(config: zenoh.Config, endpoint: ZenohEndpoint) -> None:
    """Raise :class:`EndpointError` unless ``config`` keeps the rules for ``endpoint``: its mode and
    endpoints exactly, each one address (on loopback if ``loopback_only``), multicast scouting and
    plugin loading off, gossip only for a router (never dialling out) or a peer that asked."""
    source = f"zenoh config from {endpoint.config_file}" if endpoint.config_file else "zenoh config"
    gossips = endpoint.mode == "router" or (endpoint.mode == "peer" and endpoint.gossip)
    expected: dict[str, object] = {
        "mode": endpoint.mode, "connect/endpoints": list(endpoint.connect), "listen/endpoints": list(endpoint.listen),
        "scouting/multicast/enabled": False, "scouting/gossip/enabled": gossips,
    }
    if endpoint.mode == "router":
        expected["scouting/gossip/autoconnect"] = {"router": [], "peer": []}
    if endpoint.tls is not None:
        expected.update({TLS_PREFIX + key: value for key, value in tls_settings(endpoint.tls).items()})
        expected.update({TLS_PREFIX + key: None for key in TLS_BASE64_KEYS})
    for key, value in expected.items():
        if (got := _get(config, key)) != value:
            raise EndpointError(f"{source} breaks a rule: {key} is {json.dumps(got)}, must be {json.dumps(value)}")
    if _get(config, "plugins_loading/enabled") is True:
        raise EndpointError(f"{source} breaks a rule: plugins_loading/enabled is true")
    for one in (*endpoint.connect, *endpoint.listen):
        check_endpoint(one, loopback_only=endpoint.loopback_only)


def check_endpoint(endpoint: str, *, loopback_only: bool = True) -> str:
    """Return ``endpoint`` if it reads ``tcp|udp|tls/<host>:<port>`` (loopback host unless allowed).

    A host that is not one address (wildcard, multicast, broadcast) is refused either way.
    """
    match = _ENDPOINT_RE.fullmatch(endpoint) if isinstance(endpoint, str) else None
    if match is None:
        raise EndpointError(f"zenoh endpoint {endpoint!r} must look like tcp/127.0.0.1:PORT (or tls/, udp/)")
    if int(match["port"]) > 65535:
        raise EndpointError(f"zenoh endpoint {endpoint!r}: port must be at most 65535")
    if (why := not_one_address(match["host"])) is not None:
        raise EndpointError(f"zenoh endpoint {endpoint!r} is {why}: give the one address to use")
    if loopback_only and match["host"] not in _LOOPBACK_HOSTS:
        raise EndpointError(f"zenoh endpoint {endpoint!r} is not on loopback (127.0.0.1)")
    return endpoint


def endpoint_host(endpoint: str) -> str:
    """The host of a ``tcp|udp|tls/<host>:<port>`` endpoint (as written: ``[::1]`` keeps its brackets)."""
    match = _ENDPOINT_RE.fullmatch(check_endpoint(endpoint, loopback_only=False))
    assert match is not None
    return match["host"]


def free_tcp_endpoint(host: str = "127.0.0.1", *, scheme: str = "tcp") -> str:
    """``tcp/<host>:<port>`` with a port that was free a moment ago (:func:`mass_fleet.free_ports.free_port`:
    below the ephemeral range); ``scheme="tls"`` gives ``tls/<host>:<port>`` (TLS runs on a TCP port).

    Zenoh 1.10's Python API does not report the port a ``:0`` listener got, so a process that
    others must dial picks a free port this way. Another caller drawing the same way could take it
    in between; the caller should retry on a bind failure.
    """
    return f"{scheme}/{host}:{free_port(socket.SOCK_STREAM, host)}"


def _set(config: zenoh.Config, key: str, value: object) -> None:
    config.insert_json5(key, json.dumps(value))


def _get(config: zenoh.Config, key: str) -> Any:
    return json.loads(config.get_json(key))


def _endpoints_in(value: Any) -> list[str]:
    """The endpoints of a config's ``connect``/``listen`` list, or of its per-mode lists, that read
    as ``tcp|udp/HOST:PORT`` (others are refused as set at all)."""
    lists = value.values() if isinstance(value, dict) else [value]
    return [one for items in lists if isinstance(items, list) for one in items
            if isinstance(one, str) and _ENDPOINT_RE.fullmatch(one)]


def _one_line(exc: zenoh.ZError) -> str:
    """zenoh's parse error on one line, without the path into zenoh's own Rust source (a JSON5
    syntax error's source excerpt becomes ``line L, column C: what was expected``)."""
    text = re.sub(r"\s+at \S+\.rs:\d+\.?$", "", " ".join(str(exc).split()))
    excerpt = re.fullmatch(r"--> (\d+):(\d+) .*\| = (.+)", text)
    return f"line {excerpt[1]}, column {excerpt[2]}: {excerpt[3]}" if excerpt else text
