"""Starts the canonical lockstep runs in the background once collection has picked a test that
judges them (background_fleets.py says why that is safe), and puts those tests last; ends every
fleet still flying at the end."""

from __future__ import annotations

import pytest

from fleet_checks import stop_all


def _judges_canonical_runs(item: pytest.Item) -> bool:
    return "canonical_runs" in getattr(item, "fixturenames", ())


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # last, so that the runs (at nice 19, on what the foreground leaves) have the whole suite to fly in
    items.sort(key=_judges_canonical_runs)


def pytest_collection_finish(session: pytest.Session) -> None:
    if session.config.option.collectonly or not any(_judges_canonical_runs(item) for item in session.items):
        return
    from test_fleet import canonical_fleets

    fleets = canonical_fleets(session.config._tmp_path_factory.mktemp("canonical"))  # noqa: SLF001 - pytest's own
    session.config.canonical_fleets = fleets  # type: ignore[attr-defined]
    fleets.start()


def pytest_sessionfinish(session: pytest.Session) -> None:
    stop_all()  # the fleets of background tests too (tests/background_tests.py), before tests/conftest.py waits for them
    fleets = getattr(session.config, "canonical_fleets", None)
    if fleets is not None:
        fleets.stop()
