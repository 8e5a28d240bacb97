"""An agent's phase as others see it (the u8 ``phase`` of its state and status on the bus)."""

from __future__ import annotations

import enum


class AgentPhase(enum.IntEnum):
    STARTING = 0
    CONNECT = 1
    CONFIGURE = 2
    STREAM = 3
    OFFBOARD = 4
    ARM = 5
    TAKEOFF = 6
    CLIMB = 7
    GOTO = 8
    READY = 9
    """At its start position, holding, waiting for release."""
    RUN = 10
    """Flying the law."""
    HOLD = 11
    LAND = 12
    DONE = 13
    """Landed and disarmed; the process is about to exit."""
    FAILED = 14

    @classmethod
    def named(cls, name: str) -> AgentPhase:
        return cls[name.upper()]

    @property
    def label(self) -> str:
        return self.name.lower()
