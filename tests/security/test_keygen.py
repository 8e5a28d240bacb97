"""`mass-fleet keygen`, FleetSecrets.load and load_secrets: the files, their modes, PX4's key format, clear errors."""

from __future__ import annotations

import json
import os
import stat
import struct
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from mass_fleet.cli import main
from mass_fleet.security import FleetSecrets, SecretsError, generate_secrets, load_secrets
from mass_fleet.security.keyfile import signing_timestamp

ROLES = ["agent-1", "agent-2", "world", "supervisor"]


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_that_keygen_writes_every_secret_owner_only(tmp_path: Path) -> None:
    # given an empty place for the secrets
    target = tmp_path / "secrets"
    # when `mass-fleet keygen DIR --agents 2` runs
    result = CliRunner().invoke(main, ["keygen", str(target), "--agents", "2"])
    # then it succeeds and writes the manifest, the key, the router dictionary and one credential per role,
    # and the fleet CA with one certificate and key per role and the router
    assert result.exit_code == 0, result.output
    names = sorted(p.name for p in target.iterdir())
    assert names == sorted(["fleet-secrets.json", "mavlink-signing-key.bin", "zenoh-users.txt",
                            *(f"zenoh-{role}.cred" for role in ROLES), "zenoh-ca.pem", "zenoh-ca.key",
                            *(f"zenoh-{role}.{ext}" for role in [*ROLES, "router"] for ext in ("pem", "key"))])
    # and every file is 0600 in a 0700 directory
    assert _mode(target) == 0o700
    assert {name: _mode(target / name) for name in names} == {name: 0o600 for name in names}
    # and the dictionary has one user:password line per role, matching each role's own file
    lines = (target / "zenoh-users.txt").read_text().splitlines()
    assert [line.split(":")[0] for line in lines] == ROLES
    for line in lines:
        assert (target / f"zenoh-{line.split(':')[0]}.cred").read_text() == line + "\n"
    assert len({line.split(":")[1] for line in lines}) == len(ROLES)
    assert json.loads((target / "fleet-secrets.json").read_text())["agents"] == 2


def test_that_the_signing_key_is_in_px4_key_file_format(tmp_path: Path) -> None:
    # given a fresh key
    before = signing_timestamp()
    secrets = generate_secrets(tmp_path / "s", 1)
    # when the file is read as PX4 reads it (32-byte key, then uint64 little-endian timestamp)
    data = secrets.signing_key_file.read_bytes()
    key, timestamp = data[:32], struct.unpack("<Q", data[32:])[0]
    # then it is 40 bytes, the key is random, and the timestamp is now in 10 us units since 2015
    assert len(data) == 40
    assert key == secrets.signing_key().key and any(key)
    assert before <= timestamp <= signing_timestamp()
    assert abs(timestamp / 1e5 + 1_420_070_400 - time.time()) < 60
    assert generate_secrets(tmp_path / "t", 1).signing_key().key != key


def test_that_keygen_refuses_to_overwrite_existing_secrets_unless_forced(tmp_path: Path) -> None:
    # given secrets already made
    target = tmp_path / "s"
    first = generate_secrets(target, 2)
    # when keygen runs again without --force
    result = CliRunner().invoke(main, ["keygen", str(target), "--agents", "3"])
    # then it refuses, names what is there, and the key is unchanged
    assert result.exit_code == 1
    assert "refusing to overwrite" in result.output and "mavlink-signing-key.bin" in result.output
    assert FleetSecrets.load(target).signing_key() == first.signing_key()
    # and with --force it makes new ones (no credential file of the old set is left behind)
    result = CliRunner().invoke(main, ["keygen", str(target), "--agents", "1", "--force"])
    assert result.exit_code == 0, result.output
    again = FleetSecrets.load(target)
    assert again.signing_key() != first.signing_key() and again.agent_count == 1
    assert not (target / "zenoh-agent-2.cred").exists()


@pytest.mark.parametrize(("damage", "message"), [
    (lambda d: (d / "fleet-secrets.json").unlink(), "is not a fleet secrets directory (no fleet-secrets.json)"),
    (lambda d: (d / "fleet-secrets.json").write_text("{"), "fleet-secrets.json: not JSON"),
    (lambda d: (d / "mavlink-signing-key.bin").write_bytes(bytes(range(1, 33))),
     "mavlink-signing-key.bin has 32 bytes; PX4's key file has 40"),
    (lambda d: (d / "mavlink-signing-key.bin").write_bytes(bytes(40)), "holds an all-zero key"),
    (lambda d: (d / "zenoh-world.cred").write_text("world\n"), "zenoh-world.cred: expected user:password"),
    (lambda d: (d / "zenoh-world.cred").write_text("agent-1:abc\n"), "holds user 'agent-1', expected 'world'"),
    (lambda d: (d / "zenoh-world.cred").write_text("world:other\n"), "password differs from"),
    (lambda d: (d / "zenoh-users.txt").write_text("world:x\n"), "zenoh-users.txt: no entry for agent-1"),
])
def test_that_the_loader_names_the_file_and_the_problem(fleet_secrets: FleetSecrets, damage, message: str) -> None:  # noqa: ANN001
    # given a secrets directory with one file damaged
    damage(fleet_secrets.directory)
    # when it is loaded
    with pytest.raises(SecretsError) as caught:
        FleetSecrets.load(fleet_secrets.directory)
    # then the error says which file and what is wrong
    assert message in str(caught.value)
    assert str(fleet_secrets.directory) in str(caught.value)


def test_that_missing_parts_fail_only_when_asked_for(fleet_secrets: FleetSecrets) -> None:
    # given a companion's copy: manifest, key and its own credentials only
    d = fleet_secrets.directory
    for name in ("zenoh-users.txt", "zenoh-world.cred", "zenoh-agent-2.cred"):
        (d / name).unlink()
    # when it is loaded
    secrets = FleetSecrets.load(d)
    # then what is there is usable, and what is not raises a clear error
    assert secrets.agent_credentials(1).user == "agent-1"
    assert len(secrets.signing_key().key) == 32
    with pytest.raises(SecretsError, match=r"no Zenoh credentials for agent-2: .*zenoh-agent-2.cred is missing"):
        secrets.agent_credentials(2)
    with pytest.raises(SecretsError, match=r"has no role 'agent-9' \(it was made for 3 agents"):
        secrets.agent_credentials(9)
    with pytest.raises(SecretsError, match="no Zenoh router dictionary"):
        secrets.router_access()
    with pytest.raises(SecretsError, match="was made for 3 agents; this fleet has 7"):
        secrets.require_agents(7)
    with pytest.raises(SecretsError, match="does not exist"):
        FleetSecrets.load(d / "nowhere")


def test_that_loose_permissions_give_a_warning_not_an_error(fleet_secrets: FleetSecrets) -> None:
    # given the key file made readable by everyone
    key_file = fleet_secrets.signing_key_file
    os.chmod(key_file, 0o644)
    # when the secrets are loaded
    secrets = FleetSecrets.load(fleet_secrets.directory)
    # then they load, with one warning naming the file, its mode and the fix
    assert secrets.warnings == (f"{key_file} is accessible by group or others (mode 0644); run chmod 600 {key_file}",)
    assert secrets.signing_key() == fleet_secrets.signing_key()


def test_that_the_secrets_never_print_a_password(fleet_secrets: FleetSecrets) -> None:
    # given loaded credentials
    auth = fleet_secrets.credentials("world")
    # when they are printed
    text = f"{fleet_secrets!r} {auth!r} {fleet_secrets.signing_key()!r}"
    # then no password or key byte appears
    assert auth.password not in text
    assert fleet_secrets.signing_key().key.hex() not in text and "key=" not in text


def test_that_load_secrets_checks_what_a_whole_fleet_needs_before_anything_starts(fleet_secrets: FleetSecrets) -> None:
    # given no directory, then no secrets (an unsigned, unauthenticated fleet)
    assert load_secrets(None, fleet_agents=3) is None
    d = fleet_secrets.directory
    # given a full set, then a fleet of up to its agent count on its own router or an outside one loads
    assert load_secrets(d, fleet_agents=3).agent_count == 3  # type: ignore[union-attr]
    assert load_secrets(d, fleet_agents=2, own_router=False) is not None
    with pytest.raises(SecretsError, match="was made for 3 agents; this fleet has 4"):
        load_secrets(d, fleet_agents=4)
    # given a set without what only the supervisor on an outside router needs
    (d / "zenoh-supervisor.cred").unlink()
    # then a companion's load is fine, the fleet's on its own router too, on an outside one not
    assert load_secrets(d) is not None and load_secrets(d, fleet_agents=3) is not None
    with pytest.raises(SecretsError, match="no Zenoh credentials for supervisor"):
        load_secrets(d, fleet_agents=3, own_router=False)
    # and without the world's, no fleet loads
    (d / "zenoh-world.cred").unlink()
    with pytest.raises(SecretsError, match="no Zenoh credentials for world"):
        load_secrets(d, fleet_agents=3)


def test_that_load_secrets_hands_each_permission_warning_on(fleet_secrets: FleetSecrets) -> None:
    # given the key file made readable by everyone
    os.chmod(fleet_secrets.signing_key_file, 0o644)
    said: list[str] = []
    # when loaded with a warning sink, then it gets the warning
    load_secrets(fleet_secrets.directory, warn=said.append)
    assert said == [f"{fleet_secrets.signing_key_file} is accessible by group or others (mode 0644); "
                    f"run chmod 600 {fleet_secrets.signing_key_file}"]
