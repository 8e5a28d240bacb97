"""Zenoh over TLS with client certificates (mutual TLS): what a session's ``transport/link/tls`` holds.

Zenoh 1.10's TLS link (``io/zenoh-links/zenoh-link-tls``, rustls) reads, for every ``tls/`` endpoint:

- ``root_ca_certificate``: the CA a router checks client certificates against; a client checks the
  router's certificate against it *and* the Mozilla web roots zenoh bundles (webpki-roots);
- ``listen_certificate`` / ``listen_private_key``: the router's own identity;
- ``connect_certificate`` / ``connect_private_key``: a client's identity, sent only with ``enable_mtls``;
- ``enable_mtls``: on a router, refuse any client without a certificate issued by the root CA
  (TLS 1.3 only); on a client, present its certificate;
- ``verify_name_on_connect`` (default true): the client checks that the router's certificate names
  the host it dialled (an IP address SAN for ``tls/ADDRESS:PORT``, a DNS SAN for ``tls/name:PORT``).

:class:`ZenohTls` is one process's files; :func:`tls_settings` is what ``ZenohEndpoint.to_config``
puts in the config (every one of :data:`TLS_KEYS`, always mutual and name-checked), and the config
file rules refuse a file that sets any of them or their ``_base64`` twins. Zenoh's own error for
a refused handshake is only "Unable to connect to any of [...]"; :func:`diagnose` redoes the
handshake with Python's ``ssl`` on the same files and says which side refused what.
"""

from __future__ import annotations

import re
import socket
import ssl
from dataclasses import dataclass
from pathlib import Path

from mass_fleet.comms.errors import EndpointError

TLS_PREFIX = "transport/link/tls/"
TLS_KEYS = ("root_ca_certificate", "listen_certificate", "listen_private_key", "connect_certificate",
            "connect_private_key", "enable_mtls", "verify_name_on_connect")
"""The keys of ``transport/link/tls`` that mass-fleet sets (and a config file may not)."""
TLS_BASE64_KEYS = tuple(f"{key}_base64" for key in TLS_KEYS if key.endswith(("certificate", "private_key")))
"""Their inline twins: zenoh refuses a config that has both a file and its ``_base64`` form."""
DIAGNOSE_TIMEOUT_S = 3.0
"""Connecting and the handshake (a LAN or loopback does them in milliseconds)."""
ACCEPTED_AFTER_S = 1.0
"""How long a router that accepted the certificate stays silent before the diagnosis says so."""
_HOST_PORT_RE = re.compile(r"tls/(?P<host>\[[0-9a-fA-F:]+\]|[A-Za-z0-9.\-]+):(?P<port>[0-9]{1,5})")


@dataclass(frozen=True, slots=True)
class ZenohTls:
    """One process's TLS identity on the fleet network: the fleet CA and its own certificate and key (PEM)."""

    root_ca_certificate: str
    """The fleet CA's certificate: every certificate of the fleet is issued by it."""
    certificate: str
    """This process's certificate (issued by the CA; a router's names its addresses)."""
    private_key: str
    """This process's private key (PKCS#8 PEM)."""

    def __post_init__(self) -> None:
        for name in ("root_ca_certificate", "certificate", "private_key"):
            path = getattr(self, name)
            if not Path(path).is_file():
                raise EndpointError(f"zenoh TLS {name.replace('_', ' ')} file {path} does not exist")
            object.__setattr__(self, name, str(path))


def is_tls(endpoint: str) -> bool:
    """True for a ``tls/HOST:PORT`` endpoint."""
    return endpoint.startswith("tls/")


def tls_settings(tls: ZenohTls) -> dict[str, object]:
    """``transport/link/tls/<key>`` values for ``tls``: mutual TLS, the router's name checked.

    The same identity serves both directions (a router listens with it, a client connects with it),
    so one dict fits every mode.
    """
    return {
        "root_ca_certificate": tls.root_ca_certificate,
        "listen_certificate": tls.certificate, "listen_private_key": tls.private_key,
        "connect_certificate": tls.certificate, "connect_private_key": tls.private_key,
        "enable_mtls": True, "verify_name_on_connect": True,
    }


def diagnose(endpoint: str, tls: ZenohTls, timeout_s: float = DIAGNOSE_TIMEOUT_S) -> str:
    """Why a TLS session to the router at ``endpoint`` may have failed: one phrase, never raises.

    Python's ``ssl`` does the handshake zenoh did, with the same CA, certificate and key. In TLS
    1.3 a server's refusal of the client's certificate arrives after the client's side of the
    handshake is done, so it reads once: a router that accepted the certificate sends nothing (it
    waits for zenoh's first message), and the read times out.
    """
    match = _HOST_PORT_RE.fullmatch(endpoint)
    if match is None:
        return f"{endpoint} is not a tls/HOST:PORT endpoint"
    host, port = match["host"].strip("[]"), int(match["port"])
    try:
        context = ssl.create_default_context(ssl.Purpose.SERVER_AUTH, cafile=tls.root_ca_certificate)
        context.minimum_version = ssl.TLSVersion.TLSv1_3
        context.load_cert_chain(tls.certificate, tls.private_key)
    except (ssl.SSLError, OSError) as exc:
        return f"this process's TLS files are unusable ({_reason(exc)}: {tls.certificate}, {tls.private_key})"
    try:
        with socket.create_connection((host, port), timeout=timeout_s) as raw, \
                context.wrap_socket(raw, server_hostname=host) as conn:
            conn.settimeout(ACCEPTED_AFTER_S)
            conn.recv(1)
    except ssl.SSLCertVerificationError as exc:
        return (f"the router's certificate failed this client's check against {tls.root_ca_certificate}: "
                f"{exc.verify_message}")
    except ssl.SSLError as exc:
        return f"the router refused this client's certificate {tls.certificate} ({_reason(exc)})"
    except TimeoutError:
        return ("both sides accepted each other's certificates, so the router refused the session after TLS "
                "(user/password?)")
    except OSError as exc:
        return f"no TLS router answers at {host}:{port} ({exc.strerror or exc})"
    return "both sides accepted each other's certificates, then the router closed the connection"


def _reason(exc: BaseException) -> str:
    reason = getattr(exc, "reason", None)
    return str(reason).lower().replace("_", " ") if reason else " ".join(str(exc).split())
