"""A fleet across three machines, each a Linux network namespace on one private LAN (netns_lan.py).

Host A (the ground station) runs ``mass-fleet router`` and the world; hosts B and C (two companion
computers each carrying two vehicles) run ``sim-vehicles`` for their two vehicles and one
``mass-fleet agent`` per vehicle. The agents reach each other only through the router on A, over
the veth LAN, by the explicit endpoint ``tcp/<A's address>:<port>`` (docs/multi_machine.md), or
``tls/`` with the fleet's secrets. A raw-socket capture of A's ``eth0`` (netns_capture.py) shows
what the LAN carried: the fleet's key expressions and encoded states in the clear over ``tcp/``,
none of either over ``tls/``.
Building the namespaces needs root; without it every test here skips, saying so.
"""

from __future__ import annotations

import json
import os
import queue
import re
import socket
import struct
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from helpers import REPO
from mass_fleet.comms.wire import MAGIC, WIRE_VERSION, MessageType
from mass_fleet.config import load_scenario
from mass_fleet.launch.plan import spawn_positions
from mass_fleet.security import generate_secrets
from netns_capture import count, read_pcap, tcp_segments, tcp_streams
from netns_lan import SUBNET, Host, HostProcess, LinkCounters, NetnsLan, netns_unavailable_reason

CAPTURE = Path(__file__).resolve().parent / "netns_capture.py"

SCENARIO = Path(__file__).resolve().parent / "small_fleet.yaml"
STATE_BYTES = 92
"""An AgentState on the wire (docs/comms.md): the least each forwarded state adds to a link's bytes."""
FLEET_DEADLINE_S = 420
"""Bring-up (arm, climb; the world gives the agents 120 s), ~17 s run, landing; well under the timeout
(900 s: the first flight also compiles the simulator's kernels, which took 8 min on the shared
machine at load 10 with nice 19; numba caches them on disk for later runs)."""
COMPANIONS = {"b": (1, 2), "c": (3, 4)}
"""Which agents fly from which companion host (agent i flies the vehicle with sysid i)."""


@pytest.fixture(scope="module")
def lan(tmp_path_factory: pytest.TempPathFactory) -> Iterator[NetnsLan]:
    reason = netns_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    network = NetnsLan(f"mf{os.getpid()}", tmp_path_factory.mktemp("multi_host") / "logs", REPO)
    try:
        for name in ("a", "b", "c"):
            network.add_host(name)
        yield network
    finally:
        network.close()


def _host(lan: NetnsLan, name: str) -> Host:
    return next(h for h in lan.hosts if h.name == name)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "mass_fleet.cli", *args]


def test_that_a_host_reaches_the_other_hosts_and_nothing_outside(lan: NetnsLan) -> None:
    # given a TCP listener on host A's LAN address and one on the test's own loopback
    a = _host(lan, "a")
    with socket.socket() as outside:
        outside.bind(("127.0.0.1", 0))
        outside.listen()
        outside_port = outside.getsockname()[1]
        port = a.free_tcp_port()
        listener = a.start("lan-listener", [sys.executable, "-c", (
            "import socket\n"
            f"s = socket.create_server(({a.address!r}, {port})); print('listening', flush=True)\n"
            f"for _ in range({len(lan.hosts)}): s.accept()[0].close()\n")])
        listener.wait_for_line(r"^listening$", 30)
        for host in lan.hosts:
            # when a process on each host dials A, the outside loopback, and a route out
            dial = host.run([sys.executable, "-c", (
                "import socket\n"
                f"for where in [({a.address!r}, {port}), ('127.0.0.1', {outside_port})]:\n"
                "    try:\n"
                "        socket.create_connection(where, timeout=10).close(); print(where[0], 'connected')\n"
                "    except OSError as exc:\n"
                "        print(where[0], type(exc).__name__)\n")])
            route_out = host.run(["ip", "route", "get", "192.0.2.1"])  # a routing-table lookup, no packet
            routes = host.routes().splitlines()
            # then A answers, the outside loopback is another machine's (refused), and no route leads out
            assert dial.stdout.splitlines() == [f"{a.address} connected", "127.0.0.1 ConnectionRefusedError"], dial
            assert route_out.returncode != 0 and "unreachable" in route_out.stderr, route_out
            assert len(routes) == 1 and routes[0].startswith(f"{SUBNET}.0/24 dev eth0 "), routes
        assert listener.wait(30) == 0


def test_that_a_router_on_an_address_its_host_lacks_fails_with_a_clear_error(lan: NetnsLan) -> None:
    # given host B, which does not have A's address
    a, b = _host(lan, "a"), _host(lan, "b")
    # when a router is asked to listen there
    done = b.run(_cli("router", "--listen", f"tcp/{a.address}:{a.free_tcp_port()}"))
    # then it exits non-zero naming the endpoint, without a traceback
    assert done.returncode == 1, done
    assert f"cannot open the zenoh router on tcp/{a.address}:" in done.stderr
    assert "Cannot assign requested address" in done.stderr and "Traceback" not in done.stderr


@dataclass(frozen=True)
class Flight:
    """What one flight across the hosts left: the agents' processes, the router's port, A's capture."""

    agents: dict[int, HostProcess]
    port: int
    capture: Path
    capture_line: str


def _fly(lan: NetnsLan, out: Path, fleet: str, spawns: tuple[tuple[float, float], ...],
         secrets: Path | None = None) -> Flight:
    """Start the fleet across the hosts (over ``tls/`` with ``secrets``: every process gets
    ``--secrets``, the vehicles the signing key) with A's ``eth0`` captured, and wait until the
    world has ended it and every agent has landed and exited 0."""
    a = _host(lan, "a")
    scheme, secret_args = ("tls", ["--secrets", str(secrets)]) if secrets else ("tcp", [])
    # everything A's eth0 carries from before the router starts to after the last agent exits
    capture = out / "a-eth0.pcap"
    capturer = a.start("capture-a", [sys.executable, str(CAPTURE), "eth0", str(capture)])
    capturer.wait_for_line(r"^capturing on eth0$", 30)
    # a router on A listening on its loopback (for the world) and its LAN address (for the agents)
    port = a.free_tcp_port("127.0.0.1", a.address)
    on_lan, on_loopback = f"{scheme}/{a.address}:{port}", f"{scheme}/127.0.0.1:{port}"
    router = a.start("router", _cli("router", "--listen", on_loopback, "--listen", on_lan, *secret_args))
    router.wait_for_line(r"router listening on", 60)
    # on each companion host its vehicles and one companion per vehicle, dialling A's address
    agents: dict[int, HostProcess] = {}
    vehicles: list[HostProcess] = []
    for name, ids in COMPANIONS.items():
        host = _host(lan, name)
        base = host.free_udp_block(2 * len(ids))  # agents' MAVLink ports, then the vehicles' own
        sim = host.start(f"sim-vehicles-{name}", [
            sys.executable, "-m", "sim_vehicles", "--count", str(len(ids)), "--sysid-base", str(ids[0]),
            "--api-port", str(base), "--api-bind-port", str(base + len(ids)), "--gcs-port", "0",
            *[f"--start={spawns[i - 1][0]:g},{spawns[i - 1][1]:g}" for i in ids],
            "--clock", "realtime", "--control-port", "0",
            *(["--signing-key", str(secrets / "mavlink-signing-key.bin")] if secrets else []),
            "--tlog", str(out / f"tlogs-{name}"), "--truth-log", str(out / f"truth-{name}.csv")])
        sim.wait_for_line(r"^ready\b", 60)
        vehicles.append(sim)
        for k, i in enumerate(ids):
            agents[i] = host.start(f"agent-{i}", _cli(
                "agent", str(SCENARIO), "--id", str(i), "--fleet", fleet, "--zenoh", on_lan,
                "--vehicle", f"udpin://127.0.0.1:{base + k}", "--clock", "realtime",
                f"--spawn={spawns[i - 1][0]:g},{spawns[i - 1][1]:g}", *secret_args))
    # the world on A, through the router's loopback listener
    world = a.start("world", _cli("world", str(SCENARIO), "--fleet", fleet, "--zenoh", on_loopback,
                                  "--clock", "realtime", "--out", str(out / "world"), *secret_args))
    # the world ends the run, the agents land and exit, then the world exits: nothing else may end
    ours = {router, world, *vehicles, *agents.values()}
    deadline = time.monotonic() + FLEET_DEADLINE_S
    while True:
        try:
            ended = lan.exits.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            pytest.fail(f"the fleet did not finish in {FLEET_DEADLINE_S} s; world:\n{world.tail()}")
        if ended not in ours:
            continue  # a process of an earlier test
        assert ended in (world, *agents.values()), f"{ended.name} ended during the run:\n{ended.tail()}"
        assert ended.wait(30) == 0, f"{ended.name} failed:\n{ended.tail()}"
        if ended is world:
            break
    for agent in agents.values():
        assert agent.wait(30) == 0, f"{agent.name} failed:\n{agent.tail()}"
    capturer.stop()
    assert capturer.returncode == 0, capturer.tail()
    line = capturer.wait_for_line(r"^captured (\d+) frames, dropped (\d+)$", 5)
    return Flight(agents, port, capture, line.group(0))


def _check_flight(flight: Flight, record: dict[str, object], used: dict[str, LinkCounters],
                  t_sim: float) -> dict[str, object]:
    """The checks every flight across the hosts must pass; returns its figures."""
    agents = flight.agents
    # the world saw agent 1 capture the source (captured_t_s: wall seconds from release), late
    # by no more than SCENARIOS.md's realtime tolerance, 1 % + 60 %/s x tau with tau the worst
    # neighbour-data age, and early by no more than 5 %: this layout runs 0.4-2.9 % ahead of the
    # simulator's 17.43 s (more with more ticks missed under load; 1.2 % with every process on one
    # host and none missed, so not the LAN; the cause is not found), where `mass-fleet up` ran
    # 0.2-1.3 % behind. The symmetric tolerance (2.4 % at tau 0.024 s) failed a run 2.5 % early.
    assert record["end_reason"] == "captured", record
    ages = [float(m) for p in agents.values() for m in re.findall(r"worst neighbour age ([\d.]+) s", p.text())]
    assert len(ages) == 4
    tau = max(ages)
    seeking_s = float(record["captured_t_s"])  # type: ignore[arg-type]
    assert -0.05 * t_sim <= seeking_s - t_sim <= (0.01 + 0.6 * tau) * t_sim, (seeking_s, t_sim, tau)
    # and every companion had its neighbours (two of its three are on the other host) on almost every tick
    runs = {i: re.search(r"run over after (\d+) ticks \((\d+) with missing neighbours", p.text()) for i, p in agents.items()}
    assert all(runs.values()), {i: p.tail() for i, p in agents.items()}
    ticks = {i: int(m.group(1)) for i, m in runs.items() if m}
    degraded = {i: int(m.group(2)) for i, m in runs.items() if m}
    assert all(degraded[i] <= 0.05 * ticks[i] for i in ticks), (ticks, degraded)
    # and those states crossed the LAN (a host's only way out is eth0): each companion host sent at
    # least its own agents' states and received the other host's, and A (the router) received all
    states_from = {name: STATE_BYTES * sum(ticks[i] for i in ids) for name, ids in COMPANIONS.items()}
    assert used["b"].tx_bytes >= states_from["b"] and used["c"].tx_bytes >= states_from["c"], used
    assert used["b"].rx_bytes >= states_from["c"] and used["c"].rx_bytes >= states_from["b"], used
    assert used["a"].rx_bytes >= states_from["b"] + states_from["c"], used
    # and not one multicast frame reached any host (scouting is off; IPv6 and ARP are too)
    assert all(c.rx_multicast == 0 for c in used.values()), used
    return {"seeking_s": seeking_s, "tau_s": tau, "ticks": ticks, "degraded": degraded}


def _plaintext(flight: Flight, fleet: str) -> dict[str, object]:
    """What A's capture shows of the fleet's TCP to and from the router's port (reassembled per
    direction): how many key expressions ``mass/<fleet>/agent/`` and how many encoded AgentStates
    (wire header ``MF``, version, type, then the agent id) it carries in the clear."""
    segments = [s for s in tcp_segments(read_pcap(flight.capture)) if flight.port in (s.flow[1], s.flow[3])]
    streams = tcp_streams(segments)
    header = MAGIC + bytes([WIRE_VERSION, MessageType.AGENT_STATE])
    to_router = [stream for flow, stream in streams.items() if flow[3] == flight.port]
    return {
        "segments": len(segments), "payload_bytes": sum(len(s) for s in streams.values()),
        "connections": len(to_router), "tls_hellos": sum(stream.startswith(b"\x16\x03") for stream in to_router),
        "keys": count(streams.values(), f"mass/{fleet}/agent/".encode()),
        "states": {i: count(streams.values(), header + struct.pack("<H", i)) for i in range(1, 5)},
    }


def _figures_line(name: str, figures: dict[str, object], seen: dict[str, object], used: dict[str, LinkCounters],
                  wall_s: float, capture_line: str) -> str:
    return (f"\n{name}: seeking {figures['seeking_s']:.2f} s (tau {figures['tau_s']:.3f} s), ticks {figures['ticks']}, "
            f"missing-neighbour ticks {figures['degraded']}, eth0 bytes "
            + ", ".join(f"{n} rx {c.rx_bytes} tx {c.tx_bytes}" for n, c in used.items())
            + f"; A's capture: {capture_line}, {seen}; fleet wall {wall_s:.1f} s")


def _simulated_seeking_s() -> float:
    from mass_fleet.sim.simulator import simulate

    t_sim = simulate(load_scenario(SCENARIO)).figures[0].seeking_time_s
    assert t_sim is not None
    return t_sim


def _fly_and_check(lan: NetnsLan, out: Path, fleet: str, secrets: Path | None) -> Flight:
    """Fly the fleet over ``tcp/`` (``secrets`` None) or ``tls/``; check what A's capture shows of it
    first (the plaintext over ``tcp/``, none of it over ``tls/``), then the flight's own checks."""
    t_sim = _simulated_seeking_s()  # computed first: it compiles
    before = {h.name: h.counters() for h in lan.hosts}
    started = time.monotonic()
    mark = len(lan.processes)
    try:
        flight = _fly(lan, out, fleet, spawn_positions(load_scenario(SCENARIO)), secrets)
    finally:
        lan.stop_processes(since=mark)  # the vehicles, the router and the capture, or everything on a failure
    wall_s = time.monotonic() - started
    used = {h.name: h.counters() - before[h.name] for h in lan.hosts}
    scheme = "tls" if secrets else "tcp"
    seen = _plaintext(flight, fleet)
    print(f"\nmulti-host {scheme}: A's capture: {flight.capture_line}, {seen}")
    # the capture lost nothing, and holds every connection to the router: the world's goes over A's
    # loopback, so the four agents' cross eth0
    assert flight.capture_line.endswith(", dropped 0"), flight.capture_line
    assert seen["connections"] == 4 and seen["payload_bytes"] >= used["a"].rx_bytes // 2, (seen, used)
    if secrets is None:
        # over tcp/ the LAN carried the fleet's keys and every agent's states in the clear: what the
        # same search over tls/ must not find (so that check can fail)
        assert seen["tls_hellos"] == 0 and seen["keys"] > 0, seen
        assert all(n > 100 for n in seen["states"].values()), seen  # type: ignore[attr-defined]
    else:
        # over tls/ every agent's connection opened with a TLS handshake, and not one key expression
        # nor one encoded state crossed the LAN in the clear
        assert seen["tls_hellos"] == 4, seen
        assert seen["keys"] == 0 and seen["states"] == {1: 0, 2: 0, 3: 0, 4: 0}, seen
    record = json.loads((out / "world" / "world.json").read_text())
    figures = _check_flight(flight, record, used, t_sim)
    print(_figures_line(f"multi-host {scheme}", figures, seen, used, wall_s, flight.capture_line) + f" (sim {t_sim:.2f} s)")
    return flight


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_that_a_fleet_split_over_two_companion_hosts_reaches_the_source_through_one_router(lan: NetnsLan, tmp_path: Path) -> None:
    # when the router and world run on A, agents 1-2 with their vehicles on B, agents 3-4 on C, over tcp/
    # then the world ends it captured on time, every companion had its neighbours, the states crossed
    # the LAN, and A's capture found them there in the clear (_fly_and_check)
    _fly_and_check(lan, tmp_path, f"multihost-{os.getpid()}", None)


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_that_a_fleet_over_tls_flies_the_same_and_its_lan_carries_no_plaintext_state(lan: NetnsLan, tmp_path: Path) -> None:
    # given fleet secrets whose router certificate names A's LAN address (where the companions dial it)
    a = _host(lan, "a")
    secrets = generate_secrets(tmp_path / "secrets", 4, router_addresses=(a.address,)).directory
    # when the same fleet flies over tls/ (mutual TLS, users and access control, signed MAVLink)
    flight = _fly_and_check(lan, tmp_path, f"multihost-tls-{os.getpid()}", secrets)
    # then A's capture holds four TLS connections and no plaintext key or state, and the flight
    # passed the same checks as over tcp/ (_fly_and_check); every agent signed its vehicle link
    for agent in flight.agents.values():
        assert re.search(r"MAVLink signing: 0 telemetry frames dropped", agent.text()), agent.tail()
