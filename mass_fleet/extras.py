"""The optional parts of an install, and the error when one a command needs is missing.

``pip install mass-fleet`` is what a companion computer runs (``mass-fleet agent``): numpy,
pymavlink, Zenoh, YAML, pydantic and click. The extras add the rest: ``sim`` the simulator's
compiled kernels (numba), ``report`` plots, rich terminal output, MCAP logs and PX4 ulogs. Code that uses an
extra's library imports it where it is used, never at module import, so the base install never
loads it; :func:`require` turns a missing one into a message that says which extra to install.
"""

from __future__ import annotations

import importlib
import importlib.util

from mass_fleet.errors import MassFleetError

EXTRAS: dict[str, tuple[str, ...]] = {
    "sim": ("numba",),
    "report": ("matplotlib", "PIL", "rich", "mcap", "pyulog"),
}
"""Each extra and the top-level modules it installs (``PIL`` is pillow)."""


class MissingExtra(MassFleetError, ImportError):
    """A command needs a library that only an extra installs."""

    def __init__(self, what: str, extra: str, module: str, hint: str = "") -> None:
        super().__init__(f"{what} need the {extra} extra ({module} is not installed): "
                         f"pip install 'mass-fleet[{extra}]'{hint}")
        self.extra, self.module = extra, module


def installed(module: str) -> bool:
    """Whether ``module`` can be imported, without importing it (a blocked or absent one: False)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def require(extra: str, what: str, modules: tuple[str, ...] | None = None, hint: str = "") -> None:
    """Import ``modules`` (default: all of the extra's) or raise :class:`MissingExtra`.

    ``what`` names what needs them, plural, e.g. ``"mass-fleet sim plots"``; ``hint`` ends the
    message, e.g. ``", or pass --no-plots"``.
    """
    for module in EXTRAS[extra] if modules is None else modules:
        try:
            importlib.import_module(module)
        except ImportError:
            raise MissingExtra(what, extra, module, hint) from None
