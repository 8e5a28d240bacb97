"""Write the hexagonal-fleet scenarios (19, 37, 61 agents) on the static layout: ``python scenarios/make_hex_fleets.py``."""

from pathlib import Path

from mass_fleet.config.hexfleet import hex_scenario_yaml

HERE = Path(__file__).parent
base = (HERE / "static_mapf.yaml").read_text()
for rings in (1, 2, 3, 4):
    agents = 1 + 3 * rings * (rings + 1)
    path = HERE / "hex" / f"hex_{agents}.yaml"
    path.write_text(hex_scenario_yaml(base, rings, 5.0 if rings == 1 else 3.0, f"hex_{agents}"))
    print(path)
