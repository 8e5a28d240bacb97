"""``mass-fleet keygen``: make a fleet's secrets directory (layout in secrets.py).

Every file is written 0600 in a 0700 directory, from ``secrets`` (the OS's CSPRNG; the TLS keys
from ``cryptography``'s, i.e. OpenSSL's, tls.py). Existing secrets are never overwritten unless
``force``: replacing the signing key locks every vehicle provisioned with the old one out, and a
new CA every process still holding the old certificates.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import secrets as token_source
from pathlib import Path

from mass_fleet.security.keyfile import KEY_BYTES, KEY_FILE_NAME, SecretsError, SigningKey, signing_timestamp
from mass_fleet.security.roles import ROUTER_ROLE, certificate_roles, fleet_roles
from mass_fleet.security.secrets import (CA_CERT_NAME, CA_KEY_NAME, DICTIONARY_NAME, MANIFEST_NAME, SCHEMA,
                                         FleetSecrets, certificate_name, credential_name, private_key_name)

PASSWORD_BYTES = 24
"""urlsafe base64 of 24 random bytes: 32 characters, no ':' (the dictionary's separator)."""


def generate_secrets(directory: str | Path, agent_count: int, *, force: bool = False,
                     router_addresses: tuple[str, ...] = ()) -> FleetSecrets:
    """Write a new signing key, one Zenoh user/password per role, a fleet CA and one TLS
    certificate per role (the router's naming loopback and ``router_addresses``); returns them loaded."""
    from mass_fleet.security.tls import make_fleet_pki, router_names

    if agent_count < 1:
        raise SecretsError(f"--agents must be at least 1, got {agent_count}")
    names = router_names(router_addresses)
    root = Path(directory)
    if root.exists() and not root.is_dir():
        raise SecretsError(f"{root} exists and is not a directory")
    roles = fleet_roles(agent_count)
    if root.is_dir() and not force:
        existing = sorted(p.name for p in root.iterdir() if _is_secret(p.name))
        if existing:
            raise SecretsError(f"{root} already holds fleet secrets ({', '.join(existing)}); "
                               f"refusing to overwrite them (use --force to replace every one)")
    root.mkdir(parents=True, exist_ok=True, mode=0o700)
    os.chmod(root, 0o700)
    if force:
        for stale in root.iterdir():
            if _is_secret(stale.name):
                stale.unlink()
    credentials = {role: token_source.token_urlsafe(PASSWORD_BYTES) for role in roles}
    key = SigningKey(token_source.token_bytes(KEY_BYTES), signing_timestamp())
    _write_private(root / KEY_FILE_NAME, key.to_bytes())
    _write_private(root / DICTIONARY_NAME, "".join(f"{r}:{p}\n" for r, p in credentials.items()).encode("ascii"))
    for role, password in credentials.items():
        _write_private(root / credential_name(role), f"{role}:{password}\n".encode("ascii"))
    ca, issued = make_fleet_pki(certificate_roles(agent_count), ROUTER_ROLE, names)
    _write_private(root / CA_KEY_NAME, ca.private_key)
    _write_private(root / CA_CERT_NAME, ca.certificate)
    for role, pem in issued.items():
        _write_private(root / private_key_name(role), pem.private_key)
        _write_private(root / certificate_name(role), pem.certificate)
    manifest = {"schema": SCHEMA, "agents": agent_count, "roles": list(roles), "tls_router_names": list(names),
                "created_at": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds")}
    _write_private(root / MANIFEST_NAME, (json.dumps(manifest, indent=2) + "\n").encode("ascii"))
    return FleetSecrets.load(root)


def _is_secret(name: str) -> bool:
    return name in (MANIFEST_NAME, KEY_FILE_NAME, DICTIONARY_NAME) or (
        name.startswith("zenoh-") and name.endswith((".cred", ".pem", ".key")))


def _write_private(path: Path, data: bytes) -> None:
    """Write ``data`` to a new 0600 file and move it over ``path`` (never briefly world-readable)."""
    tmp = path.with_name(f".{path.name}.tmp")
    if tmp.exists():
        tmp.unlink()
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.fchmod(fd, 0o600)
        with os.fdopen(fd, "wb") as file:
            fd = -1
            file.write(data)
            file.flush()
            os.fsync(file.fileno())
    finally:
        if fd >= 0:
            os.close(fd)
    os.replace(tmp, path)
