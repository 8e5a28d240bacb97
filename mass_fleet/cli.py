"""``mass-fleet``: the command line. Parsing and printing only; the work lives in the packages.

Every command turns our own errors (a bad scenario, a vehicle that refuses) into a clear message
and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from functools import wraps
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import click

from mass_fleet.errors import ConfigError, MassFleetError

if TYPE_CHECKING:
    from mass_fleet.comms.zenoh_tls import ZenohTls
    from mass_fleet.security.secrets import FleetSecrets

F = TypeVar("F", bound=Callable[..., Any])


def _friendly_errors(func: F) -> F:
    @wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except ConfigError as exc:
            for line in exc.problems:
                click.echo(line, err=True)
            sys.exit(2)
        except MassFleetError as exc:
            click.echo(f"mass-fleet: {exc}", err=True)
            sys.exit(1)
        except KeyboardInterrupt:
            click.echo("mass-fleet: interrupted", err=True)
            sys.exit(130)

    return wrapper  # type: ignore[return-value]


set_option = click.option(
    "--set", "overrides", multiple=True, metavar="KEY.PATH=VALUE",
    help="Override a scenario value, e.g. --set control.shrink.zeta=1.0 (repeatable).",
)
zenoh_config_option = click.option(
    "--zenoh-config", "zenoh_config", type=click.Path(path_type=Path, dir_okay=False), default=None, metavar="FILE",
    envvar="ZENOH_CONFIG", show_envvar=True,
    help="A zenoh config file (JSON5, JSON or YAML) every Zenoh session is built on, e.g. to tune the "
         "transport; mass-fleet still sets mode, endpoints, scouting and auth, and refuses a file that "
         "sets them or turns on multicast scouting.",
)
speedup_option = click.option(
    "--speedup", type=click.FloatRange(min=0.1), default=None, metavar="FACTOR",
    help="Lockstep: fly no faster than FACTOR times real time (as ArduPilot SITL's --speedup or PX4's "
         "PX4_SIM_SPEED_FACTOR), e.g. 1 to watch a run live in a ground station; the figures do not change "
         "[default: as fast as the CPU allows].")
rt_priority_option = click.option(
    "--rt-priority", type=click.IntRange(0, 99), default=0, show_default=True,
    help="Fly the realtime control loop SCHED_FIFO at this priority, as a companion computer would "
         "(needs root or CAP_SYS_NICE; 0 = normal scheduling).",
)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="mass-fleet")
def main() -> None:
    """Cooperative UAV swarms seeking a moving source: simulate, validate, fly a fleet."""


@main.command()
@click.argument("files", nargs=-1, required=True, type=click.Path(path_type=Path))
def validate(files: Sequence[Path]) -> None:
    """Check scenario files without running them."""
    from mass_fleet.config.loader import load_scenario, low_degree_warnings

    bad = 0
    for path in files:
        try:
            scenario = load_scenario(path)
        except ConfigError as exc:
            bad += 1
            for line in exc.problems:
                click.echo(line, err=True)
            continue
        click.echo(f"{path}: ok ({scenario.name}, {scenario.fleet.agent_count} agents)")
        for warning in low_degree_warnings(scenario):
            click.echo(f"{path}: warning: {warning}", err=True)
    sys.exit(1 if bad else 0)


plots_option = click.option(
    "--plots/--no-plots", default=True, show_default=True,
    help="Draw the PNGs (needs the report extra); without, draw them later with `mass-fleet plot DIR`.",
)


record_rate_option = click.option(
    "--record-rate", "record_rate", default=None, metavar="HZ",
    help="Record the trajectory (CSVs, run.mcap) at this many samples per second, at most the physics rate "
         "(1 / run.dt_s) [default: the physics rate, every step].")
mcap_option = click.option(
    "--mcap/--no-mcap", default=True, show_default=True,
    help="Write run.mcap for Foxglove (needs the report extra's mcap; about 2.5 s for static.yaml).",
)


def _numba_warning() -> None:
    """Say so when the simulator's kernels will run interpreted for want of numba."""
    from mass_fleet.extras import installed

    if not installed("numba"):
        _warn("numba is not installed (the sim extra: pip install 'mass-fleet[sim]'): the simulator's "
              "kernels run interpreted, tens of times slower")


@main.command()
@click.argument("scenario_file", type=click.Path(path_type=Path))
@click.option("--out", "out_dir", type=click.Path(path_type=Path), help="Output folder [default: runs/<scenario>-sim].")
@set_option
@plots_option
@mcap_option
@click.option("--animate", is_flag=True, help="Also write run.gif.")
@record_rate_option
@_friendly_errors
def sim(scenario_file: Path, out_dir: Path | None, overrides: tuple[str, ...], plots: bool, mcap: bool,
        animate: bool, record_rate: str | None) -> None:
    """Run the in-process simulator and write result.json, trajectory.csv and plots."""
    from mass_fleet.config.loader import load_scenario
    from mass_fleet.extras import require
    from mass_fleet.report.console import print_summary, sim_progress
    from mass_fleet.report.provenance import run_provenance
    from mass_fleet.report.results import result_document
    from mass_fleet.report.run_stream import RunRecorder, record_rate_hz
    from mass_fleet.sim.simulator import simulate

    if animate and not plots:
        raise click.BadParameter("run.gif is a plot: --animate needs --plots", param_hint="--animate")
    scenario = load_scenario(scenario_file, overrides)
    rate_hz = record_rate_hz(record_rate, scenario.run.dt_s)
    if plots:  # before the run, not after it
        require("report", "mass-fleet sim plots", ("matplotlib", "PIL"), hint=", or pass --no-plots")
    _numba_warning()
    out_dir = out_dir or Path("runs") / f"{scenario.name}-sim"
    with RunRecorder(scenario, out_dir, None if record_rate is None else rate_hz, mcap=mcap, plots=plots) as recorder:
        with sim_progress(scenario) as progress:
            batch = simulate(scenario, progress=progress, recorder=recorder)
        provenance = run_provenance(scenario_file, overrides, batch.seeds)
        figures = batch.figures[0]
        document = result_document(scenario, "sim", figures, {"record_rate_hz": rate_hz, "provenance": provenance})
        written = recorder.finish(document, animate=animate, seeking_time_s=figures.seeking_time_s)
    print_summary(scenario, "sim", figures, written)


@main.command()
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option("--scenario", "scenario_file", type=click.Path(path_type=Path), default=None,
              help="The scenario file, when the one the run names has moved [default: result.json's provenance].")
@click.option("--animate", is_flag=True, help="Also write run.gif.")
@_friendly_errors
def plot(run_dir: Path, scenario_file: Path | None, animate: bool) -> None:
    """Draw a run folder's plots (of `sim` or `up`) from its trajectory.csv and result.json."""
    from mass_fleet.report.run_output import plot_run_dir

    written = plot_run_dir(run_dir, scenario_file, animate=animate, warn=_warn)
    click.echo("wrote " + ", ".join(str(p) for p in written))


@main.command()
@click.argument("scenario_files", nargs=-1, required=True, type=click.Path(path_type=Path))
@set_option
@click.option("--markdown", is_flag=True, help="Print a Markdown table (for docs).")
@_friendly_errors
def table(scenario_files: Sequence[Path], overrides: tuple[str, ...], markdown: bool) -> None:
    """Run scenarios and print the paper's Table 2 beside ours."""
    from mass_fleet.config.loader import load_scenario
    from mass_fleet.report.table import print_table2
    from mass_fleet.sim.simulator import simulate

    _numba_warning()
    rows = []
    for path in scenario_files:
        scenario = load_scenario(path, overrides)
        rows.append((scenario, simulate(scenario).figures[0]))
    print_table2(rows, markdown=markdown)


@main.command()
@click.argument("scenario_file", type=click.Path(path_type=Path))
@click.option("--seeds", type=click.IntRange(min=1), required=True, help="Number of runs (seeds seed..seed+N-1).")
@set_option
@click.option("--grid", "grid_specs", multiple=True, metavar="KEY.PATH=V1,V2,...",
              help="Also sweep this scenario value over these values (repeatable: every combination, "
                   "each with all the seeds), e.g. --grid control.shrink.zeta=0.5,0.8,1.0.")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), help="Output folder [default: runs/<scenario>-sweep].")
@click.option("--threads", type=click.IntRange(min=1), default=None, help="Cores to use [default: all].")
@click.option("--plots/--no-plots", default=True, show_default=True,
              help="With --grid: draw sweep.png, the outcome per cell (needs the report extra).")
@_friendly_errors
def sweep(scenario_file: Path, seeds: int, overrides: tuple[str, ...], grid_specs: tuple[str, ...],
          out_dir: Path | None, threads: int | None, plots: bool) -> None:
    """Monte-Carlo over seeds, all runs in one vectorised simulation (per grid cell); writes sweep.json."""
    from mass_fleet.config.grid import grid_cells, parse_grid
    from mass_fleet.config.loader import load_scenario
    from mass_fleet.extras import require
    from mass_fleet.report.console import sim_progress
    from mass_fleet.report.sweep import grid_document, print_grid, print_sweep, sweep_document, write_sweep
    from mass_fleet.sim.simulator import simulate

    axes = parse_grid(grid_specs, overrides)
    scenario = load_scenario(scenario_file, overrides)
    cells = grid_cells(scenario_file, overrides, axes) if axes else []
    if cells and plots:
        require("report", "mass-fleet sweep --grid plots", ("matplotlib",), hint=", or pass --no-plots")
    _numba_warning()
    out_dir = out_dir or Path("runs") / f"{scenario.name}-sweep"
    if not cells:
        first = scenario.run.seed
        with sim_progress(scenario, runs=seeds) as progress:
            batch = simulate(scenario, seeds=range(first, first + seeds), progress=progress, threads=threads)
        document = sweep_document(scenario, batch, overrides)
        path = write_sweep(out_dir, document)
        print_sweep(document, path)
        return
    batches = []
    for cell in cells:
        first = cell.scenario.run.seed
        with sim_progress(cell.scenario, runs=seeds) as progress:
            batches.append(simulate(cell.scenario, seeds=range(first, first + seeds), progress=progress,
                                    threads=threads))
    document = grid_document(scenario, axes, cells, batches, overrides)
    written = [write_sweep(out_dir, document)]
    if plots:
        from mass_fleet.report.sweep_plot import write_sweep_plot

        written.append(write_sweep_plot(document, out_dir))
    print_grid(document, written)


@main.command()
@click.argument("scenario_file", type=click.Path(path_type=Path))
@click.option("--clock", type=click.Choice(["realtime", "lockstep"]), default="realtime", show_default=True,
              help="realtime: wall clock, as a flight; lockstep: the world steps every process.")
@click.option("--out", "out_dir", type=click.Path(path_type=Path),
              help="Output folder (must be new or empty) [default: runs/<scenario>-<clock>-<time>].")
@click.option("--vehicles", type=click.Choice(["stubs", "external", "ardupilot-sitl", "px4-sitl"]), default="stubs",
              show_default=True,
              help="stubs: start sim-vehicles; external: start none and fly fleet.vehicles.urls "
                   "(SITL or real airframes you started); ardupilot-sitl / px4-sitl: start one real SITL "
                   "per agent at its start point (--sitl-binary) and stop them after (realtime only).")
@click.option("--sitl-binary", type=click.Path(path_type=Path), default=None, metavar="PATH",
              help="The arducopter (build/sitl/bin/arducopter) or px4 (build/px4_sitl_default/bin/px4) binary.")
@click.option("--sitl-defaults", type=click.Path(path_type=Path), default=None, metavar="FILE",
              help="ArduCopter parameter defaults [default: Tools/autotest/default_params/copter.parm of its tree].")
@click.option("--zenoh-router", default=None, metavar="ENDPOINT",
              callback=lambda ctx, param, value: value if value is None else _typed_endpoints(ctx, param, value),
              help="Connect through this Zenoh router (mass-fleet router, tcp/HOST:PORT or tls/HOST:PORT, "
                   "HOST possibly another "
                   "machine) instead of one inside this process.")
@zenoh_config_option
@click.option("--gcs", "gcs_url", default=None, metavar="URL",
              help="Give a ground station (QGroundControl, MAVProxy) a live view of every vehicle: "
                   "udpout://HOST:PORT of its MAVLink port, e.g. udpout://127.0.0.1:14550 "
                   "(one IPv4 address or name: no wildcard, multicast or broadcast).")
@click.option("--restart-agents", type=click.IntRange(min=0), default=0, show_default=True,
              help="Start a companion that dies in flight again, up to this many times (it re-joins the fleet).")
@rt_priority_option
@speedup_option
@set_option
@click.option("--echo", is_flag=True, help="Also print every process's log lines, prefixed with its name.")
@click.option("--secrets", "secrets_dir", type=click.Path(path_type=Path), default=None,
              help="Fleet secrets (mass-fleet keygen): signed MAVLink, authenticated Zenoh with access control.")
@mcap_option
@record_rate_option
@_friendly_errors
def up(scenario_file: Path, clock: str, out_dir: Path | None, vehicles: str, sitl_binary: Path | None,
       sitl_defaults: Path | None, zenoh_router: str | None, zenoh_config: Path | None, gcs_url: str | None,
       restart_agents: int, rt_priority: int, speedup: float | None, overrides: tuple[str, ...], echo: bool,
       secrets_dir: Path | None, mcap: bool, record_rate: str | None) -> None:
    """Bring the whole fleet up on this machine: vehicles, world, one companion per agent."""
    import time

    from mass_fleet.config import build
    from mass_fleet.config.loader import load_scenario
    from mass_fleet.extras import installed
    from mass_fleet.launch.plan import parse_gcs_url
    from mass_fleet.launch.supervisor import FleetOptions, run_fleet
    from mass_fleet.report.console import print_summary
    from mass_fleet.report.fleet_result import ResultError, write_fleet_outputs
    from mass_fleet.report.run_stream import record_rate_hz

    try:
        gcs = None if gcs_url is None else parse_gcs_url(gcs_url)
    except ValueError as err:
        raise click.BadParameter(str(err), param_hint="--gcs") from None
    _speedup_needs_lockstep(speedup, clock)
    scenario = load_scenario(scenario_file, overrides)
    rate_hz = record_rate_hz(record_rate, scenario.run.dt_s)  # refused before anything starts
    out_dir = out_dir or Path("runs") / f"{scenario.name}-{clock}-{time.strftime('%Y%m%d-%H%M%S')}"
    options = FleetOptions(echo=echo, vehicles=vehicles, zenoh_router=zenoh_router,  # type: ignore[arg-type]
                           restart_agents=restart_agents, rt_priority=rt_priority, speedup=speedup, gcs=gcs,
                           sitl_binary=sitl_binary, sitl_defaults=sitl_defaults, zenoh_config=zenoh_config)
    outcome = run_fleet(scenario_file, overrides, clock, out_dir, options=options,  # type: ignore[arg-type]
                        secrets_dir=secrets_dir)
    plots = installed("matplotlib") and installed("PIL")
    if not plots:
        _warn(f"no plots: the report extra is not installed (pip install 'mass-fleet[report]'; then "
              f"mass-fleet plot {out_dir})")
    try:
        figures, written = write_fleet_outputs(scenario, out_dir, clock, build.vehicle_origins(scenario),
                                               {**outcome.result_extra(), "record_rate_hz": rate_hz}, plots=plots,
                                               mcap=mcap, record_rate=None if record_rate is None else rate_hz)
    except ResultError as exc:
        click.echo(f"mass-fleet: no result: {exc}", err=True)
        figures, written = None, []
    if figures is not None:
        try:
            import json

            world_doc = json.loads((out_dir / "world.json").read_text())
            figures.extra["real_time_factor"] = round(world_doc["end_t_s"] / max(world_doc["wall_s"], 1e-9), 2)
        except (OSError, ValueError, KeyError):
            pass
        print_summary(scenario, clock, figures, written + [out_dir / "run.json"])
    if outcome.outcome != "completed":
        click.echo(f"mass-fleet: run {outcome.outcome}: {outcome.failed_process or ''} {outcome.error or ''}".rstrip(), err=True)
        for line in outcome.last_lines[-10:]:
            click.echo(f"  {line}", err=True)
    sys.exit(outcome.exit_code)


def _speedup_needs_lockstep(speedup: float | None, clock: str) -> None:
    if speedup is not None and clock != "lockstep":
        raise click.BadParameter("a realtime run flies at real time; --speedup is for --clock lockstep",
                                 param_hint="--speedup")


def _logging(level: str) -> None:
    import logging

    logging.basicConfig(level=level.upper(), format="%(asctime)s.%(msecs)03d %(levelname)s %(name)s: %(message)s",
                        datefmt="%H:%M:%S")


def _spawn(value: str | None) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        n, e = (float(v) for v in value.split(","))
    except ValueError:
        raise click.BadParameter(f"expected N,E in metres, got {value!r}") from None
    return n, e


def _typed_endpoints(ctx: click.Context, param: click.Parameter, value: Any) -> Any:
    """Endpoints typed on the command line may name another machine (docs/multi_machine.md), but
    always one address: never a wildcard, multicast or broadcast one."""
    from mass_fleet.comms.errors import EndpointError
    from mass_fleet.comms.zenoh_config import check_endpoint

    try:
        for endpoint in (value,) if isinstance(value, str) else value:
            check_endpoint(endpoint, loopback_only=False)
    except EndpointError as exc:
        raise click.BadParameter(str(exc)) from None
    return value


zenoh_option = click.option("--zenoh", "zenoh_endpoint", default="tcp/127.0.0.1:7447", show_default=True,
                            callback=_typed_endpoints,
                            help="Zenoh router to connect to, tcp/HOST:PORT (or tls/HOST:PORT with --secrets); "
                                 "HOST may be another machine's "
                                 "address (client mode; multicast scouting is always off).")
fleet_option = click.option("--fleet", default=None, help="Fleet id in the Zenoh keys mass/<fleet>/... [default: the scenario name].")
clock_option = click.option("--clock", type=click.Choice(["realtime", "lockstep"]), default="realtime", show_default=True)
secrets_option = click.option("--secrets", "secrets_dir", type=click.Path(path_type=Path), default=None,
                              help="Fleet secrets directory (mass-fleet keygen) [default: no signing, no Zenoh auth].")


def _warn(text: str) -> None:
    click.echo(f"mass-fleet: warning: {text}", err=True)


def _client_tls(secrets: FleetSecrets | None, endpoint: str, role: str) -> ZenohTls | None:
    """``role``'s TLS identity for a ``tls/`` endpoint (None for ``tcp/``, or without secrets: then
    the endpoint refuses a ``tls/`` one, saying what is missing); warns when certificates go unused."""
    from mass_fleet.comms.zenoh_tls import is_tls

    if secrets is None:
        return None
    if is_tls(endpoint):
        return secrets.zenoh_tls(role)
    if secrets.has_tls:
        _warn(f"--zenoh {endpoint}: the fleet's traffic is not encrypted; dial the router at tls/HOST:PORT to use "
              f"the TLS certificates in {secrets.directory}")
    return None


@main.command()
@click.argument("directory", type=click.Path(path_type=Path))
@click.option("--agents", "agent_count", type=click.IntRange(min=1), default=7, show_default=True,
              help="Make Zenoh credentials for agents 1..N.")
@click.option("--router-address", "router_addresses", multiple=True, metavar="ADDRESS",
              help="An address or DNS name clients dial the router at, for its TLS certificate (repeatable; "
                   "127.0.0.1, ::1 and localhost always).")
@click.option("--force", is_flag=True, help="Replace existing secrets (vehicles with the old key are locked out).")
@_friendly_errors
def keygen(directory: Path, agent_count: int, router_addresses: tuple[str, ...], force: bool) -> None:
    """Make a fleet's secrets: MAVLink signing key (PX4 key-file format), Zenoh users/passwords,
    and a fleet CA with one TLS certificate per role (for tls/ endpoints)."""
    from mass_fleet.security import generate_secrets

    secrets = generate_secrets(directory, agent_count, force=force, router_addresses=router_addresses)
    click.echo(f"{directory}: MAVLink signing key {secrets.signing_key_file.name} (PX4: copy to "
               f"/mavlink/mavlink-signing-key.bin on the SD card); Zenoh users {', '.join(secrets.roles)}; "
               f"TLS certificates of the fleet CA for them and the router (named {', '.join(secrets.router_names)})")


@main.command()
@click.argument("scenario_file", type=click.Path(path_type=Path))
@click.option("--id", "agent_id", type=click.IntRange(min=1), required=True, help="Agent number (1 = the leader).")
@click.option("--vehicle", "vehicle_url", default=None, metavar="URL",
              help="MAVLink URL of this agent's vehicle: udpin://[HOST]:PORT, udpout://HOST:PORT, "
                   "tcpin://[HOST]:PORT, tcpout://HOST:PORT (or tcp://), serial:///dev/DEVICE[:BAUD] or "
                   "serial_flowcontrol:///dev/DEVICE[:BAUD] (MAVSDK's forms, IPv4 only; udpin/tcpin without "
                   "HOST listen on 127.0.0.1) [default: fleet.vehicles.urls, else udpin://127.0.0.1:(14540+id-1), "
                   "PX4 SITL's API link].")
@zenoh_option
@zenoh_config_option
@fleet_option
@clock_option
@click.option("--spawn", default=None,
              help="N,E of the vehicle's local origin in the fleet frame [default: fleet.vehicles.origins_m, else the agent's start].")
@click.option("--tlog", type=click.Path(path_type=Path), default=None, help="Also log the vehicle link to this .tlog file.")
@click.option("--ticks-log", type=click.Path(path_type=Path, dir_okay=False), default=None,
              help="Append one CSV row per control tick to this file: telemetry, setpoint, neighbour ages.")
@click.option("--preflight-timeout", "preflight_timeout_s", type=click.FloatRange(min=1.0), default=90.0, show_default=True,
              help="Seconds to wait for the autopilot's pre-arm checks (position estimate) before giving up.")
@rt_priority_option
@click.option("--setpoint-form", type=click.Choice(["auto", "velocity_accel", "reference"]), default=None,
              help="How the law's acceleration is sent [default: fleet.vehicles.setpoint_form, auto: by autopilot].")
@click.option("--stub-vehicle", is_flag=True,
              help="The vehicle is one of mass-fleet's stubs (an ideal double integrator): auto flies velocity_accel.")
@set_option
@secrets_option
@click.option("--log-level", default="info", show_default=True)
@_friendly_errors
def agent(scenario_file: Path, agent_id: int, vehicle_url: str | None, zenoh_endpoint: str, zenoh_config: Path | None,
          fleet: str | None, clock: str, spawn: str | None, tlog: Path | None, ticks_log: Path | None,
          preflight_timeout_s: float, rt_priority: int,
          setpoint_form: str | None, stub_vehicle: bool, overrides: tuple[str, ...], secrets_dir: Path | None,
          log_level: str) -> None:
    """One agent's companion process: bring the vehicle up, fly the law with the neighbours, land."""
    # the law for one agent runs as plain Python: numba is most of a companion's memory (core/jit.py)
    os.environ.setdefault("MASS_FLEET_JIT", "0")
    from mass_fleet.agent.node import AgentConfig, AgentNode
    from mass_fleet.comms.zenoh_bus import ZenohBus
    from mass_fleet.comms.zenoh_config import client_endpoint, use_one_link_runtime
    from mass_fleet.config import build
    from mass_fleet.config.loader import load_scenario
    from mass_fleet.launch.sitl import PX4_API_REMOTE_BASE
    from mass_fleet.security import load_secrets

    _logging(log_level)
    use_one_link_runtime()
    secrets = load_secrets(secrets_dir, warn=_warn)
    tls = _client_tls(secrets, zenoh_endpoint, f"agent-{agent_id}")
    client_endpoint(zenoh_endpoint, loopback_only=False, config_file=zenoh_config, tls=tls)  # a bad file stops here
    scenario = load_scenario(scenario_file, overrides)
    if agent_id > scenario.fleet.agent_count:
        raise click.BadParameter(f"the scenario has agents 1..{scenario.fleet.agent_count}", param_hint="--id")
    start = build.start_positions(scenario)[agent_id - 1]
    origin = build.vehicle_origins(scenario)[agent_id - 1]
    urls = scenario.fleet.vehicles.urls
    default_url = urls[agent_id - 1] if urls else f"udpin://127.0.0.1:{PX4_API_REMOTE_BASE + agent_id - 1}"
    key = secrets.signing_key() if secrets else None
    config = AgentConfig(agent_id, vehicle_url or default_url, clock,  # type: ignore[arg-type]
                         _spawn(spawn) or (float(origin[0]), float(origin[1])),
                         start_m=(float(start[0]), float(start[1])), tlog=tlog, ticks_log=ticks_log,
                         preflight_timeout_s=preflight_timeout_s,
                         signing_key=key.key if key else None, signing_timestamp=key.timestamp if key else 0,
                         rt_priority=rt_priority, setpoint_form=setpoint_form or scenario.fleet.vehicles.setpoint_form,
                         stub_vehicle=stub_vehicle)
    auth = secrets.agent_credentials(agent_id) if secrets else None
    with ZenohBus.open(client_endpoint(zenoh_endpoint, auth, loopback_only=False, config_file=zenoh_config,
                                       tls=tls)) as bus:
        node = AgentNode(scenario, config, bus, fleet or scenario.name)
        try:
            node.run()
        finally:
            node.close()


@main.command()
@click.argument("scenario_file", type=click.Path(path_type=Path))
@zenoh_option
@zenoh_config_option
@fleet_option
@clock_option
@click.option("--vehicles-control", default=None, metavar="HOST:PORT",
              help="sim-vehicles' control channel (needed for lockstep; gives the release time in realtime).")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=Path("."), show_default=True,
              help="Where world.json goes.")
@speedup_option
@set_option
@secrets_option
@click.option("--log-level", default="info", show_default=True)
@_friendly_errors
def world(scenario_file: Path, zenoh_endpoint: str, zenoh_config: Path | None, fleet: str | None, clock: str,
          vehicles_control: str | None, out_dir: Path, speedup: float | None, overrides: tuple[str, ...],
          secrets_dir: Path | None, log_level: str) -> None:
    """The world: ground truth, the sim clock (lockstep conductor), release and end of the run."""
    # its kernels (the truth at 10 Hz, the capture) run as plain Python, as a companion's do: numba
    # was 100 of the world's 168 MiB and a quarter of a second of its start (core/jit.py)
    os.environ.setdefault("MASS_FLEET_JIT", "0")
    import signal

    from mass_fleet.comms.zenoh_bus import ZenohBus
    from mass_fleet.comms.zenoh_config import client_endpoint
    from mass_fleet.config.loader import load_scenario
    from mass_fleet.security import load_secrets
    from mass_fleet.world.conductor import WorldStopped, run_world
    from mass_fleet.world.vehicle_control import VehicleControl

    _logging(log_level)
    _speedup_needs_lockstep(speedup, clock)
    secrets = load_secrets(secrets_dir, warn=_warn)
    tls = _client_tls(secrets, zenoh_endpoint, "world")
    client_endpoint(zenoh_endpoint, loopback_only=False, config_file=zenoh_config, tls=tls)  # a bad file stops here
    scenario = load_scenario(scenario_file, overrides)
    control = VehicleControl(vehicles_control) if vehicles_control else None
    auth = secrets.credentials("world") if secrets else None

    def stop(signum: int, _frame: object) -> None:
        raise WorldStopped(signal.Signals(signum).name)

    signal.signal(signal.SIGTERM, stop)  # the supervisor stops us so: still write world.json
    signal.signal(signal.SIGINT, stop)
    try:
        with ZenohBus.open(client_endpoint(zenoh_endpoint, auth, loopback_only=False, config_file=zenoh_config,
                                           tls=tls)) as bus:
            record = run_world(scenario, bus, fleet or scenario.name, clock, control, out_dir,  # type: ignore[arg-type]
                               speedup=speedup)
    except WorldStopped as exc:
        click.echo(f"world: stopped by {exc}; world.json written", err=True)
        sys.exit(143)
    captured = "" if record.captured_t_s is None else f"; captured at t = {record.captured_t_s:.2f} s"
    click.echo(f"world: run over ({record.end_reason}) at t = {record.end_t_s:.2f} s, {record.ticks} ticks, "
               f"{record.wall_s:.1f} s wall{captured}")


@main.command()
@click.argument("autopilot", type=click.Choice(["px4", "ardupilot"]))
@click.argument("scenario_file", type=click.Path(path_type=Path))
@set_option
@_friendly_errors
def sitl(autopilot: str, scenario_file: Path, overrides: tuple[str, ...]) -> None:
    """Print the SITL launch lines (one instance per agent, each at its start point) and the
    fleet.vehicles section that flies them with `up --vehicles external`."""
    from mass_fleet.config.loader import load_scenario
    from mass_fleet.launch.sitl import ardupilot_plan, px4_plan

    scenario = load_scenario(scenario_file, overrides)
    if autopilot == "px4":
        plan = px4_plan(scenario)
        where = "in PX4-Autopilot after `make px4_sitl`, each in its own terminal, in this order:"
        comment = "PX4 SITL instances 1..N (MAV_SYS_ID 2..N+1)"
    else:
        plan = ardupilot_plan(scenario)
        where = "in ardupilot/, each in its own terminal, instance 0 first (it stops older SITLs):"
        comment = "ArduCopter SITL instances 0..N-1 (SYSID_THISMAV 1..N), SERIAL0"
    click.echo(f"# {scenario.name}: {scenario.fleet.agent_count} {autopilot} SITL instances; run {where}")
    for command in plan.commands:
        click.echo(command)
    click.echo("\n# then, in the scenario's fleet section:")
    click.echo(plan.vehicles_yaml(comment))
    click.echo(f"\n# and fly them: ./dev mass-fleet up {scenario_file} --vehicles external --clock realtime")


@main.command()
@click.option("--listen", "listen", multiple=True, default=["tcp/127.0.0.1:7447"], show_default=True,
              callback=_typed_endpoints,
              help="Endpoint(s) to listen on, tcp/ADDRESS:PORT or, with --secrets, tls/ADDRESS:PORT (repeatable; "
                   "all of one kind); for agents on other machines "
                   "give this machine's address on their network (never 0.0.0.0).")
@zenoh_config_option
@secrets_option
@click.option("--log-level", default="info", show_default=True)
@_friendly_errors
def router(listen: tuple[str, ...], zenoh_config: Path | None, secrets_dir: Path | None, log_level: str) -> None:
    """A Zenoh router for a fleet (multicast scouting off; agents connect to it as clients)."""
    import signal
    import threading

    from mass_fleet.comms.zenoh_config import ZenohEndpoint, endpoint_host, open_session
    from mass_fleet.comms.zenoh_tls import is_tls
    from mass_fleet.security import load_secrets

    _logging(log_level)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    secrets = load_secrets(secrets_dir, warn=_warn)
    access = secrets.router_access() if secrets else None
    tls = None
    if secrets is not None and any(is_tls(e) for e in listen):
        tls = secrets.router_tls(tuple(endpoint_host(e) for e in listen if is_tls(e)))
    elif secrets is not None and secrets.has_tls:
        _warn(f"listening on {', '.join(listen)}: the fleet's traffic is not encrypted; listen on tls/ADDRESS:PORT "
              f"to use the TLS certificates in {secrets_dir}")
    # BusConnectError names the endpoints: e.g. an address this machine does not have, or a port in use
    session = open_session(ZenohEndpoint(mode="router", listen=tuple(listen), loopback_only=False, access=access,
                                         config_file=None if zenoh_config is None else str(zenoh_config), tls=tls))
    click.echo(f"router listening on {', '.join(listen)}" + (" (users and access control from "
               f"{secrets_dir}" + ("; TLS, client certificates required" if tls else "") + ")" if secrets else ""),
               err=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        session.close()


if __name__ == "__main__":  # pragma: no cover
    main()
