"""A small asyncio process runner: named children, logged output, readiness lines, clean stops.

Shape of SKY ap-swarm-launcher's ``async_process_runner``: every child has a name; its stdout and
stderr (merged) go line by line to ``<log_dir>/<name>.log`` and, optionally, to an ``echo`` sink
with a ``[name]`` prefix; a caller can wait for a line matching a pattern with a deadline (the
pipe is read as lines arrive, nothing sleeps); stopping sends SIGTERM, then SIGKILL after a grace
period. Each child runs in its own session (process group), so a Ctrl-C on the terminal reaches
only the supervisor, which then stops the children in order, and the whole group of a child
(grandchildren included) is signalled and swept. A session is also the kernel's unit of CPU share
(autogroup scheduling), so a niced runner gives each child's session its nice value
(launch/priority.py's ``pass_on_niceness``).

The runner is an async context manager: leaving it, by return, exception or cancellation, stops
every child still running. :meth:`ProcessRunner.kill_all_now` is the synchronous last resort.
With a :class:`~mass_fleet.launch.warm_start.WarmStarter`, a child started ``warm=True`` is forked
from it when it takes the command (same pipe, session and signals), else started as always.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import logging
import os
import re
import signal
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mass_fleet.launch.errors import ChildExited, LaunchError, ReadinessTimeout
from mass_fleet.launch.priority import pass_on_niceness
from mass_fleet.launch.warm_start import WarmProcess, WarmStarter

EchoSink = Callable[[str, str], None]
"""``echo(name, line)``: where echoed child output goes (the line has no trailing newline)."""

_log = logging.getLogger(__name__)
_STREAM_LIMIT = 1 << 20
"""The longest line a child's output is read in (a longer one is read in pieces)."""
_HEAD_LINES = 2000
"""Lines kept from the start of each child's output, searched by :meth:`Child.wait_for_line`."""


@dataclass
class ChildRecord:
    """What run.json says about one child."""

    name: str
    role: str
    argv: list[str]
    log: str
    agent_id: int | None = None
    pid: int | None = None
    started_s: float | None = None
    """Seconds since the runner's start (monotonic) when the child was spawned."""
    ended_s: float | None = None
    exit_code: int | None = None
    """As ``Popen.returncode``: negative ``-N`` means killed by signal N."""
    stopped_by_supervisor: bool = False
    """True if the supervisor signalled the child while it was still running."""
    killed: bool = False
    """True if SIGTERM was not enough and SIGKILL was sent."""
    warm: bool = False
    """True if forked from the warm starter (launch/warm_start.py) rather than exec'd."""

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name, "role": self.role, "agent_id": self.agent_id, "pid": self.pid,
            "argv": self.argv, "exit_code": self.exit_code, "started_s": self.started_s,
            "ended_s": self.ended_s, "log": self.log, "stopped_by_supervisor": self.stopped_by_supervisor,
            "killed": self.killed, "warm": self.warm,
        }


class Child:
    """One running child; created by :meth:`ProcessRunner.start`."""

    def __init__(self, record: ChildRecord, process: asyncio.subprocess.Process | WarmProcess, log_file: IO[bytes],
                 echo: EchoSink | None, tail_lines: int, t0: float) -> None:
        self.record = record
        self.process = process
        self._log_file = log_file
        self._echo = echo
        self._t0 = t0
        self._head: list[str] = []
        self._tail: collections.deque[str] = collections.deque(maxlen=tail_lines)
        self._new_line = asyncio.Condition()
        self._eof = False
        self.exited = asyncio.Event()
        """Set once the child has exited and all of its output is in the log."""
        self._reader = asyncio.create_task(self._read(), name=f"read-{record.name}")
        self._watcher = asyncio.create_task(self._watch(), name=f"watch-{record.name}")

    @property
    def name(self) -> str:
        return self.record.name

    @property
    def pid(self) -> int:
        return self.process.pid

    @property
    def returncode(self) -> int | None:
        """Exit code once the child has exited (and its output is drained), else None."""
        return self.record.exit_code if self.exited.is_set() else None

    def last_lines(self) -> list[str]:
        """The last lines of output (at most ``tail_lines``)."""
        return list(self._tail)

    def lines(self) -> list[str]:
        """The first lines of output (at most 2000), e.g. to parse startup lines."""
        return list(self._head)

    async def wait_for_line(self, pattern: str | re.Pattern[str], timeout_s: float) -> re.Match[str]:
        """The first output line matching ``pattern`` (``re.search``), seen before or after the call.

        Raises :class:`ReadinessTimeout` after ``timeout_s`` and :class:`ChildExited` if the child's
        output ends (it exited) without such a line.
        """
        regex = re.compile(pattern)
        index = 0
        try:
            async with asyncio.timeout(timeout_s):
                async with self._new_line:
                    while True:
                        while index < len(self._head):
                            match = regex.search(self._head[index])
                            index += 1
                            if match:
                                return match
                        if self._eof:
                            break
                        await self._new_line.wait()
                await self.exited.wait()
        except TimeoutError:
            raise ReadinessTimeout(self.name, f"no line matching {regex.pattern!r} within {timeout_s:g} s",
                                   self.last_lines()) from None
        raise ChildExited(self.name, self.record.exit_code or 0, self.last_lines())

    async def wait(self) -> int:
        """Wait until the child has exited and its output is drained; its exit code."""
        await self.exited.wait()
        assert self.record.exit_code is not None
        return self.record.exit_code

    async def _read(self) -> None:
        stream = self.process.stdout
        assert stream is not None
        try:
            while True:
                try:
                    raw = await stream.readline()
                except ValueError:  # a line longer than the stream limit: take what is there
                    raw = await stream.read(1 << 16)
                if not raw:
                    break
                self._log_file.write(raw)
                self._log_file.flush()
                line = raw.decode("utf-8", errors="replace").rstrip("\r\n")
                self._tail.append(line)
                if self._echo is not None:
                    self._echo(self.name, line)
                async with self._new_line:
                    if len(self._head) < _HEAD_LINES:
                        self._head.append(line)
                    self._new_line.notify_all()
        finally:
            async with self._new_line:
                self._eof = True
                self._new_line.notify_all()

    async def _watch(self) -> None:
        code = await self.process.wait()
        # Output can outlive the child (a grandchild holding the pipe): sweep its group first.
        _signal_group(self.pid, signal.SIGKILL)
        with contextlib.suppress(Exception):
            await self._reader
        self._log_file.close()
        self.record.exit_code = code
        self.record.ended_s = round(time.monotonic() - self._t0, 3)
        self.exited.set()


class ProcessRunner:
    """Starts named children and stops them all; use as ``async with ProcessRunner(log_dir) as r:``."""

    def __init__(self, log_dir: str | Path, *, echo: EchoSink | None = None, tail_lines: int = 40,
                 env: dict[str, str] | None = None, cwd: str | Path | None = None,
                 t0: float | None = None, warm: WarmStarter | None = None) -> None:
        self.log_dir = Path(log_dir)
        self.warm = warm
        self.echo = echo
        self.tail_lines = tail_lines
        self.env = env
        self.cwd = cwd
        self.t0 = time.monotonic() if t0 is None else t0
        self.children: list[Child] = []
        self._exit_reporters: list[asyncio.Task[None]] = []
        self.exits: asyncio.Queue[Child] = asyncio.Queue()
        """Every child, put here once it has exited (in exit order)."""

    @property
    def records(self) -> list[ChildRecord]:
        return [child.record for child in self.children]

    async def start(self, name: str, role: str, argv: Sequence[str], *, agent_id: int | None = None,
                    env: dict[str, str] | None = None, cwd: str | Path | None = None, warm: bool = False) -> Child:
        """Spawn ``argv`` as child ``name`` (a file-name-safe string, unique in this runner); with
        ``warm``, forked from the runner's warm starter if it takes the command."""
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", name) or any(c.name == name for c in self.children):
            raise LaunchError(f"child name {name!r} must be unique and file-name safe")
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{name}.log"
        record = ChildRecord(name=name, role=role, argv=list(argv), log=str(log_path), agent_id=agent_id)
        log_file = open(log_path, "ab")  # noqa: SIM115 - closed by Child once the output ends
        child_env = {**os.environ, **(self.env or {}), **(env or {}), "PYTHONUNBUFFERED": "1"}
        child_cwd = cwd if cwd is not None else self.cwd
        try:
            process: asyncio.subprocess.Process | WarmProcess | None = None
            if warm and self.warm is not None:
                process = await self.warm.spawn(argv, child_env, child_cwd, limit=_STREAM_LIMIT)
            if process is None:
                process = await asyncio.create_subprocess_exec(
                    *argv, stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.PIPE,
                    stderr=asyncio.subprocess.STDOUT, start_new_session=True, limit=_STREAM_LIMIT,
                    env=child_env, cwd=child_cwd)
        except OSError as exc:
            log_file.close()
            raise LaunchError(f"{name}: cannot start {argv[0]!r}: {exc}") from exc
        record.pid = process.pid
        record.warm = isinstance(process, WarmProcess)
        passed = None if record.warm else pass_on_niceness(process.pid)  # a fork does it itself, after its setsid
        if passed is not None and passed.error is not None:
            _log.warning("%s: its session kept the CPU share of nice 0, not this process's nice %d (%s)",
                         name, passed.nice, passed.error)
        record.started_s = round(time.monotonic() - self.t0, 3)
        child = Child(record, process, log_file, self.echo, self.tail_lines, self.t0)
        self.children.append(child)
        self._exit_reporters.append(asyncio.create_task(self._report_exit(child), name=f"exit-{name}"))
        return child

    async def _report_exit(self, child: Child) -> None:
        await child.exited.wait()
        self.exits.put_nowait(child)

    def running(self) -> list[Child]:
        return [child for child in self.children if not child.exited.is_set()]

    async def stop(self, children: Iterable[Child], grace_s: float = 5.0) -> None:
        """SIGTERM each running child's group, SIGKILL what is left after ``grace_s``; all at once."""
        await asyncio.gather(*(self._stop_one(child, grace_s) for child in children))

    async def stop_all(self, grace_s: float = 5.0, order: Sequence[Iterable[str]] = ()) -> None:
        """Stop every child; roles in ``order[0]`` first, then ``order[1]``..., then the rest."""
        done: set[str] = set()
        for roles in order:
            wanted = set(roles)
            batch = [c for c in self.children if c.record.role in wanted and c.name not in done]
            await self.stop(batch, grace_s)
            done.update(c.name for c in batch)
        await self.stop([c for c in self.children if c.name not in done], grace_s)

    async def _stop_one(self, child: Child, grace_s: float) -> None:
        if not child.exited.is_set() and child.process.returncode is None:
            child.record.stopped_by_supervisor = True
            _signal_group(child.pid, signal.SIGTERM)
            try:
                async with asyncio.timeout(grace_s):
                    await child.process.wait()
            except TimeoutError:
                child.record.killed = True
                _signal_group(child.pid, signal.SIGKILL)
        await child.exited.wait()

    def kill_all_now(self) -> None:
        """Synchronous last resort (no event loop needed): SIGKILL every child's group."""
        for child in self.children:
            if child.process.returncode is None:
                child.record.stopped_by_supervisor = True
                child.record.killed = True
                _signal_group(child.pid, signal.SIGKILL)

    async def __aenter__(self) -> ProcessRunner:
        return self

    async def __aexit__(self, *exc: object) -> None:
        try:
            await asyncio.shield(self.stop_all())
        except BaseException:
            self.kill_all_now()
            raise
        finally:
            if self.warm is not None:
                await self.warm.close()


def _signal_group(pid: int, sig: int) -> None:
    """Signal the process group ``pid`` leads (each child is a session leader); ignore if gone."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pid, sig)


def pid_alive(pid: int) -> bool:
    """True if ``pid`` exists and is not a zombie (Linux ``/proc``; falls back to ``kill(pid, 0)``)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    except OSError:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        return True
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")
