"""The warm starter: a forked companion is the process an exec would have made, or it is not forked.

Each test forks real ``mass_fleet.cli`` commands from a real starter (about a second to start it);
the fleet tests fly every companion forked this way.
"""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from mass_fleet.comms.zenoh_config import free_tcp_endpoint
from mass_fleet.launch.processes import ProcessRunner
from mass_fleet.launch.warm_start import WarmStarter

CLI = [sys.executable, "-m", "mass_fleet.cli"]
LIMIT = 1 << 20


def _exec(args: list[str]) -> tuple[int, str]:
    done = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONUNBUFFERED": "1"})
    return done.returncode, done.stdout + done.stderr


def test_that_a_forked_command_prints_and_exits_as_the_execd_one(tmp_path: Path) -> None:
    """Output, click's own usage lines and exit codes, for a refusal and for a success."""
    bad_option = ["agent", "scenarios/static.yaml", "--id", "1", "--bogus"]
    help_ = ["router", "--help"]

    async def main() -> list[tuple[int, str]]:
        results = []
        async with WarmStarter(subcommands=("agent", "router"), log_path=tmp_path / "starter.log") as starter:
            for args in (bad_option, help_):
                child = await starter.spawn([*CLI, *args], dict(os.environ), Path.cwd(), LIMIT)
                assert child is not None
                out = (await child.stdout.read()).decode()
                results.append((await child.wait(), out))
            assert starter.started == 2
        return results

    forked = asyncio.run(main())
    assert forked == [_exec(bad_option), _exec(help_)]
    assert forked[0][0] == 2 and "No such option '--bogus'" in forked[0][1]
    assert forked[1][0] == 0
    assert "warning" not in (tmp_path / "starter.log").read_text().lower()


def test_that_a_forked_router_runs_zenoh_in_its_own_session_and_cwd_and_dies_by_its_signal(tmp_path: Path) -> None:
    """Zenoh's runtime starts in the child (the starter never opened a session); the child leads
    its own session, runs in the requested folder, shows its own command line, and SIGKILL is -9."""
    endpoint = free_tcp_endpoint()
    argv = [*CLI, "router", "--listen", endpoint]

    async def main() -> tuple[int, int, int, str, str, int]:
        async with WarmStarter(subcommands=("router",), log_path=tmp_path / "starter.log") as starter:
            child = await starter.spawn(argv, dict(os.environ), tmp_path, LIMIT)
            assert child is not None
            async with asyncio.timeout(30):
                line = (await child.stdout.readline()).decode()
            facts = (os.getpgid(child.pid), os.getsid(child.pid), child.pid, os.readlink(f"/proc/{child.pid}/cwd"),
                     Path(f"/proc/{child.pid}/cmdline").read_bytes().decode().strip("\0 "))
            assert f"router listening on {endpoint}" in line
            os.kill(child.pid, signal.SIGKILL)
            async with asyncio.timeout(30):
                code = await child.wait()
            return (*facts, code)

    pgid, sid, pid, cwd, title, code = asyncio.run(main())
    assert pgid == sid == pid
    assert cwd == str(tmp_path)
    assert title == " ".join(argv)
    assert code == -signal.SIGKILL


@pytest.mark.parametrize(("argv", "env"), [
    (["/usr/bin/python3", "-m", "mass_fleet.cli", "agent", "x.yaml"], {}),
    ([*CLI, "sim", "x.yaml"], {}),
    ([sys.executable, "-m", "sim_vehicles", "--count", "1"], {}),
    ([*CLI, "agent", "x.yaml"], {"MASS_FLEET_JIT": "1"}),
    ([*CLI, "agent", "x.yaml"], {"MAVLINK_DIALECT": "ardupilotmega"}),
    ([*CLI, "agent", "x.yaml"], {"MAVLINK_DIALECT": "common"}),
    ([*CLI, "agent", "x.yaml"], {"PYTHONHASHSEED": "7"}),
], ids=["another interpreter", "another subcommand", "another module", "jit on", "another dialect", "common dialect",
     "hash seed"])
def test_that_a_command_a_fork_would_not_reproduce_is_declined(argv: list[str], env: dict[str, str]) -> None:
    starter = WarmStarter()
    starter._sock = object()  # type: ignore[assignment]  # as if open: takes() is a pure rule
    base = {k: v for k, v in starter.env.items() if k not in ("MASS_FLEET_JIT", "MAVLINK_DIALECT", "PYTHONHASHSEED")}
    assert starter.takes([*CLI, "agent", "x.yaml"], base)
    assert not starter.takes(argv, {**base, **env})


@pytest.mark.parametrize("imported", [{}, {"MAVLINK20": "1", "MAVLINK_DIALECT": "all"}], ids=["unset", "set by pymavlink"])
def test_that_what_importing_pymavlink_sets_in_the_environment_does_not_decline_a_command(imported: dict) -> None:
    """pymavlink writes its defaults into the environment of whoever imports it first (the test
    process, in a whole suite; up, some time during a run): set or unset, they are the same import."""
    starter = WarmStarter()
    starter._sock = object()  # type: ignore[assignment]
    clean = {k: v for k, v in starter.env.items() if k not in ("MAVLINK20", "MAVLINK_DIALECT", "MASS_FLEET_JIT")}
    starter.env = {**clean, **imported}
    assert starter.takes([*CLI, "agent", "x.yaml"], clean)
    assert starter.takes([*CLI, "agent", "x.yaml"], {**clean, "MAVLINK20": "1", "MAVLINK_DIALECT": "all"})


def test_that_the_runner_starts_the_ordinary_way_once_the_starter_is_gone(tmp_path: Path) -> None:
    async def main() -> tuple[bool, bool, int, str]:
        starter = WarmStarter(subcommands=("router",), log_path=tmp_path / "starter.log")
        async with ProcessRunner(tmp_path / "logs", warm=starter) as runner:
            await starter.open()
            first = await runner.start("first", "agent", [*CLI, "router", "--help"], warm=True)
            await first.wait()
            assert starter._process is not None
            starter._process.kill()
            async with asyncio.timeout(30):
                await starter.gone.wait()  # its socket closes when it dies
            second = await runner.start("second", "agent", [*CLI, "router", "--help"], warm=True)
            code = await second.wait()
            return first.record.warm, second.record.warm, code, (tmp_path / "logs" / "second.log").read_text()

    first_warm, second_warm, code, log = asyncio.run(main())
    assert first_warm and not second_warm
    assert code == 0 and "A Zenoh router for a fleet" in log


def test_that_a_child_of_a_starter_that_died_is_still_seen_to_exit(tmp_path: Path) -> None:
    """Its exit code went with the starter (255 says unknown), but the runner still hears it end."""
    argv = [*CLI, "router", "--listen", free_tcp_endpoint()]

    async def main() -> int:
        async with WarmStarter(subcommands=("router",), log_path=tmp_path / "starter.log") as starter:
            child = await starter.spawn(argv, dict(os.environ), None, LIMIT)
            assert child is not None and starter._process is not None
            async with asyncio.timeout(30):
                await child.stdout.readline()  # listening
            starter._process.kill()
            async with asyncio.timeout(30):
                await starter.gone.wait()
            assert child.returncode is None  # still running, now nobody's child but init's
            os.kill(child.pid, signal.SIGTERM)
            async with asyncio.timeout(30):
                return await child.wait()

    assert asyncio.run(main()) == 255
