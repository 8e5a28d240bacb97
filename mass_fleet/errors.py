"""One root for every error mass-fleet raises on purpose, so callers can catch ours and only ours."""

from __future__ import annotations


class MassFleetError(Exception):
    """Base of all mass-fleet errors."""


class ConfigError(MassFleetError, ValueError):
    """A scenario file (or a --set override) is not a valid scenario.

    ``problems`` holds one ``file:line: field.path: message`` string per problem found, so the
    command line can print all of them at once instead of making the user fix one at a time.
    """

    def __init__(self, problems: list[str]) -> None:
        super().__init__("\n".join(problems))
        self.problems = list(problems)
