"""A fleet's secrets directory (made by ``mass-fleet keygen``) and its typed loader.

Layout::

    fleet-secrets.json        manifest: schema, agent count, roles (no secret in it)
    mavlink-signing-key.bin   MAVLink signing key, PX4's key-file format (keyfile.py)
    zenoh-users.txt           the router's dictionary: one ``user:password`` line per role
    zenoh-<role>.cred         one role's own ``user:password`` line (agent-1, ..., world, supervisor)
    zenoh-ca.pem              the fleet CA's certificate (TLS; tls.py)
    zenoh-ca.key              the CA's private key: only the machine that issues certificates needs it
    zenoh-<role>.pem          one role's TLS certificate (the roles above and ``router``)
    zenoh-<role>.key          its private key

A machine needs only its part: a companion the manifest, the key file and its own
``zenoh-agent-<i>.cred`` (and, over TLS, ``zenoh-ca.pem`` and its ``zenoh-agent-<i>.pem/.key``);
the router host the dictionary (and the CA and the router's certificate and key). A directory
made before TLS (no ``zenoh-ca.pem``) still loads: its fleet runs over ``tcp/``. So the loader checks every file that
is present and raises only when a missing one is asked for. Files readable by group or others
give a warning (logged and in ``warnings``), as ssh does, not an error.
"""

from __future__ import annotations

import json
import logging
import stat
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mass_fleet.comms.errors import EndpointError
from mass_fleet.comms.zenoh_config import RouterAccess, ZenohAuth
from mass_fleet.comms.zenoh_tls import ZenohTls
from mass_fleet.security.keyfile import KEY_FILE_NAME, SecretsError, SigningKey
from mass_fleet.security.roles import ROUTER_ROLE, agent_role, certificate_roles, fleet_roles, writable_keys

_log = logging.getLogger(__name__)

SCHEMA = "mass-fleet/secrets/1"
MANIFEST_NAME = "fleet-secrets.json"
DICTIONARY_NAME = "zenoh-users.txt"
CA_CERT_NAME = "zenoh-ca.pem"
CA_KEY_NAME = "zenoh-ca.key"


def credential_name(role: str) -> str:
    """``zenoh-<role>.cred``."""
    return f"zenoh-{role}.cred"


def certificate_name(role: str) -> str:
    """``zenoh-<role>.pem``."""
    return f"zenoh-{role}.pem"


def private_key_name(role: str) -> str:
    """``zenoh-<role>.key``."""
    return f"zenoh-{role}.key"


def parse_credential_line(line: str, where: str) -> ZenohAuth:
    """One ``user:password`` line (a .cred file or a dictionary line)."""
    user, sep, password = line.strip().partition(":")
    if not sep:
        raise SecretsError(f"{where}: expected user:password")
    try:
        return ZenohAuth(user, password)
    except EndpointError as exc:
        raise SecretsError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class FleetSecrets:
    """What a secrets directory holds, checked; ask for each secret with the methods below."""

    directory: Path
    agent_count: int
    roles: tuple[str, ...]
    warnings: tuple[str, ...] = ()
    router_names: tuple[str, ...] = ()
    """What the router's TLS certificate names, as keygen wrote it in the manifest (empty before TLS)."""
    _signing_key: SigningKey | None = field(default=None, repr=False)
    _credentials: dict[str, ZenohAuth] = field(default_factory=dict, repr=False)
    _dictionary: dict[str, ZenohAuth] | None = field(default=None, repr=False)

    @classmethod
    def load(cls, directory: str | Path) -> FleetSecrets:
        """Read and check ``directory``; raises :class:`SecretsError` naming the file and the problem."""
        root = Path(directory)
        if not root.is_dir():
            raise SecretsError(f"fleet secrets directory {root} does not exist (make one with `mass-fleet keygen {root}`)")
        manifest = _read_manifest(root / MANIFEST_NAME)
        agent_count = manifest["agents"]
        roles = fleet_roles(agent_count)
        warnings = [w for path in (root, *sorted(root.iterdir())) if (w := _permission_warning(path)) is not None]
        for warning in warnings:
            _log.warning("%s", warning)
        key_path = root / KEY_FILE_NAME
        signing_key = SigningKey.read(key_path) if key_path.exists() else None
        credentials: dict[str, ZenohAuth] = {}
        for role in roles:
            path = root / credential_name(role)
            if path.exists():
                auth = parse_credential_line(_read_text(path), str(path))
                if auth.user != role:
                    raise SecretsError(f"{path}: holds user {auth.user!r}, expected {role!r}")
                credentials[role] = auth
        dictionary = None
        if (root / DICTIONARY_NAME).exists():
            dictionary = _read_dictionary(root / DICTIONARY_NAME, roles)
            for role, auth in credentials.items():
                if dictionary[role].password != auth.password:
                    raise SecretsError(f"{root / credential_name(role)}: password differs from {root / DICTIONARY_NAME}")
        names = manifest.get("tls_router_names", [])
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise SecretsError(f"{root / MANIFEST_NAME}: tls_router_names must be a list of names")
        return cls(root, agent_count, roles, tuple(warnings), tuple(names), signing_key, credentials, dictionary)

    @property
    def signing_key_file(self) -> Path:
        return self.directory / KEY_FILE_NAME

    def signing_key(self) -> SigningKey:
        """The fleet's MAVLink signing key."""
        if self._signing_key is None:
            raise SecretsError(f"no MAVLink signing key file {self.signing_key_file}")
        return self._signing_key

    def credentials(self, role: str) -> ZenohAuth:
        """The Zenoh user/password of ``role`` (``agent-<i>``, ``world``, ``supervisor``)."""
        if role not in self.roles:
            raise SecretsError(f"{self.directory} has no role {role!r} (it was made for {self.agent_count} agents: "
                               f"{', '.join(self.roles)})")
        auth = self._credentials.get(role)
        if auth is None:
            raise SecretsError(f"no Zenoh credentials for {role}: {self.directory / credential_name(role)} is missing")
        return auth

    def agent_credentials(self, agent_id: int) -> ZenohAuth:
        return self.credentials(agent_role(agent_id))

    @property
    def has_tls(self) -> bool:
        """Whether the directory holds the fleet CA (made by a keygen with TLS)."""
        return (self.directory / CA_CERT_NAME).exists()

    def zenoh_tls(self, role: str) -> ZenohTls:
        """``role``'s TLS identity (CA, certificate, key), checked: issued by the CA, valid now, the key its own."""
        from mass_fleet.security.tls import check_identity

        roles = certificate_roles(self.agent_count)
        if role not in roles:
            raise SecretsError(f"{self.directory} has no TLS role {role!r} (it was made for {', '.join(roles)})")
        if not self.has_tls:
            raise SecretsError(f"no fleet CA {self.directory / CA_CERT_NAME}: these secrets have no TLS certificates "
                               f"(make new ones with `mass-fleet keygen {self.directory} --force`, or dial tcp/)")
        names = (CA_CERT_NAME, certificate_name(role), private_key_name(role))
        ca, cert, key = (self.directory / name for name in names)
        check_identity(ca, cert, key, role)
        return ZenohTls(str(ca), str(cert), str(key))

    def router_tls(self, hosts: tuple[str, ...] = ()) -> ZenohTls:
        """The router's TLS identity, once its certificate names every one of ``hosts`` (the
        addresses it listens on: a client dialling a name the certificate lacks refuses it)."""
        from mass_fleet.security.tls import certificate_names, names_host, read_certificate

        tls = self.zenoh_tls(ROUTER_ROLE)
        names = certificate_names(read_certificate(Path(tls.certificate)))
        missing = [host for host in hosts if not names_host(names, host)]
        if missing:
            raise SecretsError(f"{tls.certificate} names {', '.join(names)}, not {', '.join(missing)}: "
                               f"clients dialling it there would refuse the router (make the secrets with `mass-fleet keygen "
                               f"{self.directory} --router-address {missing[0].strip('[]')} --force`)")
        return tls

    def router_access(self, *, access_control: bool = True) -> RouterAccess:
        """The router's dictionary, and (by default) each role's publish rights."""
        path = self.directory / DICTIONARY_NAME
        if self._dictionary is None:
            raise SecretsError(f"no Zenoh router dictionary {path}")
        writers = {role: writable_keys(role) for role in self.roles} if access_control else None
        return RouterAccess.of(path, writers)

    def require_agents(self, agent_count: int) -> None:
        """Raise unless there are credentials for agents 1..agent_count."""
        if agent_count > self.agent_count:
            raise SecretsError(f"{self.directory} was made for {self.agent_count} agents; this fleet has {agent_count} "
                               f"(run `mass-fleet keygen {self.directory} --agents {agent_count} --force`)")

    def require_fleet(self, agent_count: int, *, own_router: bool = True) -> None:
        """Raise unless everything the processes of one whole fleet need is here: the signing key,
        the world's and every agent's credentials, and the router's dictionary (``own_router``) or
        else the supervisor's credentials (it logs in to an outside router)."""
        self.require_agents(agent_count)
        self.signing_key()
        self.credentials("world")
        for agent_id in range(1, agent_count + 1):
            self.agent_credentials(agent_id)
        if own_router:
            self.router_access()
        else:
            self.credentials("supervisor")
        if self.has_tls:
            for role in ("world", *(agent_role(i) for i in range(1, agent_count + 1)),
                         ROUTER_ROLE if own_router else "supervisor"):
                self.zenoh_tls(role)


def load_secrets(directory: str | Path | None, *, fleet_agents: int | None = None, own_router: bool = True,
                 warn: Callable[[str], None] | None = None) -> FleetSecrets | None:
    """The fleet secrets in ``directory``, or None without one (an unsigned, unauthenticated fleet).

    Every process loads its secrets here. ``warn`` also gets each permission warning (they are
    logged either way). With ``fleet_agents`` (``mass-fleet up``, which starts the whole fleet),
    what all its processes need is checked now (:meth:`FleetSecrets.require_fleet`), so that a
    missing file fails the run before anything starts. Raises :class:`SecretsError`.
    """
    if directory is None:
        return None
    secrets = FleetSecrets.load(directory)
    if warn is not None:
        for warning in secrets.warnings:
            warn(warning)
    if fleet_agents is not None:
        secrets.require_fleet(fleet_agents, own_router=own_router)
    return secrets


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise SecretsError(f"cannot read {path}: {exc}") from None


def _read_manifest(path: Path) -> dict[str, Any]:
    if not path.exists():
        raise SecretsError(f"{path.parent} is not a fleet secrets directory (no {MANIFEST_NAME}); "
                           f"make one with `mass-fleet keygen {path.parent}`")
    try:
        manifest = json.loads(_read_text(path))
    except ValueError as exc:
        raise SecretsError(f"{path}: not JSON: {exc}") from None
    if not isinstance(manifest, dict) or manifest.get("schema") != SCHEMA:
        raise SecretsError(f"{path}: schema must be {SCHEMA!r}")
    agents = manifest.get("agents")
    if isinstance(agents, bool) or not isinstance(agents, int) or agents < 1:
        raise SecretsError(f"{path}: agents must be a positive integer, got {agents!r}")
    return manifest


def _read_dictionary(path: Path, roles: tuple[str, ...]) -> dict[str, ZenohAuth]:
    entries: dict[str, ZenohAuth] = {}
    for number, line in enumerate(_read_text(path).splitlines(), start=1):
        if line.strip():
            auth = parse_credential_line(line, f"{path}:{number}")
            entries[auth.user] = auth
    missing = [role for role in roles if role not in entries]
    if missing:
        raise SecretsError(f"{path}: no entry for {', '.join(missing)}")
    return entries


def _permission_warning(path: Path) -> str | None:
    mode = stat.S_IMODE(path.stat().st_mode)
    if mode & 0o077:
        want = "700" if path.is_dir() else "600"
        return f"{path} is accessible by group or others (mode {mode:04o}); run chmod {want} {path}"
    return None
