"""``python -m mass_fleet``: the same as the ``mass-fleet`` command."""

from mass_fleet.cli import main

main()
