"""A flying fleet under hostile network input: it lands the same run as without, and counted every drop.

An outside client joins the fleet's Zenoh router and, between the leader's lockstep ticks 20 and
620, publishes at least 10 000 hostile payloads on the keys the companions read (agent 2's state,
the clock tick), plus as many again on the world truth (published for observers; companions
compute the truth) and agent 2's status key (read by the world and the supervisor). They come from :mod:`mass_fleet.comms.fuzz`, seeded, built from the real
messages it sees on those keys:

- malformed: random bytes, bit flips that break the message, truncation, extension, oversized
  payloads (up to 1 MiB), bad magic, wrong wire version, unknown type byte, non-finite fields,
  absurd gaussian/obstacle/text counts and flag values;
- mislabelled: a real message of another type on a key (a tick on a state key, a state on the
  truth key...), a state or status claiming another agent's id;
- replays: older or equal real messages (a sequence or tick going backwards).

Not sent: a *valid, newer* message for a real agent on its own key, or a valid newer truth or tick.
Without authentication that forgery is indistinguishable from the real sender (Zenoh access
control is the security work's job), so the generator draws such mutations again instead of
sending them. Newer means newer than what a companion has for certain, the real message before
the newest the attacker saw: the router can forward the attacker's payload to a companion ahead
of the real one it answers, and a companion would then take one message more than in the clean
run. Liveliness forgeries are left to tests/comms/test_hostile_payloads.py.

At the same time a UDP socket sends every companion hostile MAVLink at its vehicle port: sim_vehicles'
frame fuzzer (garbage, bad CRC, truncated, MAVLink 1, foreign sysids), CRC-valid frames forged
with that companion's vehicle sysid (a HEARTBEAT in LOITER, a position 500 m off) and oversized
datagrams; all from an address that is not the vehicle's. Forged frames from the vehicle's own
address are MAVLink signing's job and not sent.

Lockstep, not realtime: a lockstep run is deterministic, so the attacked run must give exactly the
clean run's result (every figure, to the last digit) and the companions exactly the clean run's
count of accepted samples. Realtime figures move with the machine's load, which the attack itself
adds to, and would only be comparable within a tolerance that could hide an accepted payload.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest

from fleet_checks import up
from fleet_fuzzer import FleetFuzzer
from helpers import zenoh_router
from mass_fleet.comms.fuzz import KINDS
from mass_fleet.config import build, load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]
SCENARIO = Path(__file__).resolve().parent / "small_fleet.yaml"
TARGET = 2
DONE_MARGIN_TICKS = 50
"""A second of flight at the small fleet's 50 Hz."""


FLEET_NICE = 10
"""Both fleets fly at this CPU niceness; the attacker and the Zenoh router (this process) at the
test's: with the router niced too, payloads the attacker had sent were still in the router's queues
when the companions logged their counters. Lockstep figures do not depend on CPU, so the niceness
changes nothing the test compares."""
ATTACKED_SPEEDUP = 0.5
"""The attacked fleet flies at half real time (``up --speedup``), not as fast as its CPU lets it. The
attacker paces itself on the fleet's ticks and must be done DONE_MARGIN_TICKS before the end;
unpaced, the fleet won that race on a loaded machine (a CI run: the attacker done at the last tick,
872 of 872, where a quiet machine had it done by tick 630). On a quiet machine the attack needs
about 7 s of sending; at half speed it has 24 s for its 600 ticks and 32 s before the margin, and
the figures are the same at any speed."""


@pytest.fixture
def router() -> Iterator[str]:
    """A Zenoh router in this process, on a free 127.0.0.1 port: the fleets fly through it."""
    with zenoh_router() as endpoint:
        yield endpoint


def fly(out: Path, router: str, fuzzer: FleetFuzzer | None = None) -> dict:
    """One lockstep `mass-fleet up` of the small fleet through ``router``, with ``fuzzer``
    attacking it from a thread (the fleet then at ATTACKED_SPEEDUP); its result.json."""
    pace = [] if fuzzer is None else ["--speedup", f"{ATTACKED_SPEEDUP:g}"]
    try:
        done = up(SCENARIO, out, "lockstep", "--no-mcap", "--zenoh-router", router, *pace, on_start=fuzzer,
                  nice=FLEET_NICE)
    finally:
        if fuzzer is not None:
            fuzzer.stop.set()
    assert done.returncode == 0, (done.stdout[-2000:], done.stderr[-3000:])
    return json.loads((out / "result.json").read_text())


def counters(out: Path, agent_id: int, kind: str) -> Counter[str]:
    """The ``bus`` or ``mavlink`` counters agent ``agent_id``'s companion logged at its end."""
    log = (out / "logs" / f"agent-{agent_id}.log").read_text()
    found = re.findall(rf"agent {agent_id}: {kind} counters (\{{.*\}})", log)
    assert found, log[-2000:]
    return Counter(json.loads(found[-1]))


def test_that_a_fleet_under_hostile_network_input_flies_exactly_as_without(tmp_path: Path, router: str) -> None:
    # given the small fleet in lockstep (four agents, every one agent 2's neighbour but itself)
    scenario = load_scenario(SCENARIO)
    graph = build.scenario_graph(scenario)
    agents = range(1, scenario.fleet.agent_count + 1)
    readers = {i for i in agents if TARGET - 1 in graph.neighbours[i - 1]}
    # when the same fleet flies after the clean one, while an outside client sends it hostile Zenoh
    # payloads and MAVLink (one after the other: flown side by side, the two fleets and the attacker
    # overload 2 cores, and the attacker, falling behind, sent its last payloads as the companions
    # were ending, too late to be counted)
    fuzzer = FleetFuzzer(payloads=10_000, target_agent=TARGET)
    clean = fly(tmp_path / "clean", router)
    result = fly(tmp_path / "attacked", router, fuzzer)
    # then the attack ran in flight, sent every class, and >= 10 000 payloads on the companions' keys
    assert fuzzer.error is None, fuzzer.error
    by_target = Counter({t: 0 for t in ("state", "truth", "tick", "status")})
    for (target, _kind, _reason), n in fuzzer.sent.items():
        by_target[target] += n
    assert by_target["state"] + by_target["tick"] >= 10_000 and by_target["truth"] > 0
    assert {kind for (_t, kind, _r) in fuzzer.sent} == set(KINDS)
    # and it was done a second of flight before the end, so that every payload had arrived
    # before the companions logged their counters
    assert fuzzer.done_at_tick is not None and fuzzer.done_at_tick + DONE_MARGIN_TICKS < result["ticks"], \
        (fuzzer.done_at_tick, result["ticks"])
    # and the fleet completed, no process failed, and it flew exactly the clean run
    run = json.loads((tmp_path / "attacked" / "run.json").read_text())
    assert all(p["exit_code"] == 0 for p in run["processes"] if p["role"] in ("agent", "world"))
    assert result["outcome"] == "completed" and result["reached"]
    assert result == clean
    for i in agents:
        # and each companion counted every payload on a key it reads under the generator's reason,
        # and accepted exactly what it accepted in the clean run (no hostile payload got through)
        bus, clean_bus = counters(tmp_path / "attacked", i, "bus"), counters(tmp_path / "clean", i, "bus")
        expected = fuzzer.expected_bus_drops(reads_target_state=i in readers)
        assert bus["accepted"] == clean_bus["accepted"], (i, bus, clean_bus)
        assert {r: n for r, n in bus.items() if r not in ("accepted", "stale")} == \
            {r: n for r, n in expected.items() if r != "stale"}, (i, bus, expected)
        assert bus["stale"] >= expected["stale"] > 0
        # and every hostile datagram at its vehicle port was dropped unparsed, none taken for the vehicle
        mav = counters(tmp_path / "attacked", i, "mavlink")
        assert mav["rx_foreign_address"] + mav["rx_oversized"] == fuzzer.datagrams[i], (i, mav)
        assert mav["rx_oversized"] == fuzzer.oversized_datagrams[i] > 0
        assert counters(tmp_path / "clean", i, "mavlink")["rx_foreign_address"] == 0
    print(f"\nsent by target {dict(by_target)}; by class and reason {sorted(fuzzer.sent.items())}; "
          f"skipped forgeries {dict(fuzzer.skipped)}; MAVLink datagrams {dict(fuzzer.datagrams)} "
          f"({fuzzer.mavlink_frames} frames); done at leader tick {fuzzer.done_at_tick} of {result['ticks']}, "
          f"{fuzzer.busy_s:.1f} s of sending")
    for i in agents:
        print(f"agent {i}: bus {dict(counters(tmp_path / 'attacked', i, 'bus'))} "
              f"(clean {dict(counters(tmp_path / 'clean', i, 'bus'))}); "
              f"mavlink {dict(counters(tmp_path / 'attacked', i, 'mavlink'))}")
