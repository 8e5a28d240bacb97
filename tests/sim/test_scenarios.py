"""The six canonical scenarios, the ablations SCENARIOS.md describes, and fleets of other shapes."""

import pytest

from helpers import SCENARIOS, scenario_text
from mass_fleet.config import load_scenario, parse_scenario
from mass_fleet.config.hexfleet import hex_scenario_yaml
from mass_fleet.sim.simulator import simulate

CANONICAL = ["static_mapf", "static_vapf", "shrink_mapf", "shrink_vapf", "shrink_move_mapf", "shrink_move_vapf"]


def run(name, overrides=()):
    return simulate(load_scenario(SCENARIOS / f"{name}.yaml", overrides)).figures[0]


@pytest.fixture(scope="module")
def canonical():
    return {name: run(name) for name in CANONICAL}


@pytest.mark.parametrize("name", CANONICAL)
def test_that_every_canonical_scenario_reaches_the_source_without_collision(canonical, name):
    f = canonical[name]
    assert f.reached and f.collisions == []
    assert 55.0 < f.seeking_time_s < 70.0  # "seeking times lie near 60 s"
    for o in f.obstacles:
        assert 2.0 < o.leader_min_edge_distance_m < 6.0  # Table 2's size: a few metres
        assert o.fleet_min_edge_distance_m > 0.3


@pytest.mark.parametrize("layout", ["static", "shrink", "shrink_move"])
def test_that_vapf_arrives_a_few_percent_before_mapf(canonical, layout):
    mapf, vapf = canonical[f"{layout}_mapf"].seeking_time_s, canonical[f"{layout}_vapf"].seeking_time_s
    assert 0.0 < (mapf - vapf) / mapf < 0.06


@pytest.mark.parametrize("name", ["shrink_mapf", "shrink_vapf", "shrink_move_mapf", "shrink_move_vapf"])
def test_that_the_gap_layouts_shrink_and_the_zeta_1_ablation_comes_nearer_the_walls(canonical, name):
    shrunk = canonical[name]
    assert shrunk.min_scale == pytest.approx(0.4) and shrunk.first_shrink_t_s is not None
    unshrunk = run(name, ["control.shrink.zeta=1.0"])
    assert unshrunk.min_scale == 1.0
    gap_walls = [0, 1]  # O1 and O2 form the gap
    near_shrunk = min(shrunk.obstacles[k].fleet_min_edge_distance_m for k in gap_walls)
    near_unshrunk = min(unshrunk.obstacles[k].fleet_min_edge_distance_m for k in gap_walls)
    assert near_unshrunk < 0.7 and near_shrunk > 1.0  # about 0.5 m instead of 1.0-1.5 m
    assert near_shrunk / near_unshrunk > 2.0  # "2-3x nearer"


def test_that_without_agent_repulsion_the_blocked_fleet_piles_up_and_with_it_keeps_spacing():
    with_repulsion = run("blocked_route")
    without = run("blocked_route", ["control.agent_repulsion=null"])
    assert without.min_inter_agent_distance_m < 0.3  # two 0.5 m airframes would touch
    assert with_repulsion.min_inter_agent_distance_m > 1.5
    assert with_repulsion.reached and with_repulsion.collisions == []


@pytest.mark.parametrize("rings, spacing", [(2, 3.0), (3, 3.0)])
def test_that_hexagonal_fleets_of_other_sizes_run(rings, spacing):
    scenario = parse_scenario(hex_scenario_yaml(scenario_text("static_mapf"), rings, spacing, f"hex{rings}"))
    f = simulate(scenario).figures[0]
    assert f.agents == 1 + 3 * rings * (rings + 1)
    assert f.reached and f.collisions == []


def test_that_an_arbitrary_connected_graph_runs():
    # seven agents in an irregular formation around the leader (the consensus gradient steers the
    # formation's centroid, so the leader must sit there to capture), and a graph that is no wheel
    text = scenario_text("static_mapf")
    text = text[: text.index("obstacles:")] + "obstacles: []\n" + text[text.index("fleet:"):]
    start = text.index("  formation_m:")
    end = text.index("  start_m: [0.0, 0.0]")
    text = text[:start] + "  formation_m: [[0, 0], [4, 1], [-1, 4], [-4, -1], [1, -4], [3, -3], [-3, 3]]\n" + text[end:]
    text = text.replace(
        "edges: [[1,2],[1,3],[1,4],[1,5],[1,6],[1,7],[2,3],[3,4],[4,5],[5,6],[6,7],[7,2]]",
        "edges: [[1,2],[1,3],[1,4],[1,5],[2,3],[3,4],[4,5],[5,2],[2,6],[6,5],[3,7],[7,4],[6,1],[7,1]]",
    )
    f = simulate(parse_scenario(text)).figures[0]
    assert f.agents == 7 and f.reached


def test_that_a_scenario_that_cannot_arrive_reports_not_reached():
    f = run("static_mapf", ["run.duration_s=20"])
    assert not f.reached and f.seeking_time_s is None and abs(f.duration_s - 20.0) < 1e-9
