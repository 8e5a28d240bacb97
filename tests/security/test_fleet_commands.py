"""What `mass-fleet up --secrets DIR` passes to its children."""

from __future__ import annotations

from pathlib import Path

from mass_fleet.launch.plan import FleetCommands, FleetPlan


def _plan(tmp_path: Path, secrets_dir: Path | None) -> FleetPlan:
    return FleetPlan(fleet="f1", zenoh_endpoint="tcp/127.0.0.1:27447", clock="lockstep",
                     scenario_path=tmp_path / "s.yaml", overrides=(), agent_count=2,
                     spawns_m=((0.0, 0.0), (3.0, -4.0)), api_base_port=20000, out_dir=tmp_path,
                     secrets_dir=secrets_dir)


def test_that_secrets_reach_every_child(tmp_path: Path) -> None:
    # given a plan with a secrets directory
    secrets = tmp_path / "secrets"
    plan = _plan(tmp_path, secrets)
    commands = FleetCommands()
    # when the children's command lines are built
    sim, world, agent = commands.sim_vehicles(plan), commands.world(plan, "127.0.0.1:1"), commands.agent(plan, 2)
    # then the vehicles get the PX4 key file, the world and the agents the directory
    assert sim[-2:] == ["--signing-key", str(secrets / "mavlink-signing-key.bin")]
    assert world[-2:] == ["--secrets", str(secrets)] and agent[-2:] == ["--secrets", str(secrets)]


def test_that_without_secrets_the_command_lines_are_as_before(tmp_path: Path) -> None:
    # given a plan without secrets
    plan = _plan(tmp_path, None)
    commands = FleetCommands()
    # when the command lines are built
    argv = [*commands.sim_vehicles(plan), *commands.world(plan, "127.0.0.1:1"), *commands.agent(plan, 1)]
    # then no security option appears
    assert "--secrets" not in argv and "--signing-key" not in argv
