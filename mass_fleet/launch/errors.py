"""Errors of the fleet launcher, all rooted in :class:`mass_fleet.errors.MassFleetError`."""

from __future__ import annotations

from collections.abc import Sequence

from mass_fleet.errors import MassFleetError


class LaunchError(MassFleetError):
    """The supervisor could not start, watch or stop a fleet."""


class PortAllocationError(LaunchError):
    """No free port (or block of ports) could be found on 127.0.0.1."""


class ChildError(LaunchError):
    """A child process misbehaved; ``name`` is the child and ``last_lines`` the end of its log."""

    def __init__(self, name: str, message: str, last_lines: Sequence[str] = ()) -> None:
        super().__init__(f"{name}: {message}")
        self.name = name
        self.last_lines = list(last_lines)


class ReadinessTimeout(ChildError):
    """A child did not print its readiness line within the timeout."""


class ChildExited(ChildError):
    """A child exited while we were still waiting for something from it."""

    def __init__(self, name: str, exit_code: int, last_lines: Sequence[str] = ()) -> None:
        super().__init__(name, f"exited with code {exit_code}", last_lines)
        self.exit_code = exit_code
