"""The fleet's TLS certificates: a CA, and one certificate per role issued by it (``cryptography``).

``mass-fleet keygen`` makes them (:func:`make_fleet_pki`); each process checks its own with
:func:`check_identity` before zenoh reads them, so a wrong or damaged file is named here rather
than failing as zenoh's bare "Unable to connect".

What Zenoh 1.10's TLS link (rustls + webpki) needs, and so what is made:

- the CA: a self-signed v3 certificate, ``BasicConstraints(ca, pathlen 0)``, key usage
  ``keyCertSign``/``cRLSign``; it signs nothing but the fleet's own certificates;
- each role's certificate: subject common name = the role (``router``, ``world``,
  ``supervisor``, ``agent-<i>``; the router's access control matches it, ``cert_common_names``),
  ``BasicConstraints(not ca)``, ``digitalSignature``, extended key usage ``clientAuth`` (and
  ``serverAuth`` for the router);
- the router's certificate names every host clients dial it at (subject alternative names:
  IP addresses and DNS names; zenoh's ``verify_name_on_connect`` checks it): always ``127.0.0.1``,
  ``::1`` and ``localhost``, plus each ``--router-address``.

Keys are ECDSA P-256 (PKCS#8 PEM), signatures SHA-256; rustls offers P-256 for TLS 1.3, which
zenoh requires for mutual TLS.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from mass_fleet.addresses import not_one_address
from mass_fleet.security.keyfile import SecretsError

CA_DAYS = 3650
"""The CA's validity."""
ROLE_DAYS = 1825
"""Each role certificate's validity (make new secrets before: ``keygen --force``)."""
BACKDATE = dt.timedelta(hours=1)
"""Certificates start an hour early, so a machine whose clock is a little behind still accepts them."""
LOOPBACK_NAMES = ("127.0.0.1", "::1", "localhost")
"""What the router's certificate always names (``mass-fleet up`` and a ground station's own world dial these)."""
_LABEL = r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
_DNS_RE = re.compile(rf"(?=.{{1,253}}$){_LABEL}(\.{_LABEL})*")


@dataclass(frozen=True)
class Pem:
    """A certificate and its private key, PEM-encoded (what goes in the ``.pem`` and ``.key`` files)."""

    certificate: bytes
    private_key: bytes


def router_names(addresses: Sequence[str]) -> tuple[str, ...]:
    """The router certificate's names: the loopback ones, then ``addresses`` (checked, no repeats).

    Raises :class:`SecretsError` for a name that is neither one IP address nor a DNS name.
    """
    names = list(LOOPBACK_NAMES)
    for raw in addresses:
        name = raw.strip().strip("[]")
        if (why := not_one_address(name)) is not None:
            raise SecretsError(f"--router-address {raw!r} is {why}: give the address clients dial the router at")
        if not _is_ip(name) and _DNS_RE.fullmatch(name) is None:
            raise SecretsError(f"--router-address {raw!r} is neither an IP address nor a DNS name")
        names.append(str(ipaddress.ip_address(name)) if _is_ip(name) else name.lower().rstrip("."))
    return tuple(dict.fromkeys(names))


def make_fleet_pki(roles: Sequence[str], router_role: str, names: Sequence[str],
                   now: dt.datetime | None = None) -> tuple[Pem, dict[str, Pem]]:
    """A new CA, and one certificate per role (``router_role``'s naming ``names``), issued by it."""
    start = (now or dt.datetime.now(dt.timezone.utc)) - BACKDATE
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_id = f"{x509.random_serial_number():x}"[:16]  # tells two fleets' CAs apart in an error message
    ca_name = x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "mass-fleet"),
                         x509.NameAttribute(NameOID.COMMON_NAME, f"mass-fleet fleet CA {ca_id}")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(start)
          .not_valid_after(start + dt.timedelta(days=CA_DAYS))
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(_key_usage(cert_sign=True), critical=True)
          .add_extension(x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key()), critical=False)
          .sign(ca_key, hashes.SHA256()))
    issued = {role: _issue(ca, ca_key, role, start, names if role == router_role else None) for role in roles}
    return Pem(_cert_pem(ca), _key_pem(ca_key)), issued


def _issue(ca: x509.Certificate, ca_key: ec.EllipticCurvePrivateKey, role: str, start: dt.datetime,
           names: Sequence[str] | None) -> Pem:
    key = ec.generate_private_key(ec.SECP256R1())
    usages = [ExtendedKeyUsageOID.CLIENT_AUTH] if names is None else [ExtendedKeyUsageOID.SERVER_AUTH,
                                                                    ExtendedKeyUsageOID.CLIENT_AUTH]
    builder = (x509.CertificateBuilder()
               .subject_name(x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "mass-fleet"),
                                        x509.NameAttribute(NameOID.COMMON_NAME, role)]))
               .issuer_name(ca.subject).public_key(key.public_key()).serial_number(x509.random_serial_number())
               .not_valid_before(start).not_valid_after(start + dt.timedelta(days=ROLE_DAYS))
               .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
               .add_extension(_key_usage(cert_sign=False), critical=True)
               .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
               .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
               .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), critical=False))
    if names is not None:
        builder = builder.add_extension(x509.SubjectAlternativeName(
            [x509.IPAddress(ipaddress.ip_address(n)) if _is_ip(n) else x509.DNSName(n) for n in names]), critical=False)
    return Pem(_cert_pem(builder.sign(ca_key, hashes.SHA256())), _key_pem(key))


def check_identity(ca_file: Path, cert_file: Path, key_file: Path, role: str,
                   now: dt.datetime | None = None) -> x509.Certificate:
    """Raise :class:`SecretsError` (naming the file) unless ``cert_file`` is ``role``'s certificate,
    issued by the CA in ``ca_file``, valid now, and ``key_file`` is its private key; returns it."""
    when = now or dt.datetime.now(dt.timezone.utc)
    ca = read_certificate(ca_file)
    cert = read_certificate(cert_file)
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, InvalidSignature):
        raise SecretsError(f"{cert_file}: not issued by the fleet CA {ca_file} (made by another keygen?)") from None
    for path, one in ((ca_file, ca), (cert_file, cert)):
        if not one.not_valid_before_utc <= when <= one.not_valid_after_utc:
            raise SecretsError(f"{path}: valid {one.not_valid_before_utc:%Y-%m-%d} to "
                               f"{one.not_valid_after_utc:%Y-%m-%d}, not now (make new secrets: mass-fleet keygen --force)")
    common = [a.value for a in cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)]
    if common != [role]:
        raise SecretsError(f"{cert_file}: certificate of {', '.join(map(str, common)) or 'nobody'}, expected {role!r}")
    try:
        key = serialization.load_pem_private_key(_read(key_file), password=None)
    except (ValueError, TypeError):
        raise SecretsError(f"{key_file}: not a PEM private key without a password") from None
    if key.public_key() != cert.public_key():
        raise SecretsError(f"{key_file}: not the private key of {cert_file}")
    return cert


def certificate_names(cert: x509.Certificate) -> tuple[str, ...]:
    """The IP addresses and DNS names a (router) certificate names."""
    try:
        sans = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return ()
    return (*(str(a) for a in sans.get_values_for_type(x509.IPAddress)), *sans.get_values_for_type(x509.DNSName))


def names_host(names: Sequence[str], host: str) -> bool:
    """Whether a certificate naming ``names`` passes the name check for a client dialling ``host``."""
    host = host.strip("[]")
    if _is_ip(host):
        return any(_is_ip(n) and ipaddress.ip_address(n) == ipaddress.ip_address(host) for n in names)
    return host.lower().rstrip(".") in {n.lower() for n in names if not _is_ip(n)}


def read_certificate(path: Path) -> x509.Certificate:
    try:
        return x509.load_pem_x509_certificate(_read(path))
    except ValueError:
        raise SecretsError(f"{path}: not a PEM certificate") from None


def _read(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise SecretsError(f"no TLS file {path}") from None
    except OSError as exc:
        raise SecretsError(f"cannot read {path}: {exc.strerror or exc}") from None


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


def _key_usage(*, cert_sign: bool) -> x509.KeyUsage:
    return x509.KeyUsage(digital_signature=not cert_sign, content_commitment=False, key_encipherment=False,
                         data_encipherment=False, key_agreement=False, key_cert_sign=cert_sign, crl_sign=cert_sign,
                         encipher_only=False, decipher_only=False)


def _cert_pem(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
