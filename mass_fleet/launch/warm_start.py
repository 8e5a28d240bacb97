"""Companions forked from one process that has already imported them: a fleet starts in a fraction of the CPU.

Every companion is ``python -m mass_fleet.cli agent ...``, and 0.8-0.9 s of CPU of each start is
Python importing numpy, pymavlink, pydantic and our modules (``python -X importtime``; this 2-core
machine), the same modules every time: for a 7-agent fleet that is 6 s of CPU before anything
flies, 17 s for hex_19. ``up`` therefore starts one *warm starter* first, which imports them once
and then forks each companion from itself, as Android's zygote and CPython's ``forkserver`` do. A
forked companion is still its own process, in its own session, with its own stdout pipe, its own
environment and working directory, and its own command line in ``ps`` (setproctitle); only the
import is shared. The world (``mass-fleet world``) is forked the same way. On a companion
computer there is one agent and nothing to share, so ``mass-fleet agent`` started by hand is
unchanged.

What must hold for a fork to be the same process as an exec (the starter refuses the rest, and the
caller then starts the command the ordinary way):
- nothing in the starter has threads or sockets a child could inherit half-used: it imports no
  Zenoh (whose runtime starts at the first session, in the child) and runs numpy's BLAS on one
  thread; it is one thread, waiting on its socket and on SIGCHLD;
- what modules read from the environment when they are imported is what the child would have read:
  a request whose environment differs from the starter's in :data:`IMPORT_TIME_ENV` is refused;
- the child leaves as an interpreter does: non-daemon threads joined, ``atexit`` run, streams
  flushed, and the exit code (or ``-N`` for signal N) reported back by the starter, which is the
  child's parent and reaps it.

The wire between the caller and the starter is a ``SOCK_SEQPACKET`` pair: a request is one JSON
message carrying the child's stdout pipe as a file descriptor (``SCM_RIGHTS``); the starter
answers ``{"pid": N}`` and later ``{"exited": N, "code": C}``.
"""

from __future__ import annotations

import asyncio
import atexit
import contextlib
import gc
import importlib
import json
import logging
import os
import selectors
import signal
import socket
import sys
import threading
import traceback
from collections.abc import Mapping, Sequence
from typing import Any

from mass_fleet.launch.priority import pass_on_niceness

_log = logging.getLogger(__name__)

IMPORT_TIME_ENV = ("MASS_FLEET_JIT", "MAVLINK20", "MAVLINK_DIALECT", "PYTHONPATH", "PYTHONHASHSEED",
                   "PYTHONOPTIMIZE", "PYTHONDONTWRITEBYTECODE", "NUMBA_DISABLE_JIT")
"""Environment read when the warm modules are imported (or by the interpreter at its start): a
child must see the values the starter imported them under."""
IMPORT_DEFAULTS = {"MASS_FLEET_JIT": "0", "MAVLINK20": "1", "MAVLINK_DIALECT": "all"}
"""What an unset variable of :data:`IMPORT_TIME_ENV` amounts to: ``mass-fleet agent`` and ``world``
set the JIT off, our MAVLink link sets MAVLINK20 before pymavlink is imported, and pymavlink picks
the ``all`` dialect. The last two also land in the environment of whichever process imports
pymavlink first, so a caller that did only after starting the starter still matches it."""
WARM_MODULES = ("mass_fleet.cli", "mass_fleet.agent.node", "mass_fleet.comms.zenoh_config",
                "mass_fleet.config.loader", "mass_fleet.security", "mass_fleet.world.conductor",
                "mass_fleet.world.vehicle_control")
"""What ``mass-fleet agent`` and ``mass-fleet world`` import before they fly, but Zenoh's extension
(see the module docstring)."""
STARTER_ENV = {"MASS_FLEET_JIT": "0", "OPENBLAS_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
"""The starter's own environment on top of the caller's: the JIT off as the agent and world commands set it,
BLAS without a thread pool to fork, unbuffered output as every child of the runner has."""
_STARTER_MAIN = "from mass_fleet.launch.warm_start import main; main()"
"""Not ``-m``: the package imports this module before runpy could run it as ``__main__``."""
_MAX_MESSAGE = 1 << 20
_READY = b'{"ready": true}'


# ---------------------------------------------------------------------------------- the starter
def serve(sock: socket.socket) -> None:
    """The starter's loop: fork a child per request, report each child's exit; return at EOF."""
    for name in WARM_MODULES:
        __import__(name)
    threads = len(os.listdir("/proc/self/task"))
    if threads != 1:  # a thread that a fork would leave behind holding who knows what lock
        print(f"warm starter: {threads} threads after the imports, not forking", file=sys.stderr)
        return
    _set_title(["mass-fleet", "warm-starter"])  # also claims the environment's memory for the children's titles
    gc.collect()
    gc.freeze()  # the imported objects stay out of the children's collections: fewer pages copied
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)  # a handler, so SIGCHLD writes the wakeup fd
    sel = selectors.DefaultSelector()
    sel.register(sock, selectors.EVENT_READ, "request")
    sel.register(wake_r, selectors.EVENT_READ, "sigchld")
    sock.send(_READY)
    while True:
        for key, _ in sel.select():
            if key.data == "sigchld":
                with contextlib.suppress(BlockingIOError):
                    os.read(wake_r, 4096)
                _reap(sock)
                continue
            message, fds, _flags, _addr = socket.recv_fds(sock, _MAX_MESSAGE, 2)
            if not message:
                return
            try:
                request = json.loads(message)
                if len(fds) != 1:
                    raise ValueError(f"{len(fds)} file descriptors with the request, not its stdout alone")
                pid = os.fork()
            except Exception as exc:  # noqa: BLE001 - a bad request is answered, never fatal
                for fd in fds:
                    os.close(fd)
                sock.send(json.dumps({"error": f"{type(exc).__name__}: {exc}"}).encode())
                continue
            if pid == 0:
                _child(request, fds[0], [sock.fileno(), wake_r, wake_w], sel)
            for fd in fds:
                os.close(fd)
            sock.send(json.dumps({"pid": pid}).encode())


def _reap(sock: socket.socket) -> None:
    while True:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        sock.send(json.dumps({"exited": pid, "code": os.waitstatus_to_exitcode(status)}).encode())


def _child(request: dict[str, Any], stdout_fd: int, close_fds: list[int], sel: selectors.BaseSelector) -> None:
    """In the fork: become the requested ``python -m mass_fleet.cli ...`` process; never returns."""
    code: int = 1
    try:
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        sel.close()
        for fd in close_fds:
            with contextlib.suppress(OSError):
                os.close(fd)
        os.setsid()
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.dup2(stdout_fd, 1)
        os.dup2(stdout_fd, 2)
        os.close(devnull)
        os.close(stdout_fd)
        passed = pass_on_niceness(os.getpid())  # the new session's CPU share, as the runner gives an exec'd child
        if passed is not None and passed.error is not None:
            print(f"warm start: this session kept the CPU share of nice 0, not nice {passed.nice} ({passed.error})",
                  file=sys.stderr)
        argv: list[str] = request["argv"]
        _set_title(argv)  # before the environment changes: setproctitle writes over its first copy
        if request.get("cwd"):
            os.chdir(request["cwd"])
        os.environ.clear()
        os.environ.update(request["env"])
        args = argv[3:]
        cli = importlib.import_module(argv[2])  # by name, as python -m does: imported already, by serve()
        sys.argv = [cli.__file__ or argv[2], *args]
        try:
            cli.main.main(args=args, prog_name=f"python -m {argv[2]}")  # what click says for the exec'd command
            code = 0
        except SystemExit as exc:
            code = _exit_code(exc.code)
        except KeyboardInterrupt:
            code = -signal.SIGINT  # the interpreter dies by the signal, after its cleanup (below)
        except BaseException:  # noqa: BLE001 - printed, as the interpreter would
            traceback.print_exc()
            code = 1
        for thread in threading.enumerate():
            if thread is not threading.current_thread() and not thread.daemon:
                thread.join()
        atexit._run_exitfuncs()
    except BaseException:  # noqa: BLE001 - the child must never return into the starter's loop
        with contextlib.suppress(Exception):
            traceback.print_exc()
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        if code == -signal.SIGINT:
            signal.signal(signal.SIGINT, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGINT)
        os._exit(code)


def _exit_code(code: object) -> int:
    """``SystemExit.code`` as the interpreter turns it into an exit status."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code & 0xFF
    print(code, file=sys.stderr)
    return 1


def _set_title(argv: Sequence[str]) -> None:
    """``ps`` shows the command the child stands for, not the starter's (when setproctitle is there)."""
    try:
        from setproctitle import setproctitle
    except ImportError:
        return
    setproctitle(" ".join(argv))


def main() -> None:
    """The starter process (``python -c _STARTER_MAIN FD``): serve on the inherited socket ``FD``."""
    sock = socket.socket(fileno=int(sys.argv[1]))
    try:
        serve(sock)
    except (BrokenPipeError, ConnectionResetError):
        pass  # the caller is gone: its children were its to stop


# ---------------------------------------------------------------------------------- the caller
class WarmProcess:
    """A forked child, as the runner sees a process: ``pid``, ``stdout``, ``returncode``, ``wait()``."""

    def __init__(self, pid: int, stdout: asyncio.StreamReader) -> None:
        self.pid = pid
        self.stdout = stdout
        self.returncode: int | None = None
        self._exited = asyncio.Event()

    async def wait(self) -> int:
        await self._exited.wait()
        assert self.returncode is not None
        return self.returncode

    def _exit(self, code: int) -> None:
        if self.returncode is None:
            self.returncode = code
            self._exited.set()


class WarmStarter:
    """The caller's side: start the starter, ask it for children, hear their exits.

    :meth:`spawn` returns None when the starter declines a command (another interpreter, another
    subcommand, an import-time environment of its own) or is not there (it failed to start, or
    died): the caller then starts the command the ordinary way. Use as ``async with``.
    """

    def __init__(self, python: str = sys.executable, subcommands: Sequence[str] = ("agent", "world"),
                 log_path: str | os.PathLike[str] | None = None) -> None:
        self.python = python
        self.subcommands = tuple(subcommands)
        self.log_path = log_path
        self.env = {**os.environ, **STARTER_ENV}
        self.started = 0
        """Children forked so far."""
        self._sock: socket.socket | None = None
        self._process: asyncio.subprocess.Process | None = None
        self._ready: asyncio.Future[bool] | None = None
        self._reply: asyncio.Future[dict[str, Any]] | None = None
        self._lock = asyncio.Lock()
        self._children: dict[int, WarmProcess] = {}
        self._exits: dict[int, int] = {}
        """Exits heard before the pid's reply was read (a child that exits at once)."""
        self._gone = False
        self.gone = asyncio.Event()
        """Set once the starter is gone (or never started): every command then starts by exec."""

    async def open(self) -> None:
        """Start the starter (its imports run in the background; :meth:`spawn` waits for them)."""
        loop = asyncio.get_running_loop()
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        log = open(self.log_path or os.devnull, "ab")  # noqa: SIM115 - closed below, the child has its own
        try:
            self._process = await asyncio.create_subprocess_exec(
                self.python, "-c", _STARTER_MAIN, str(theirs.fileno()),
                pass_fds=(theirs.fileno(),), stdin=asyncio.subprocess.DEVNULL, stdout=log, stderr=log,
                env=self.env, start_new_session=True)
        except OSError as exc:
            ours.close()
            self._gone = True
            self.gone.set()
            _log.warning("warm starter not started (%s): every command starts the ordinary way", exc)
            return
        finally:
            theirs.close()
            log.close()
        ours.setblocking(False)
        self._sock = ours
        self._ready = loop.create_future()
        loop.add_reader(ours.fileno(), self._on_message)

    def takes(self, argv: Sequence[str], env: Mapping[str, str]) -> bool:
        """True if a fork of the starter is this command in this environment (module docstring)."""
        return (not self._gone and self._sock is not None and len(argv) > 3 and argv[0] == self.python
                and list(argv[1:3]) == ["-m", "mass_fleet.cli"] and argv[3] in self.subcommands
                and all(_effective(env, name) == _effective(self.env, name) for name in IMPORT_TIME_ENV))

    async def spawn(self, argv: Sequence[str], env: Mapping[str, str], cwd: str | os.PathLike[str] | None,
                    limit: int) -> WarmProcess | None:
        """Fork ``argv`` (a ``python -m mass_fleet.cli ...`` line) with stdout and stderr on a new
        pipe; None if the starter declines it or is gone."""
        if not self.takes(argv, env):
            return None
        assert self._sock is not None and self._ready is not None
        loop = asyncio.get_running_loop()
        async with self._lock:
            if not await self._ready or self._gone:
                return None
            read_fd, write_fd = os.pipe()
            try:
                self._reply = loop.create_future()
                request = {"argv": list(argv), "env": dict(env), "cwd": None if cwd is None else os.fspath(cwd)}
                socket.send_fds(self._sock, [json.dumps(request).encode()], [write_fd])
                reply = await self._reply
            except OSError as exc:
                os.close(read_fd)
                self._give_up(f"cannot reach it: {exc}")
                return None
            finally:
                os.close(write_fd)
            if "pid" not in reply:
                os.close(read_fd)
                _log.warning("warm starter refused %s: %s", argv[3], reply.get("error", reply))
                return None
            reader = asyncio.StreamReader(limit=limit)
            await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(reader), os.fdopen(read_fd, "rb", 0))
            child = WarmProcess(reply["pid"], reader)
            self._children[child.pid] = child
            if child.pid in self._exits:
                child._exit(self._exits.pop(child.pid))
            self.started += 1
            return child

    def _on_message(self) -> None:
        assert self._sock is not None
        while True:
            try:
                data = self._sock.recv(_MAX_MESSAGE)
            except BlockingIOError:
                return
            except OSError as exc:
                self._give_up(str(exc))
                return
            if not data:
                self._give_up("it exited")
                return
            message = json.loads(data)
            if message.get("ready"):
                if self._ready is not None and not self._ready.done():
                    self._ready.set_result(True)
            elif "exited" in message:
                pid, code = int(message["exited"]), int(message["code"])
                if pid in self._children:
                    self._children.pop(pid)._exit(code)
                else:
                    self._exits[pid] = code
            elif self._reply is not None and not self._reply.done():
                self._reply.set_result(message)

    def _give_up(self, why: str) -> None:
        """The starter is gone: later commands start the ordinary way; its children can no longer
        be reaped by it, so each is watched until it is gone (its exit code unknown: 255)."""
        if self._gone:
            return
        self._gone = True
        self.gone.set()
        if self._sock is not None:
            with contextlib.suppress(Exception):
                asyncio.get_running_loop().remove_reader(self._sock.fileno())
        if self._ready is not None and not self._ready.done():
            self._ready.set_result(False)
        if self._reply is not None and not self._reply.done():
            self._reply.set_result({"error": why})
        if self._children:
            _log.error("warm starter gone (%s) with %d children running", why, len(self._children))
            for child in list(self._children.values()):
                asyncio.get_running_loop().create_task(_watch_orphan(child))

    async def close(self) -> None:
        """End the starter (its children are the caller's to stop first) and wait for it."""
        if self._sock is not None:
            with contextlib.suppress(Exception):
                asyncio.get_running_loop().remove_reader(self._sock.fileno())
            self._sock.close()
        self._gone = True
        self.gone.set()
        if self._process is not None and self._process.returncode is None:
            try:
                async with asyncio.timeout(5.0):
                    await self._process.wait()
            except TimeoutError:
                self._process.kill()
                await self._process.wait()

    async def __aenter__(self) -> WarmStarter:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()


def _effective(env: Mapping[str, str], name: str) -> str | None:
    return env.get(name, IMPORT_DEFAULTS.get(name))


async def _watch_orphan(child: WarmProcess) -> None:
    """Until ``child`` is gone (a pidfd is readable once the process has exited, parent or not)."""
    loop = asyncio.get_running_loop()
    try:
        fd = os.pidfd_open(child.pid)
    except (OSError, AttributeError):
        child._exit(255)
        return
    gone = loop.create_future()
    loop.add_reader(fd, lambda: gone.done() or gone.set_result(None))
    try:
        await gone
    finally:
        loop.remove_reader(fd)
        os.close(fd)
    child._exit(255)

