"""Scenario files: typed models and the validating loader."""

from mass_fleet.config.loader import load_scenario, parse_scenario
from mass_fleet.config.models import Scenario

__all__ = ["Scenario", "load_scenario", "parse_scenario"]
