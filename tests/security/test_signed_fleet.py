"""`mass-fleet up --secrets DIR`: the whole fleet with signed MAVLink and authenticated Zenoh."""

from __future__ import annotations

import io
import json
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from rich.console import Console

from helpers import REPO
from mass_fleet.comms.zenoh_config import free_tcp_endpoint
from mass_fleet.config import build, load_scenario
from mass_fleet.launch.supervisor import FleetOptions, run_fleet
from mass_fleet.security import FleetSecrets
from mass_fleet.report.fleet_result import write_fleet_outputs
from security_helpers import RouterProcess

pytestmark = pytest.mark.slow
SCENARIO = REPO / "tests" / "launch" / "two_agents.yaml"


def _companion_frames(tlog: Path) -> tuple[int, int]:
    """(signed, unsigned) frames from the companion (compid 191) the vehicle logged as received."""
    log = mavutil.mavlink_connection(str(tlog))
    signed = unsigned = 0
    while (msg := log.recv_match()) is not None:
        if msg.get_srcComponent() == 191:
            buf = msg.get_msgbuf()
            if buf[0] == 0xFD and buf[2] & 0x01:
                signed += 1
            else:
                unsigned += 1
    return signed, unsigned


def test_that_a_signed_authenticated_lockstep_fleet_completes_with_no_signing_rejects(
        tmp_path: Path, fleet_secrets: FleetSecrets) -> None:
    # given fleet secrets for three agents and the two-agent scenario
    out = tmp_path / "run"
    # when `mass-fleet up two_agents.yaml --clock lockstep --secrets DIR` runs
    started = time.monotonic()
    outcome = run_fleet(SCENARIO, [], "lockstep", out, options=FleetOptions(handle_signals=False),
                        console=Console(file=io.StringIO()), secrets_dir=fleet_secrets.directory)
    wall_s = time.monotonic() - started
    # then it completes with a result
    assert outcome.outcome == "completed", (outcome.failed_process, outcome.error, outcome.last_lines)
    scenario = load_scenario(SCENARIO)
    figures, _written = write_fleet_outputs(scenario, out, "lockstep", build.start_positions(scenario))
    assert figures.collisions == []
    assert json.loads((out / "run.json").read_text())["secrets_dir"] == str(fleet_secrets.directory)
    # and the vehicles signed and rejected nothing: every frame the companions sent was signed
    log = (out / "logs" / "sim-vehicles.log").read_text()
    assert "signing=on" in log
    assert "signing rejects per sysid {1: 0, 2: 0}" in log
    frames = {}
    for agent_id in (1, 2):
        agent_log = (out / "logs" / f"agent-{agent_id}.log").read_text()
        assert f"agent {agent_id}: MAVLink signing: 0 telemetry frames dropped" in agent_log
        frames[agent_id] = signed, unsigned = _companion_frames(out / "tlogs" / f"vehicle-{agent_id}.api.tlog")
        assert signed > 100 and unsigned == 0
    world = json.loads((out / "world.json").read_text())
    print(f"FIGURES signed fleet: {wall_s:.1f} s wall ({world['wall_s']:.1f} s of it the world's run) for "
          f"{world['end_t_s']:.2f} s sim ({world['end_reason']}), {world['ticks']} ticks; companion frames the "
          f"vehicles received (signed, unsigned): {frames}")
    processes = json.loads((out / "run.json").read_text())["processes"]
    assert all(("--signing-key" if p["role"] == "sim-vehicles" else "--secrets") in p["argv"] for p in processes)
    # and the world and every companion dialled the supervisor's router over TLS (keygen made certificates)
    dialled = [p["argv"][p["argv"].index("--zenoh") + 1] for p in processes if p["role"] in ("agent", "world")]
    assert len(dialled) == 3 and all(e.startswith("tls/127.0.0.1:") for e in dialled), dialled


@pytest.mark.parametrize("scheme", ["tcp", "tls"])
def test_that_a_signed_fleet_runs_through_an_outside_secured_router(tmp_path: Path, fleet_secrets: FleetSecrets,
                                                                   scheme: str) -> None:
    # given `mass-fleet router --listen tcp/...|tls/... --secrets DIR` as its own process
    router = RouterProcess(free_tcp_endpoint(scheme=scheme), str(fleet_secrets.directory))
    assert any(("TLS, client certificates required" in line) == (scheme == "tls") for line in router.lines
               if line.startswith("router listening on")), router.lines
    try:
        # when `mass-fleet up --zenoh-router EP --secrets DIR` runs (the supervisor logs in as supervisor)
        out = tmp_path / "run"
        outcome = run_fleet(SCENARIO, [], "lockstep", out,
                            options=FleetOptions(handle_signals=False, zenoh_router=router.endpoint),
                            console=Console(file=io.StringIO()), secrets_dir=fleet_secrets.directory)
        # then it completes: every process authenticated, saw the others and the vehicles rejected nothing
        assert outcome.outcome == "completed", (outcome.failed_process, outcome.error, outcome.last_lines)
        assert "signing rejects per sysid {1: 0, 2: 0}" in (out / "logs" / "sim-vehicles.log").read_text()
    finally:
        router.stop()
