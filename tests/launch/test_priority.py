"""The vehicles' CPU priority: asked of the kernel for a real process, and refusals reported, not raised."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mass_fleet.launch import priority
from mass_fleet.launch.priority import PriorityResult, give_priority, refusal_note


@pytest.fixture
def child():
    """A process in a session of its own, as the supervisor starts sim-vehicles; ends when its stdin closes."""
    proc = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE,
                            start_new_session=True)
    yield proc
    proc.stdin.close()
    proc.wait(10)


def test_that_the_kernel_gets_the_vehicles_nice_value_or_the_result_says_why_not(child):
    result = give_priority(child.pid, -5)
    if result.applied:  # root or CAP_SYS_NICE: the process (and its session's autogroup) run at -5
        assert os.getpriority(os.PRIO_PROCESS, child.pid) == -5
        group = Path(f"/proc/{child.pid}/autogroup")
        assert result.autogroup == group.exists()
        if result.autogroup:
            assert group.read_text().split()[-1] == "-5"
    else:
        assert result.error is not None and "setpriority" in result.error
        assert os.getpriority(os.PRIO_PROCESS, child.pid) == 0


def test_that_a_refused_setpriority_is_reported_with_a_note(monkeypatch):
    def refuse(_which, _who, _prio):
        raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(priority.os, "setpriority", refuse)
    result = give_priority(12345, -15)
    assert result == PriorityResult(12345, -15, applied=False, autogroup=False, error="setpriority: Operation not permitted")
    note = refusal_note([result])
    assert note is not None and "CAP_SYS_NICE" in note and "Operation not permitted" in note


def test_that_an_unwritable_autogroup_leaves_the_nice_value_and_says_so(monkeypatch, tmp_path):
    monkeypatch.setattr(priority.os, "setpriority", lambda *_: None)
    (tmp_path / "77" / "autogroup").mkdir(parents=True)  # a directory: the write fails
    result = give_priority(77, -15, proc=tmp_path)
    assert result.applied and not result.autogroup and result.error is not None and "autogroup" in result.error
    assert refusal_note([PriorityResult(1, -15, True, True), result]) is not None
    assert refusal_note([PriorityResult(1, -15, True, True)]) is None


def test_that_the_record_names_the_process_and_leaves_the_pid_to_run_json():
    # result.json holds it, and two identical lockstep runs must write the same bytes
    record = PriorityResult(4946, -15, applied=True, autogroup=True).record("sim-vehicles")
    assert record == {"process": "sim-vehicles", "nice": -15, "applied": True, "autogroup": True, "error": None}


def test_that_passing_on_niceness_writes_the_childs_autogroup_or_says_why_not(tmp_path):
    group = tmp_path / "42" / "autogroup"
    group.parent.mkdir()
    group.write_text("/autogroup-9 nice 0\n")
    assert priority.pass_on_niceness(42, nice=0, proc=tmp_path) is None  # nothing to pass on
    assert priority.pass_on_niceness(42, nice=7, proc=tmp_path) == PriorityResult(42, 7, applied=True, autogroup=True)
    assert group.read_text() == "7\n"
    group.chmod(0o444)
    refused = priority.pass_on_niceness(42, nice=7, proc=tmp_path)
    assert refused is not None and (refused.error is not None or os.geteuid() == 0)


NICED_RUNNER = """
import asyncio, sys
from pathlib import Path
from mass_fleet.comms.zenoh_config import free_tcp_endpoint
from mass_fleet.launch.processes import ProcessRunner
from mass_fleet.launch.warm_start import WarmStarter

async def main():
    logs = Path(sys.argv[1])
    async with WarmStarter(subcommands=("router",), log_path=logs / "starter.log") as starter, \\
            ProcessRunner(logs, warm=starter) as runner:
        execd = await runner.start("execd", "fake", [sys.executable, "-c", "import signal; signal.pause()"])
        forked = await runner.start("forked", "router", [sys.executable, "-m", "mass_fleet.cli", "router", "--listen",
                                                          free_tcp_endpoint()], warm=True)
        await forked.wait_for_line("router listening", timeout_s=30)  # after the fork's setsid and its own write
        for child in (execd, forked):
            print(child.record.warm, Path(f"/proc/{child.pid}/autogroup").read_text().split()[-1], flush=True)

asyncio.run(main())
"""


@pytest.mark.skipif(not Path("/proc/self/autogroup").exists(), reason="this kernel does not group by session")
def test_that_a_niced_runner_gives_the_session_of_each_child_exec_d_or_forked_its_nice_value(tmp_path):
    # given a runner at nice 7 (a process of its own: the test's nice value could not be lowered again)
    done = subprocess.run(["nice", "-n", "7", sys.executable, "-c", NICED_RUNNER, str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    # then each child's session (the kernel's unit of CPU share) is at nice 7, not at 0
    assert done.stdout.split("\n")[:2] == ["False 7", "True 7"], (done.stdout, done.stderr[-2000:])
