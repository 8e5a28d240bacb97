"""Key expressions: one layout, validated fleet and agent ids."""

from __future__ import annotations

import pytest

from mass_fleet.comms import FleetKeys, KeyFormatError


def test_that_every_key_follows_the_documented_layout() -> None:
    # given fleet "demo-1"
    keys = FleetKeys("demo-1")
    # when / then each key reads as DESIGN.md lays it out
    assert keys.state(3) == "mass/demo-1/agent/3/state"
    assert keys.status(3) == "mass/demo-1/agent/3/status"
    assert keys.alive(3) == "mass/demo-1/agent/3/alive"
    assert keys.truth == "mass/demo-1/world/truth"
    assert keys.tick == "mass/demo-1/clock/tick"
    assert keys.all_states == "mass/demo-1/agent/*/state"
    assert keys.all_statuses == "mass/demo-1/agent/*/status"


@pytest.mark.parametrize("fleet", ["", "a/b", "a*", "a b", "fl$", "ä"])
def test_that_a_fleet_id_outside_the_safe_alphabet_is_rejected(fleet: str) -> None:
    # given / when / then a key-breaking fleet id raises with the rule in the message
    with pytest.raises(KeyFormatError, match=r"must match \[A-Za-z0-9_-\]\+"):
        FleetKeys(fleet)


@pytest.mark.parametrize("agent_id", [-1, 65536, True, 1.0])
def test_that_an_agent_id_that_is_not_a_u16_is_rejected(agent_id: object) -> None:
    # given / when / then
    with pytest.raises(KeyFormatError, match=r"must be an integer in \[0, 65535\]"):
        FleetKeys("f").state(agent_id)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("key", "leaf", "expected"),
    [
        ("mass/f/agent/12/state", "state", 12),
        ("mass/f/agent/0/alive", "alive", 0),
        ("mass/f/agent/012/state", "state", None),
        ("mass/f/agent/+1/state", "state", None),
        ("mass/f/agent/99999/state", "state", None),
        ("mass/g/agent/1/state", "state", None),
        ("mass/f/agent/1/status", "state", None),
        ("mass/f/agent//state", "state", None),
    ],
)
def test_that_agent_ids_are_parsed_back_from_keys_strictly(key: str, leaf: str, expected: int | None) -> None:
    # given a key of fleet "f" / when its id is parsed / then only canonical ids come back
    assert FleetKeys("f").agent_id_of(key, leaf) == expected
