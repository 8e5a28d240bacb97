"""Hexagonal formations of any size: a centre agent and rings of a triangular lattice.

Ring ``k`` holds ``6k`` agents, so 1, 2, 3, 4 rings give 7, 19, 37, 61 agents. The graph links
lattice neighbours (every agent has 3 to 6 neighbours, so no gradient stencil degenerates); for one
ring it is the paper's wheel. Agent 1 is the centre; ring 1 starts with the vertex ahead (+x).
"""

from __future__ import annotations

import math


def hex_formation(rings: int, spacing_m: float) -> tuple[list[tuple[float, float]], list[tuple[int, int]]]:
    """Formation offsets (agent 1 first) and 1-based lattice-neighbour edges."""
    cells = [(0, 0)]
    directions = [(1, 0), (0, 1), (-1, 1), (-1, 0), (0, -1), (1, -1)]  # axial coordinates
    for k in range(1, rings + 1):
        q, r = k, 0  # start at the vertex ahead, walk the ring counter-clockwise
        for side in range(6):
            dq, dr = directions[(side + 2) % 6]
            for _ in range(k):
                cells.append((q, r))
                q, r = q + dq, r + dr
    offsets = [(round(spacing_m * (q + r / 2), 6), round(spacing_m * r * math.sqrt(3) / 2, 6)) for q, r in cells]
    index = {c: i for i, c in enumerate(cells)}
    edges = []
    for i, (q, r) in enumerate(cells):
        for dq, dr in directions:
            j = index.get((q + dq, r + dr))
            if j is not None and i < j:
                edges.append((i + 1, j + 1))
    return offsets, edges


def hex_scenario_yaml(base_yaml: str, rings: int, spacing_m: float, name: str) -> str:
    """``base_yaml`` with its formation and graph replaced by a hexagonal fleet of ``rings`` rings."""
    import yaml

    data = yaml.safe_load(base_yaml)
    offsets, edges = hex_formation(rings, spacing_m)
    layout = data["name"]
    data["name"] = name
    data["description"] = f"{len(offsets)}-agent hexagonal fleet ({rings} rings, {spacing_m:g} m spacing) on {layout}'s layout"
    data["fleet"]["formation_m"] = [list(o) for o in offsets]
    data["fleet"]["edges"] = [list(e) for e in edges]
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120)
