"""Every Zenoh key expression the fleet uses, built in one place from a validated fleet id.

Layout (``<fleet>`` matches ``[A-Za-z0-9_-]+``, ``<id>`` is a decimal agent id, no leading zeros)::

    mass/<fleet>/agent/<id>/state    AgentState, once per control tick
    mass/<fleet>/agent/<id>/status   AgentStatus, low rate
    mass/<fleet>/agent/<id>/alive    liveliness token of the agent's endpoint
    mass/<fleet>/world/truth         WorldTruth
    mass/<fleet>/clock/tick          ClockTick (lockstep only)

Fleets are isolated by prefix: two fleets on one router never match each other's keys.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from mass_fleet.comms.errors import KeyFormatError

ROOT = "mass"
MAX_AGENT_ID = 0xFFFF
"""Agent ids travel as u16 on the wire."""

_FLEET_RE = re.compile(r"[A-Za-z0-9_-]+")
_ID_RE = re.compile(r"0|[1-9][0-9]{0,4}")


def validate_fleet(fleet: str) -> str:
    """Return ``fleet`` if it can be a key chunk, else raise :class:`KeyFormatError`."""
    if not isinstance(fleet, str) or _FLEET_RE.fullmatch(fleet) is None:
        raise KeyFormatError(f"fleet id {fleet!r} must match [A-Za-z0-9_-]+")
    return fleet


def validate_agent_id(agent_id: int) -> int:
    """Return ``agent_id`` if it is an int in [0, 65535], else raise :class:`KeyFormatError`."""
    if isinstance(agent_id, bool) or not isinstance(agent_id, int) or not 0 <= agent_id <= MAX_AGENT_ID:
        raise KeyFormatError(f"agent id {agent_id!r} must be an integer in [0, {MAX_AGENT_ID}]")
    return agent_id


@dataclass(frozen=True, slots=True)
class FleetKeys:
    """Key expressions of one fleet; construct with a fleet id, which is validated."""

    fleet: str

    def __post_init__(self) -> None:
        validate_fleet(self.fleet)

    @property
    def prefix(self) -> str:
        """``mass/<fleet>``."""
        return f"{ROOT}/{self.fleet}"

    def state(self, agent_id: int) -> str:
        """``mass/<fleet>/agent/<id>/state``."""
        return f"{self.prefix}/agent/{validate_agent_id(agent_id)}/state"

    def status(self, agent_id: int) -> str:
        """``mass/<fleet>/agent/<id>/status``."""
        return f"{self.prefix}/agent/{validate_agent_id(agent_id)}/status"

    def alive(self, agent_id: int) -> str:
        """``mass/<fleet>/agent/<id>/alive`` (a liveliness token, not a data key)."""
        return f"{self.prefix}/agent/{validate_agent_id(agent_id)}/alive"

    @property
    def truth(self) -> str:
        """``mass/<fleet>/world/truth``."""
        return f"{self.prefix}/world/truth"

    @property
    def tick(self) -> str:
        """``mass/<fleet>/clock/tick``."""
        return f"{self.prefix}/clock/tick"

    @property
    def all_states(self) -> str:
        """``mass/<fleet>/agent/*/state``: the supervisor's wildcard."""
        return f"{self.prefix}/agent/*/state"

    @property
    def all_statuses(self) -> str:
        """``mass/<fleet>/agent/*/status``: the supervisor's wildcard."""
        return f"{self.prefix}/agent/*/status"

    @property
    def all_alive(self) -> str:
        """``mass/<fleet>/agent/*/alive``: liveliness of every agent."""
        return f"{self.prefix}/agent/*/alive"

    def agent_id_of(self, key: str, leaf: str) -> int | None:
        """The agent id in ``mass/<fleet>/agent/<id>/<leaf>``, or None if ``key`` is not one."""
        head = f"{self.prefix}/agent/"
        tail = f"/{leaf}"
        if not (key.startswith(head) and key.endswith(tail)):
            return None
        chunk = key[len(head) : len(key) - len(tail)]
        if _ID_RE.fullmatch(chunk) is None:
            return None
        value = int(chunk)
        return value if value <= MAX_AGENT_ID else None
