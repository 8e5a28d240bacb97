"""ProcessRunner: readiness with a deadline, logs, exit codes, terminate->kill, no orphans."""

from __future__ import annotations

import asyncio
import re
import time
from pathlib import Path

import pytest
from launch_helpers import gone_within, ignores_sigterm, never_ready, ready_then_exit, ready_then_hang, with_grandchild

from mass_fleet.launch.errors import ChildExited, LaunchError, ReadinessTimeout
from mass_fleet.launch.processes import ProcessRunner, pid_alive


def test_that_a_ready_line_is_found_and_output_goes_to_the_log_and_the_echo(tmp_path: Path) -> None:
    echoed: list[tuple[str, str]] = []

    async def main() -> tuple[str, int, list[str]]:
        async with ProcessRunner(tmp_path / "logs", echo=lambda n, line: echoed.append((n, line))) as runner:
            child = await runner.start("fake-1", "fake", ready_then_exit(0, ready="ready port=4242"))
            match = await child.wait_for_line(r"^ready port=(\d+)", timeout_s=10)
            code = await child.wait()
            return match[1], code, child.last_lines()

    port, code, tail = asyncio.run(main())
    assert port == "4242"
    assert code == 0
    assert tail == ["booting", "ready port=4242", "bye"]  # stderr merged in order
    assert (tmp_path / "logs" / "fake-1.log").read_text() == "booting\nready port=4242\nbye\n"
    assert ("fake-1", "ready port=4242") in echoed


def test_that_a_child_that_never_gets_ready_times_out_with_its_last_lines(tmp_path: Path) -> None:
    async def main() -> tuple[ReadinessTimeout, float, int]:
        async with ProcessRunner(tmp_path) as runner:
            child = await runner.start("slow", "fake", never_ready())
            t0 = time.monotonic()
            with pytest.raises(ReadinessTimeout) as info:
                await child.wait_for_line("^ready", timeout_s=1.0)
            return info.value, time.monotonic() - t0, child.pid

    error, waited_s, pid = asyncio.run(main())
    assert 0.9 <= waited_s < 5.0
    assert error.name == "slow"
    assert error.last_lines == ["booting forever"]
    assert not pid_alive(pid)  # leaving the runner stopped it


def test_that_a_child_exiting_before_ready_raises_child_exited_with_its_code(tmp_path: Path) -> None:
    async def main() -> ChildExited:
        async with ProcessRunner(tmp_path) as runner:
            child = await runner.start("crash", "fake", ready_then_exit(3, ready="not it"))
            with pytest.raises(ChildExited) as info:
                await child.wait_for_line("^ready", timeout_s=10)
            assert child.returncode == 3
            return info.value

    error = asyncio.run(main())
    assert error.exit_code == 3
    assert error.last_lines[-1] == "bye"


def test_that_stop_escalates_to_sigkill_for_a_child_ignoring_sigterm(tmp_path: Path) -> None:
    async def main() -> tuple[list[int], list[object]]:
        async with ProcessRunner(tmp_path) as runner:
            stubborn = await runner.start("stubborn", "fake", ignores_sigterm())
            polite = await runner.start("polite", "fake", ready_then_hang())
            for child in (stubborn, polite):
                await child.wait_for_line("^ready", timeout_s=10)
            t0 = time.monotonic()
            await runner.stop(runner.children, grace_s=0.5)
            elapsed = time.monotonic() - t0
            assert 0.4 <= elapsed < 5.0
            return [c.pid for c in runner.children], [c.record for c in runner.children]

    pids, records = asyncio.run(main())
    stubborn, polite = records
    assert stubborn.exit_code == -9 and stubborn.killed and stubborn.stopped_by_supervisor  # type: ignore[attr-defined]
    assert polite.exit_code == -15 and not polite.killed and polite.stopped_by_supervisor  # type: ignore[attr-defined]
    assert [pid_alive(pid) for pid in pids] == [False, False]


def test_that_stopping_a_child_also_ends_its_grandchildren(tmp_path: Path) -> None:
    async def main() -> tuple[int, int]:
        async with ProcessRunner(tmp_path) as runner:
            child = await runner.start("parent", "fake", with_grandchild())
            grandchild = int((await child.wait_for_line(r"^grandchild (\d+)", timeout_s=10))[1])
            await child.wait_for_line("^ready", timeout_s=10)
            assert pid_alive(grandchild)
            return child.pid, grandchild

    pid, grandchild = asyncio.run(main())
    assert not pid_alive(pid)
    assert gone_within(grandchild, 10.0)  # killed with its group; not our child, so it dies a moment later


def test_that_an_exception_in_the_supervisor_still_stops_every_child(tmp_path: Path) -> None:
    pids: list[int] = []

    async def main() -> None:
        async with ProcessRunner(tmp_path) as runner:
            for i in range(3):
                child = await runner.start(f"c{i}", "fake", ready_then_hang())
                pids.append(child.pid)
            await runner.children[-1].wait_for_line("^ready", timeout_s=10)
            raise RuntimeError("supervisor bug")

    with pytest.raises(RuntimeError, match="supervisor bug"):
        asyncio.run(main())
    assert len(pids) == 3
    assert not any(pid_alive(pid) for pid in pids)


def test_that_exits_are_queued_in_order_with_records(tmp_path: Path) -> None:
    async def main() -> list[tuple[str, int | None]]:
        async with ProcessRunner(tmp_path) as runner:
            await runner.start("hang", "fake", ready_then_hang())
            await runner.start("three", "fake", ready_then_exit(3))
            first = await asyncio.wait_for(runner.exits.get(), 10)
            await runner.stop_all(grace_s=2)
            second = await asyncio.wait_for(runner.exits.get(), 10)
            return [(c.name, c.record.exit_code) for c in (first, second)]

    assert asyncio.run(main()) == [("three", 3), ("hang", -15)]


def test_that_child_names_must_be_unique_and_file_safe(tmp_path: Path) -> None:
    async def main() -> None:
        async with ProcessRunner(tmp_path) as runner:
            first = await runner.start("a", "fake", ready_then_exit(0))
            assert await first.wait() == 0
            with pytest.raises(LaunchError, match="unique"):
                await runner.start("a", "fake", ready_then_exit(0))
            with pytest.raises(LaunchError, match="file-name safe"):
                await runner.start("../x", "fake", ready_then_exit(0))
            with pytest.raises(LaunchError, match="cannot start"):
                await runner.start("missing", "fake", [str(tmp_path / "no-such-binary")])

    asyncio.run(main())
    assert re.fullmatch(r"booting\nready fake\nbye\n", (tmp_path / "a.log").read_text())
