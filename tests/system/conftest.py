"""Starts the canonical lockstep runs in the background once collection has picked a test that
judges them (background_fleets.py says why that is safe); ends whatever still flies at the end."""

from __future__ import annotations

import pytest


def pytest_collection_finish(session: pytest.Session) -> None:
    if session.config.option.collectonly or not any(
            "canonical_runs" in getattr(item, "fixturenames", ()) for item in session.items):
        return
    from test_fleet import canonical_fleets

    fleets = canonical_fleets(session.config._tmp_path_factory.mktemp("canonical"))  # noqa: SLF001 - pytest's own
    session.config.canonical_fleets = fleets  # type: ignore[attr-defined]
    fleets.start()


def pytest_sessionfinish(session: pytest.Session) -> None:
    fleets = getattr(session.config, "canonical_fleets", None)
    if fleets is not None:
        fleets.stop()
