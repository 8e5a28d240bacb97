"""``mass-fleet up``: start every process of one fleet on this machine, watch it, end it, record it.

Order of bring-up: the Zenoh router (in this process; or a client session of an outside router,
``--zenoh-router``) and the supervisor endpoint on it; ``sim-vehicles`` (waits for its ``ready``
line and reads its ``control HOST:PORT`` line; skipped with ``--vehicles external``); the world;
one companion per agent. Then the run is watched until the world exits 0 (normal end: the agents
get ``drain_timeout_s`` to land and exit by themselves), any child fails (exits non-zero, or
sim-vehicles exits at all), the agents do not all come alive on Zenoh in time, or Ctrl-C/SIGTERM.

A companion that dies after release is a fault the fleet flies through, as it would in the air:
its vehicle fails safe, its neighbours carry on without it, the run goes on (``restart_agents``
starts it again, and it re-joins). When sim-vehicles dies, the companions get
``vehicle_loss_grace_s`` to notice and report it before everything is stopped.
Whatever happens, every child is stopped (agents and world, then sim-vehicles: SIGTERM, SIGKILL
after ``grace_s``), the router is closed and ``<out>/run.json`` is written. Nothing a child wrote
is ever deleted, and an out dir that is not empty is refused rather than overwritten.

These rules of the watched run live in :mod:`mass_fleet.launch.policy`, pure; this module brings
the fleet up, turns what it observes into the policy's events and carries out its decisions.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import os
import re
import signal
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mass_fleet.comms.messages import AgentPhase
from mass_fleet.config.loader import load_scenario
from mass_fleet.config.models import Scenario
from mass_fleet.launch.errors import ChildError, LaunchError
from mass_fleet.launch.plan import SITL_SOURCES, FleetClock, FleetCommands, FleetPlan, VehicleSource, spawn_positions
from mass_fleet.launch.policy import (Decision, Event, FleetSeen, Finish, Limits, Note, Outcome, ProcessExited,
                                      ProcessStarted, Restart, RestartFailed, SupervisionPolicy, WatchStarted)
from mass_fleet.launch.priority import VEHICLES_NICE, PriorityResult, give_priority, refusal_note
from mass_fleet.launch.sitl import (ARDUPILOT_INSTANCES, PX4_INSTANCES, SitlInstance, ardupilot_instances, ardupilot_ports,
                                    check_sitl_binary, px4_instances, px4_ports)
from mass_fleet.launch.ports import new_fleet_id, reserve_instances, reserve_udp_block
from mass_fleet.launch.processes import Child, ChildRecord, ProcessRunner
from mass_fleet.launch.progress import FleetView, plain_line, render_table
from mass_fleet.launch.run_record import RunRecord, agent_log_facts, now_iso, write_run_record
from mass_fleet.launch.warm_start import WarmStarter
from mass_fleet.report.provenance import run_provenance
from mass_fleet.terminal import Console, make_console, rich_available

if TYPE_CHECKING:
    from mass_fleet.comms.zenoh_bus import ZenohBus
    from mass_fleet.comms.zenoh_config import ZenohAuth
    from mass_fleet.comms.zenoh_tls import ZenohTls
    from mass_fleet.security.secrets import FleetSecrets

_log = logging.getLogger(__name__)

READY_RE = r"^ready\b"
"""sim-vehicles' last startup line."""
CONTROL_RE = r"^control (?P<host>[0-9.]+):(?P<port>\d+)\s*$"
WARM_START_ENV = "MASS_FLEET_WARM_START"
"""``0`` execs every companion and the world, as a companion computer does, instead of forking
them from the warm starter (launch/warm_start.py)."""
STOP_ORDER = (("agent", "world"), ("sim-vehicles", "sitl"))
"""Stop companions and world together first, then the vehicles (which then flush their logs)."""


@dataclass(frozen=True)
class FleetOptions:
    """Timeouts and display of one run (all in wall-clock seconds)."""

    ready_timeout_s: float = 30.0
    """sim-vehicles must print ``ready`` within this."""
    alive_timeout_s: float | None = 120.0
    """Every agent's Zenoh liveliness token must appear within this after the agents start; None = no check."""
    drain_timeout_s: float = 30.0
    """After the world exits 0, agents still running after this are stopped (not a failure)."""
    grace_s: float = 5.0
    """SIGTERM to SIGKILL."""
    run_timeout_s: float | None = None
    """Fail the run after this; None = 10 x the scenario's duration + 300 s."""
    progress_period_s: float = 5.0
    """Period of the plain progress line when the console is not a terminal."""
    echo: bool = False
    """Also print every child's output, prefixed ``[name]``."""
    handle_signals: bool = True
    """Turn SIGINT/SIGTERM into an orderly stop (only possible in the main thread)."""
    vehicles: VehicleSource = "stubs"
    """``external``: start no sim-vehicles; the companions fly ``fleet.vehicles.urls`` (realtime only)."""
    zenoh_router: str | None = None
    """Use this outside Zenoh router (``mass-fleet router``) instead of one in this process."""
    zenoh_config: Path | None = None
    """A user's zenoh config file every session of the run is built on (this process's and the children's)."""
    restart_agents: int = 0
    """How many times a companion that dies after release is started again (it re-joins in flight)."""
    rt_priority: int = 0
    """The companions' SCHED_FIFO priority in realtime flight (``agent --rt-priority``; 0 = off)."""
    speedup: float | None = None
    """Lockstep: the flight no faster than this many times real time (``world --speedup``); None = as fast as it goes."""
    vehicle_loss_grace_s: float = 6.0
    """After sim-vehicles dies: how long the companions get to report the loss before the stop."""
    vehicles_nice: int | None = VEHICLES_NICE
    """Realtime: the nice value of sim-vehicles and of each SITL (launch/priority.py); None = as started."""
    gcs: tuple[str, int] | None = None
    """Give a ground station a live view of every vehicle: (host, port) of its MAVLink UDP port."""
    sitl_binary: Path | None = None
    """``vehicles`` ardupilot-sitl / px4-sitl: the ``arducopter`` or ``px4`` binary to start per agent."""
    sitl_defaults: Path | None = None
    """ArduCopter's parameter defaults (default: ``Tools/autotest/default_params/copter.parm`` of its tree)."""
    sitl_ready_timeout_s: float = 60.0
    """Each SITL must say it listens within this."""


@dataclass
class FleetOutcome:
    """How a run ended; the same facts as run.json."""

    outcome: Outcome
    fleet: str
    out_dir: Path
    processes: list[ChildRecord]
    failed_process: str | None = None
    error: str | None = None
    last_lines: list[str] = field(default_factory=list)
    """End of the failed process's output."""
    notes: list[str] = field(default_factory=list)
    """Faults the fleet flew through (a companion lost in flight, restarted, ...)."""
    agent_reports: dict[int, str] = field(default_factory=dict)
    """Agents that reported a failure, with their last status text."""
    vehicles: dict[str, Any] = field(default_factory=dict)
    """What flew: the vehicle source, and for SITL the binary and each instance's URL and folder."""
    provenance: dict[str, Any] = field(default_factory=dict)
    """What made the run (:func:`~mass_fleet.report.provenance.run_provenance`), as in run.json."""

    @property
    def run_json(self) -> Path:
        return self.out_dir / "run.json"

    @property
    def world_json(self) -> Path | None:
        path = self.out_dir / "world.json"
        return path if path.exists() else None

    def result_extra(self) -> dict[str, Any]:
        """What result.json says about how the run went (the fleet id, random, is in run.json)."""
        extra: dict[str, Any] = {"outcome": self.outcome}
        if self.failed_process:
            extra["failed_process"] = self.failed_process
        if self.error:
            extra["error"] = self.error
        if self.notes:
            extra["notes"] = self.notes
        if self.agent_reports:
            extra["agent_reports"] = {str(k): v for k, v in sorted(self.agent_reports.items())}
        if self.vehicles:
            extra["vehicles"] = self.vehicles
        if self.provenance:
            extra["provenance"] = self.provenance
        return extra

    @property
    def exit_code(self) -> int:
        """0 completed, 1 failed, 130 interrupted (for the command line)."""
        return {"completed": 0, "failed": 1, "interrupted": 130}[self.outcome]


class _Interrupted(Exception):
    pass


def run_fleet(scenario_path: str | Path, overrides: Sequence[str], clock: FleetClock, out_dir: str | Path, *,
              options: FleetOptions | None = None, commands: FleetCommands | None = None,
              console: Console | None = None, secrets_dir: str | Path | None = None) -> FleetOutcome:
    """Run one fleet to its end in a fresh event loop; see :func:`run_fleet_async`."""
    return asyncio.run(run_fleet_async(scenario_path, overrides, clock, out_dir, options=options,
                                       commands=commands, console=console, secrets_dir=secrets_dir))


async def run_fleet_async(scenario_path: str | Path, overrides: Sequence[str], clock: FleetClock,
                          out_dir: str | Path, *, options: FleetOptions | None = None,
                          commands: FleetCommands | None = None, console: Console | None = None,
                          secrets_dir: str | Path | None = None) -> FleetOutcome:
    """Start, watch and end one fleet; returns its :class:`FleetOutcome` (also in ``out_dir/run.json``).

    Raises :class:`~mass_fleet.errors.ConfigError` for a bad scenario,
    :class:`~mass_fleet.comms.errors.EndpointError` for a zenoh config file that breaks the rules,
    :class:`~mass_fleet.security.SecretsError` for unusable ``secrets_dir`` and
    :class:`~mass_fleet.launch.errors.LaunchError` for an unusable ``out_dir``, all before anything
    starts; every later failure is reported in the outcome instead. With ``secrets_dir`` the
    vehicles and companions sign MAVLink and every Zenoh session must authenticate; if it holds
    the fleet's TLS certificates, the in-process router listens on ``tls/127.0.0.1:PORT`` (mutual
    TLS) and every child dials that.
    """
    if clock not in ("realtime", "lockstep"):
        raise LaunchError(f"clock {clock!r} must be realtime or lockstep")
    options = options or FleetOptions()
    scenario = load_scenario(scenario_path, overrides)
    if options.vehicles != "stubs" and clock == "lockstep":
        raise LaunchError(f"{options.vehicles} vehicles keep their own clock: use --clock realtime "
                          f"with --vehicles {options.vehicles}")
    if options.vehicles == "external" and scenario.fleet.vehicles.urls is None:
        raise LaunchError(f"{scenario_path}: --vehicles external needs fleet.vehicles.urls, one MAVLink URL per agent")
    if options.vehicles in SITL_SOURCES:
        check_sitl_binary(options.vehicles, options.sitl_binary, options.sitl_defaults)
        if scenario.fleet.vehicles.origins_m is not None:
            raise LaunchError(f"{scenario_path}: fleet.vehicles.origins_m says where outside vehicles booted; "
                              f"the SITLs that --vehicles {options.vehicles} starts boot at the agents' starts")
    if options.zenoh_config is not None:
        from mass_fleet.comms.zenoh_config import read_config_file

        read_config_file(options.zenoh_config)
        options = dataclasses.replace(options, zenoh_config=options.zenoh_config.absolute())  # the children's cwd may differ
    from mass_fleet.security.secrets import load_secrets

    secrets = load_secrets(secrets_dir, fleet_agents=scenario.fleet.agent_count,
                           own_router=options.zenoh_router is None)
    if options.zenoh_router is not None and options.zenoh_router.startswith("tls/") and not (secrets and secrets.has_tls):
        raise LaunchError(f"--zenoh-router {options.zenoh_router} is TLS: give --secrets DIR with the fleet's TLS "
                          "certificates (mass-fleet keygen)")
    out = prepare_out_dir(Path(out_dir))
    run = _FleetRun(scenario, Path(scenario_path).absolute(), tuple(overrides), clock, out, secrets, options,
                    commands or FleetCommands(), console or make_console())
    return await run.run()


def prepare_out_dir(out_dir: Path) -> Path:
    """Create ``out_dir`` (+ logs/, tlogs/); refuse one that already holds files."""
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise LaunchError(f"{out_dir} is not an empty directory; refusing to overwrite an earlier run")
    for sub in ("logs", "tlogs"):
        (out_dir / sub).mkdir(parents=True, exist_ok=True)
    return out_dir


class _FleetRun:
    """One ``mass-fleet up`` run: brings the fleet up, then carries out what its policy decides.

    Built complete from the checked inputs (nothing is set on it from outside); the rules of the
    watched run are :class:`~mass_fleet.launch.policy.SupervisionPolicy`'s, this class only turns
    what it observes (exits, starts, what Zenoh shows) into events and does what is decided.
    """

    def __init__(self, scenario: Scenario, scenario_path: Path, overrides: tuple[str, ...], clock: FleetClock,
                 out_dir: Path, secrets: FleetSecrets | None, options: FleetOptions, commands: FleetCommands,
                 console: Console) -> None:
        self.scenario, self.scenario_path, self.overrides = scenario, scenario_path, overrides
        self.clock, self.out_dir, self.secrets = clock, out_dir, secrets
        self.options, self.commands, self.console = options, commands, console
        self.agent_count = scenario.fleet.agent_count
        self.name = scenario.name
        self.fleet = new_fleet_id()
        self.t0 = time.monotonic()
        self.started_at = now_iso()
        self.provenance = run_provenance(scenario_path, overrides, [scenario.run.seed])
        run_timeout_s = options.run_timeout_s if options.run_timeout_s is not None else 10 * scenario.run.duration_s + 300
        self.policy = SupervisionPolicy(Limits(
            agent_count=self.agent_count, run_timeout_s=run_timeout_s, alive_timeout_s=options.alive_timeout_s,
            drain_timeout_s=options.drain_timeout_s, vehicle_loss_grace_s=options.vehicle_loss_grace_s,
            restart_agents=options.restart_agents))
        self.endpoint: str | None = None
        self.vehicles_control: str | None = None
        self.api_base_port: int | None = None
        self.plan: FleetPlan | None = None
        self.outcome: Outcome | None = None
        self.failed_process: str | None = None
        self.error: str | None = None
        self.last_lines: list[str] = []
        self.notes: list[str] = []
        self.cpu_priority: list[tuple[str, PriorityResult]] = []
        """(process name, what the kernel said) per vehicle process given priority."""
        self.interrupted = asyncio.Event()
        self.signal_name: str | None = None
        self.runner = ProcessRunner(out_dir / "logs", echo=self._echo if options.echo else None, t0=self.t0)
        self.warm: WarmStarter | None = None
        """The companions' and the world's warm starter, from bring-up to shutdown (unless
        MASS_FLEET_WARM_START=0)."""
        self.bus: ZenohBus | None = None
        self.view: FleetView | None = None
        self.live: Any = None
        """rich's ``Live`` table while a terminal with rich watches the run, else None (plain lines)."""
        self.sitl: list[SitlInstance] = []
        """The SITL processes of a ``--vehicles *-sitl`` run, agent order."""
        self._news: list[Event] = []
        """Events observed between two steps of the policy (processes started, restarts failed)."""
        self._restarts: list[asyncio.Future[None]] = []
        self._reports: dict[int, str] = {}

    # -- the run ------------------------------------------------------------------------------
    async def run(self) -> FleetOutcome:
        installed = self._install_signals()
        try:
            try:
                await self._open_bus()
                await self._race(self._bring_up())
                await self._watch()
            except _Interrupted:
                self._finish("interrupted", error=f"stopped by {self.signal_name or 'request'}")
            except ChildError as exc:
                self._finish("failed", exc.name, str(exc), exc.last_lines)
            except LaunchError as exc:
                self._finish("failed", error=str(exc))
            except (KeyboardInterrupt, asyncio.CancelledError):
                self._finish("interrupted", error="supervisor cancelled")
                raise
            except BaseException as exc:
                self._finish("failed", error=f"supervisor error: {exc!r}")
                raise
        finally:
            try:
                await asyncio.shield(self._shutdown())
            finally:
                self.runner.kill_all_now()  # no-op for children already gone
                self._remove_signals(installed)
                self._write_run_json()
        assert self.outcome is not None
        return FleetOutcome(self.outcome, self.fleet, self.out_dir, self.runner.records, self.failed_process,
                            self.error, self.last_lines, list(self.notes), self._reports, self.vehicles_flown(),
                            self.provenance)

    async def _open_bus(self) -> None:
        """The in-process router (or a client of the outside one), and the supervisor's endpoint on it."""
        if self.options.zenoh_router is not None:
            self.endpoint = self.options.zenoh_router
            auth = self.secrets.credentials("supervisor") if self.secrets else None
            tls = self.secrets.zenoh_tls("supervisor") if self.secrets and self.endpoint.startswith("tls/") else None
            self.bus = await asyncio.to_thread(_open_client, self.endpoint, auth, self.options.zenoh_config, tls)
        else:
            self.endpoint, self.bus = await asyncio.to_thread(_open_router, 5, self.secrets, self.options.zenoh_config)
        self.view = FleetView(self.bus, self.fleet, self.agent_count)

    async def _bring_up(self) -> None:
        assert self.endpoint is not None
        vehicles = self.scenario.fleet.vehicles
        with reserve_udp_block(self.agent_count) as api_block:
            self.api_base_port = api_block.base
            self.plan = FleetPlan(self.fleet, self.endpoint, self.clock, self.scenario_path, self.overrides,
                                  self.agent_count, spawn_positions(self.scenario), api_block.base, self.out_dir,
                                  vehicles=self.options.vehicles, external_urls=tuple(vehicles.urls or ()),
                                  stub_autopilot=vehicles.autopilot, stub_response=vehicles.response,
                                  secrets_dir=self.secrets.directory.absolute() if self.secrets else None,
                                  rt_priority=self.options.rt_priority, speedup=self.options.speedup,
                                  gcs=self.options.gcs,
                                  zenoh_config=self.options.zenoh_config)
            self._write_run_json()
            if os.environ.get(WARM_START_ENV, "1") != "0":  # its imports overlap the vehicles' and the world's
                (self.out_dir / "logs").mkdir(parents=True, exist_ok=True)
                self.warm = WarmStarter(self.plan.python, log_path=self.out_dir / "logs" / "warm-start.log")
                self.runner.warm = self.warm
                await self.warm.open()
            if self.options.vehicles == "stubs":
                sim = await self._start("sim-vehicles", "sim-vehicles", self.commands.sim_vehicles(self.plan))
                self._prioritise(sim.name, sim.pid)
                await sim.wait_for_line(READY_RE, self.options.ready_timeout_s)
                self.vehicles_control = parse_control(sim)
            elif self.options.vehicles in SITL_SOURCES:
                await self._start_sitl()
            await self._start("world", "world", self.commands.world(self.plan, self.vehicles_control))
            api_block.release()  # the agents bind these ports now
            for agent_id in range(1, self.agent_count + 1):
                await self._start(f"agent-{agent_id}", "agent", self.commands.agent(self.plan, agent_id),
                                  agent_id=agent_id)

    async def _start_sitl(self) -> None:
        """One real SITL per agent, each on a free instance, in its own folder under the run."""
        opts = self.options
        assert opts.sitl_binary is not None and self.plan is not None
        scenario = self.scenario
        px4 = opts.vehicles == "px4-sitl"
        numbers, held = reserve_instances(self.agent_count, px4_ports if px4 else ardupilot_ports,
                                          PX4_INSTANCES if px4 else ARDUPILOT_INSTANCES)
        if px4:
            self.sitl = px4_instances(scenario, opts.sitl_binary, self.out_dir, numbers)
            if opts.gcs is not None and opts.gcs != ("127.0.0.1", 14550):
                self.notes.append("PX4 SITL sends its GCS link to 127.0.0.1:14550 (ROMFS px4-rc.mavlink), not to --gcs")
        else:
            self.sitl = ardupilot_instances(scenario, opts.sitl_binary, self.out_dir, numbers,
                                            defaults=opts.sitl_defaults, gcs=opts.gcs)
        self.plan = dataclasses.replace(self.plan, external_urls=tuple(s.url for s in self.sitl))
        held.release()  # the SITLs bind these ports now
        children = []
        for s in self.sitl:
            s.workdir.mkdir(parents=True, exist_ok=True)
            child = await self.runner.start(f"sitl-{s.agent_id}", "sitl", list(s.argv), agent_id=s.agent_id,
                                            env=dict(s.env), cwd=s.workdir)
            self._news.append(ProcessStarted(child.name, "sitl", s.agent_id))
            self._prioritise(child.name, child.pid)
            _log.info("started sitl-%d (instance %d) pid %d in %s", s.agent_id, s.instance, child.pid, s.workdir)
            children.append((s, child))
        self._write_run_json()
        for s, child in children:
            await child.wait_for_line(s.ready, opts.sitl_ready_timeout_s)

    def _prioritise(self, name: str, pid: int) -> None:
        """Give a vehicle process its CPU share ahead of the companions (launch/priority.py), in
        realtime. Not in lockstep, where the world paces the vehicles: there it changed the flight
        (two identical runs differed in the sixth digit; a state from before the release leaks
        into it, and which one depends on scheduling)."""
        if self.options.vehicles_nice is None or self.clock != "realtime":
            return
        result = give_priority(pid, self.options.vehicles_nice)
        self.cpu_priority.append((name, result))
        results = [r for _, r in self.cpu_priority]
        if result.error is not None and sum(r.error is not None for r in results) == 1:
            note = refusal_note(results)
            assert note is not None
            _log.warning("%s", note)
            self.notes.append(note)

    def vehicles_flown(self) -> dict[str, Any]:
        """What flew, for result.json and run.json: the source, and each companion's setpoint form
        with its reason (and, for a reference, how closely the vehicle tracked it), from its log."""
        out: dict[str, Any] = {"source": self.options.vehicles}
        forms = {}
        for child in self.runner.children:
            if child.record.role == "agent" and child.record.agent_id is not None:
                said = agent_log_facts(Path(child.record.log))
                if said:
                    forms[str(child.record.agent_id)] = said
        if forms:
            out["setpoint_forms"] = forms
        if self.cpu_priority:
            out["cpu_priority"] = [r.record(name) for name, r in self.cpu_priority]
        if self.options.vehicles == "stubs":
            out["autopilot_profile"] = self.scenario.fleet.vehicles.autopilot
            out["response"] = self.scenario.fleet.vehicles.response
        elif self.options.vehicles == "external":
            out["urls"] = list(self.scenario.fleet.vehicles.urls or ())
        else:
            out["binary"] = str(self.options.sitl_binary)
            out["instances"] = [{"agent": s.agent_id, "instance": s.instance, "url": s.url,
                                 "folder": str(s.workdir.relative_to(self.out_dir))} for s in self.sitl]
        return out

    async def _start(self, name: str, role: str, argv: list[str], agent_id: int | None = None) -> Child:
        child = await self.runner.start(name, role, argv, agent_id=agent_id, warm=role in ("agent", "world"))
        _log.info("started %s pid %d%s: %s", name, child.pid, " (forked warm)" if child.record.warm else "", " ".join(argv))
        self._news.append(ProcessStarted(name, role, agent_id))
        self._write_run_json()
        return child

    # -- the watch: observe, let the policy judge, carry out ------------------------------------
    async def _watch(self) -> None:
        terminal = self.console.is_terminal
        refresh_s = 0.5 if terminal else self.options.progress_period_s
        next_line = time.monotonic() + refresh_s
        events: list[Event] = [*self._take_news(), WatchStarted()]
        get_exit = asyncio.create_task(self.runner.exits.get())
        interrupt = asyncio.create_task(self.interrupted.wait())
        live = None
        if terminal and rich_available():
            from rich.live import Live

            live = Live(console=self.console, auto_refresh=False, transient=False)
        with live if live is not None else contextlib.nullcontext():
            self.live = live
            try:
                while True:
                    events.append(self._seen())
                    if self._carry_out(self.policy.step(time.monotonic(), events)):
                        return
                    now = time.monotonic()
                    if now >= next_line:
                        self._show(final=False)
                        next_line = now + refresh_s
                    wake = min(d for d in (next_line, self.policy.wake_at_s()) if d is not None)
                    await asyncio.wait({get_exit, interrupt}, timeout=max(0.0, wake - time.monotonic()),
                                       return_when=asyncio.FIRST_COMPLETED)
                    if interrupt.done():
                        raise _Interrupted
                    events = self._take_news()
                    if get_exit.done():
                        exited = [get_exit.result()]
                        while not self.runner.exits.empty():
                            exited.append(self.runner.exits.get_nowait())
                        events += [self._on_exit(child) for child in exited]
                        get_exit = asyncio.create_task(self.runner.exits.get())
            finally:
                self._show(final=True)
                self.live = None
                for task in (get_exit, interrupt):
                    task.cancel()

    def _take_news(self) -> list[Event]:
        news, self._news = self._news, []
        return news

    def _seen(self) -> FleetSeen:
        """What the supervisor's endpoint shows now (agents publish states only after the world's release)."""
        assert self.view is not None
        endpoint = self.view.endpoint
        return FleetSeen(frozenset(endpoint.alive_agents()), bool(endpoint.snapshot()), self.agent_reports())

    def _on_exit(self, child: Child) -> ProcessExited:
        record = child.record
        _log.info("%s exited with code %s", child.name, record.exit_code)
        self._write_run_json()
        assert record.exit_code is not None
        return ProcessExited(child.name, record.role, record.exit_code, record.agent_id, tuple(child.last_lines()),
                             record.stopped_by_supervisor)

    def _carry_out(self, decisions: Sequence[Decision]) -> bool:
        """Do what the policy decided; True once the run is finished."""
        for decision in decisions:
            if isinstance(decision, Note):
                self.notes.append(decision.text)
            elif isinstance(decision, Restart):
                self._restarts.append(asyncio.ensure_future(self._restart(decision)))
            elif isinstance(decision, Finish):
                self._finish(decision.outcome, decision.failed_process, decision.error, decision.last_lines)
                return True
        return False

    async def _restart(self, restart: Restart) -> None:
        assert self.plan is not None
        try:
            await self._start(restart.name, "agent", self.commands.agent(self.plan, restart.agent_id),
                              agent_id=restart.agent_id)
        except Exception as exc:  # noqa: BLE001 - the policy hears of it (and notes it)
            _log.error("%s could not be restarted: %s", restart.name, exc)
            self._news.append(RestartFailed(restart.name, str(exc) or repr(exc)))

    def agent_reports(self) -> dict[int, str]:
        """The last status text of every agent that reported a failure (phase FAILED)."""
        if self.view is None or self.view.endpoint.closed:
            return self._reports
        return {i: s.text for i, s in self.view.endpoint.statuses().items() if s.phase == int(AgentPhase.FAILED) and s.text}

    async def _shutdown(self) -> None:
        self._reports = self.agent_reports()  # before the endpoint closes
        try:
            await self.runner.stop_all(self.options.grace_s, STOP_ORDER)
        finally:
            if self.warm is not None:
                await self.warm.close()
            if self.view is not None:
                self.view.close()
            if self.bus is not None:
                await asyncio.to_thread(self.bus.close)

    # -- helpers ------------------------------------------------------------------------------
    async def _race(self, coro: Any) -> None:
        """Run ``coro`` unless an interrupt comes first (then cancel it and raise _Interrupted)."""
        task = asyncio.ensure_future(coro)
        interrupt = asyncio.create_task(self.interrupted.wait())
        try:
            await asyncio.wait({task, interrupt}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            interrupt.cancel()
        if not task.done():
            task.cancel()
            with contextlib.suppress(BaseException):
                await task
            raise _Interrupted
        task.result()

    def _finish(self, outcome: Outcome, failed: str | None = None, error: str | None = None,
                last_lines: Sequence[str] = ()) -> None:
        if self.outcome is None:
            self.outcome, self.failed_process, self.error, self.last_lines = outcome, failed, error, list(last_lines)

    def _install_signals(self) -> list[int]:
        if not self.options.handle_signals:
            return []
        loop = asyncio.get_running_loop()
        installed = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, self._on_signal, sig)
            except (ValueError, RuntimeError, NotImplementedError):
                continue
            installed.append(sig)
        return installed

    def _remove_signals(self, installed: list[int]) -> None:
        loop = asyncio.get_running_loop()
        for sig in installed:
            loop.remove_signal_handler(sig)

    def _on_signal(self, sig: int) -> None:
        self.signal_name = self.signal_name or signal.Signals(sig).name
        self.interrupted.set()

    def _echo(self, name: str, line: str) -> None:
        self.console.print(f"[{name}] {line}", markup=False, highlight=False, soft_wrap=True)

    def _show(self, *, final: bool) -> None:
        if self.view is None:
            return
        snap = self.view.snapshot(time.monotonic() - self.t0, len(self.runner.running()),
                                  len(self.runner.children))
        if self.live is not None:
            self.live.update(render_table(snap, f"{self.name} · fleet {self.fleet} · {self.clock}"), refresh=True)
        else:
            self.console.print(plain_line(snap), markup=False, highlight=False, soft_wrap=True)

    def _write_run_json(self) -> None:
        """run.json as the run stands now (launch/run_record.py says what goes in it, and when)."""
        write_run_record(self.out_dir, RunRecord(
            fleet=self.fleet, clock=self.clock, scenario=str(self.scenario_path), scenario_name=self.name,
            overrides=self.overrides, agent_count=self.agent_count, supervisor_pid=os.getpid(),
            secrets_dir=str(self.secrets.directory) if self.secrets else None, started_at=self.started_at,
            vehicles=self.options.vehicles, provenance=self.provenance, zenoh_endpoint=self.endpoint,
            api_base_port=self.api_base_port, vehicles_control=self.vehicles_control, processes=self.runner.records,
            outcome=self.outcome, failed_process=self.failed_process, error=self.error, last_lines=self.last_lines,
            notes=self.notes, vehicles_flown=self.vehicles_flown(),
            agent_restarts={str(k): v for k, v in self.policy.restarts.items()},
            agent_reports={str(k): v for k, v in self.agent_reports().items()}))


def parse_control(sim: Child) -> str:
    """``HOST:PORT`` of sim-vehicles' control channel, from its startup lines."""
    for line in sim.lines():
        match = re.match(CONTROL_RE, line)
        if match:
            return f"{match['host']}:{match['port']}"
    raise ChildError(sim.name, "printed ready but no 'control HOST:PORT' line", sim.last_lines())


def _open_router(attempts: int = 5, secrets: FleetSecrets | None = None,
                 config_file: Path | None = None) -> tuple[str, ZenohBus]:
    """Open the in-process Zenoh router on a free loopback port (retrying if the port got taken).

    With fleet secrets, only the fleet's users may connect, each publishing only on its own keys
    (the supervisor works over this very session, which access control does not restrict; a
    supervisor on an external router authenticates as ``supervisor``). With their TLS
    certificates it listens on ``tls/`` and admits only clients holding a fleet certificate.
    """
    from mass_fleet.comms.errors import BusConnectError
    from mass_fleet.comms.zenoh_bus import ZenohBus
    from mass_fleet.comms.zenoh_config import ZenohEndpoint, free_tcp_endpoint

    access = secrets.router_access() if secrets is not None else None
    tls = secrets.router_tls(("127.0.0.1",)) if secrets is not None and secrets.has_tls else None
    last: BaseException | None = None
    for _ in range(attempts):
        endpoint = free_tcp_endpoint(scheme="tcp" if tls is None else "tls")
        try:
            return endpoint, ZenohBus.open(ZenohEndpoint(mode="router", listen=(endpoint,), access=access, tls=tls,
                                                         config_file=None if config_file is None else str(config_file)))
        except BusConnectError as exc:
            last = exc.__cause__
    raise LaunchError(f"cannot open the zenoh router on 127.0.0.1: {last}")


def _open_client(endpoint: str, auth: ZenohAuth | None = None, config_file: Path | None = None,
                 tls: ZenohTls | None = None) -> ZenohBus:
    """A client session of an outside router (``mass-fleet router``), authenticated with ``auth``
    (and ``tls``, for a ``tls/`` endpoint) if given."""
    from mass_fleet.comms.errors import BusConnectError
    from mass_fleet.comms.zenoh_bus import ZenohBus
    from mass_fleet.comms.zenoh_config import client_endpoint

    try:
        return ZenohBus.open(client_endpoint(endpoint, auth, loopback_only=False, config_file=config_file, tls=tls))
    except BusConnectError as exc:
        raise LaunchError(f"cannot reach the zenoh router at {endpoint}: {exc.__cause__}") from None
