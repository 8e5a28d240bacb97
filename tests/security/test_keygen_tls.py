"""`mass-fleet keygen`'s TLS part: a fleet CA and one certificate per role, what zenoh's TLS link
checks (chain, key, names, usages), and the loader's clear errors for a damaged or foreign file."""

from __future__ import annotations

import datetime as dt
import shutil
import stat
from pathlib import Path

import pytest
from click.testing import CliRunner
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from mass_fleet.cli import main
from mass_fleet.security import FleetSecrets, SecretsError, generate_secrets
from mass_fleet.security.tls import certificate_names, check_identity, read_certificate

ROLES = ["agent-1", "agent-2", "agent-3", "world", "supervisor", "router"]


def _cert(directory: Path, role: str) -> x509.Certificate:
    return read_certificate(directory / f"zenoh-{role}.pem")


def test_that_every_role_certificate_is_issued_by_the_fleet_ca_and_names_its_role(fleet_secrets: FleetSecrets) -> None:
    # given keygen's secrets for three agents
    d = fleet_secrets.directory
    ca = read_certificate(d / "zenoh-ca.pem")
    # then the CA is a CA that may sign only end certificates
    constraints = ca.extensions.get_extension_for_class(x509.BasicConstraints).value
    assert constraints.ca and constraints.path_length == 0
    assert ca.extensions.get_extension_for_class(x509.KeyUsage).value.key_cert_sign
    for role in ROLES:
        cert = _cert(d, role)
        # and each role's certificate verifies against it (raises otherwise), is no CA, and is its role's
        cert.verify_directly_issued_by(ca)
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        assert [a.value for a in cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)] == [role]
        assert isinstance(cert.public_key(), ec.EllipticCurvePublicKey) and cert.public_key().curve.name == "secp256r1"
        usages = list(cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value)
        assert usages == ([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH] if role == "router"
                          else [ExtendedKeyUsageOID.CLIENT_AUTH])
        # and its key is its own (check_identity raises for a mismatch), valid from before now for years
        check_identity(d / "zenoh-ca.pem", d / f"zenoh-{role}.pem", d / f"zenoh-{role}.key", role)
        now = dt.datetime.now(dt.timezone.utc)
        assert cert.not_valid_before_utc < now and cert.not_valid_after_utc - now > dt.timedelta(days=4 * 365)
    # and every certificate's serial differs
    assert len({_cert(d, role).serial_number for role in ROLES} | {ca.serial_number}) == len(ROLES) + 1


def test_that_the_router_certificate_names_loopback_and_each_router_address(tmp_path: Path) -> None:
    # when keygen is told where clients dial the router (a name and a loopback address, in any spelling)
    result = CliRunner().invoke(main, ["keygen", str(tmp_path / "s"), "--agents", "1",
                                       "--router-address", "Ground-Station.local", "--router-address", "127.0.0.2",
                                       "--router-address", "127.0.0.1"])
    # then its certificate names 127.0.0.1, ::1, localhost and those, once each, and the manifest says so
    assert result.exit_code == 0, result.output
    names = certificate_names(_cert(tmp_path / "s", "router"))
    assert sorted(names) == sorted(["127.0.0.1", "::1", "localhost", "ground-station.local", "127.0.0.2"])
    assert FleetSecrets.load(tmp_path / "s").router_names == ("127.0.0.1", "::1", "localhost", "ground-station.local",
                                                               "127.0.0.2")
    assert "named 127.0.0.1, ::1, localhost, ground-station.local, 127.0.0.2" in result.output
    # and no other role's certificate names a host
    assert certificate_names(_cert(tmp_path / "s", "agent-1")) == ()


@pytest.mark.parametrize(("address", "message"), [
    ("0.0.0.0", "--router-address '0.0.0.0' is a wildcard address (every interface)"),
    ("224.0.0.1", "--router-address '224.0.0.1' is a multicast or broadcast address"),
    ("bad name!", "--router-address 'bad name!' is neither an IP address nor a DNS name"),
])
def test_that_keygen_refuses_a_router_address_that_is_not_one_host(tmp_path: Path, address: str, message: str) -> None:
    result = CliRunner().invoke(main, ["keygen", str(tmp_path / "s"), "--router-address", address])
    assert result.exit_code == 1 and f"mass-fleet: {message}" in result.output
    assert "Traceback" not in result.output and not (tmp_path / "s").exists()


def test_that_every_tls_file_is_owner_only_and_keygen_will_not_overwrite_them(tmp_path: Path) -> None:
    # given secrets made, then the TLS files alone left (as on a router host)
    target = tmp_path / "s"
    generate_secrets(target, 1)
    assert all(stat.S_IMODE((target / f"zenoh-{n}").stat().st_mode) == 0o600
               for n in ("ca.pem", "ca.key", "router.pem", "router.key", "agent-1.pem", "agent-1.key"))
    ca_before = (target / "zenoh-ca.pem").read_bytes()
    for path in target.iterdir():
        if path.suffix not in (".pem", ".key"):
            path.unlink()
    # when keygen runs again without --force, then it refuses, naming them, and changes nothing
    result = CliRunner().invoke(main, ["keygen", str(target), "--agents", "1"])
    assert result.exit_code == 1 and "refusing to overwrite" in result.output and "zenoh-ca.key" in result.output
    assert (target / "zenoh-ca.pem").read_bytes() == ca_before
    # and with --force a new CA replaces it, and no certificate of the old fleet's extra agents is left
    generate_secrets(target, 2, force=True)
    generate_secrets(target, 1, force=True)
    assert (target / "zenoh-ca.pem").read_bytes() != ca_before and not (target / "zenoh-agent-2.pem").exists()


def test_that_the_loader_names_a_foreign_or_mismatched_certificate(fleet_secrets: FleetSecrets, tmp_path: Path) -> None:
    d = fleet_secrets.directory
    other = generate_secrets(tmp_path / "other", 3).directory
    # given agent 1's certificate from another keygen (another CA)
    shutil.copy(other / "zenoh-agent-1.pem", d / "zenoh-agent-1.pem")
    with pytest.raises(SecretsError, match=r"zenoh-agent-1.pem: not issued by the fleet CA .*zenoh-ca.pem"):
        FleetSecrets.load(d).zenoh_tls("agent-1")
    # given agent 2's key beside its own certificate from this fleet
    shutil.copy(d / "zenoh-agent-3.key", d / "zenoh-agent-2.key")
    with pytest.raises(SecretsError, match=r"zenoh-agent-2.key: not the private key of .*zenoh-agent-2.pem"):
        FleetSecrets.load(d).zenoh_tls("agent-2")
    # given world's certificate in the supervisor's place
    shutil.copy(d / "zenoh-world.pem", d / "zenoh-supervisor.pem")
    with pytest.raises(SecretsError, match=r"zenoh-supervisor.pem: certificate of world, expected 'supervisor'"):
        FleetSecrets.load(d).zenoh_tls("supervisor")
    # given a damaged file and a missing one
    (d / "zenoh-world.pem").write_text("not a certificate\n")
    with pytest.raises(SecretsError, match=r"zenoh-world.pem: not a PEM certificate"):
        FleetSecrets.load(d).zenoh_tls("world")
    (d / "zenoh-router.key").unlink()
    with pytest.raises(SecretsError, match=r"no TLS file .*zenoh-router.key"):
        FleetSecrets.load(d).zenoh_tls("router")
    # and a whole fleet's check (mass-fleet up) fails on the first of them (the world's) before anything starts
    with pytest.raises(SecretsError, match="zenoh-world.pem: not a PEM certificate"):
        FleetSecrets.load(d).require_fleet(3)


def test_that_an_expired_certificate_is_named_with_its_dates(fleet_secrets: FleetSecrets) -> None:
    d = fleet_secrets.directory
    later = dt.datetime.now(dt.timezone.utc) + dt.timedelta(days=6 * 365)
    with pytest.raises(SecretsError, match=r"zenoh-agent-1.pem: valid \d{4}-\d\d-\d\d to \d{4}-\d\d-\d\d, not now"):
        check_identity(d / "zenoh-ca.pem", d / "zenoh-agent-1.pem", d / "zenoh-agent-1.key", "agent-1", now=later)


def test_that_the_router_needs_a_certificate_naming_where_it_listens(fleet_secrets: FleetSecrets) -> None:
    # given the router's certificate (loopback names only)
    # then it serves 127.0.0.1, [::1] and localhost, and refuses another address, saying how to fix it
    assert fleet_secrets.router_tls(("127.0.0.1", "[::1]", "LOCALHOST")).certificate.endswith("zenoh-router.pem")
    with pytest.raises(SecretsError, match=r"names 127.0.0.1, ::1, localhost, not 127.0.0.2: clients dialling .* "
                                           r"--router-address 127.0.0.2 --force"):
        fleet_secrets.router_tls(("127.0.0.2",))


def test_that_secrets_made_before_tls_still_load_and_say_so_when_tls_is_asked_for(fleet_secrets: FleetSecrets) -> None:
    # given a directory without the TLS files (an older keygen's)
    d = fleet_secrets.directory
    for path in d.iterdir():
        if path.suffix in (".pem", ".key"):
            path.unlink()
    secrets = FleetSecrets.load(d)
    # then the rest works, a whole fleet over tcp/ loads, and asking for TLS names the missing CA
    assert not secrets.has_tls and secrets.agent_credentials(1).user == "agent-1"
    secrets.require_fleet(3)
    with pytest.raises(SecretsError, match=r"no fleet CA .*zenoh-ca.pem: these secrets have no TLS certificates"):
        secrets.zenoh_tls("agent-1")
