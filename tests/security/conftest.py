"""Fixtures for the security suite: a fresh fleet secrets directory per test."""

from __future__ import annotations

from pathlib import Path

import pytest

from mass_fleet.security import FleetSecrets, generate_secrets


@pytest.fixture
def fleet_secrets(tmp_path: Path) -> FleetSecrets:
    """Secrets for three agents (mass-fleet keygen DIR --agents 3)."""
    return generate_secrets(tmp_path / "secrets", 3)
