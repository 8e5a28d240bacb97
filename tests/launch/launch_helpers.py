"""Small fake children for the launcher tests: each a ``[python, "-c", SCRIPT]`` command."""

from __future__ import annotations

import os
import sys
from pathlib import Path

PAUSE = "import signal\nwhile True: signal.pause()\n"


def script(body: str) -> list[str]:
    """``[python, -c, body]``."""
    return [sys.executable, "-c", body]


def ready_then_exit(code: int, *, ready: str = "ready fake") -> list[str]:
    return script(f"import sys\nprint('booting')\nprint({ready!r})\nprint('bye', file=sys.stderr)\nsys.exit({code})\n")


def ready_then_hang(ready: str = "ready fake") -> list[str]:
    return script(f"print('booting')\nprint({ready!r})\n" + PAUSE)


def ignores_sigterm(ready: str = "ready stubborn", fifo: Path | None = None) -> list[str]:
    """Ignores SIGTERM; then prints ``ready`` and, if given, opens ``fifo`` for writing (which
    releases a child blocked in :func:`after_fifo`)."""
    meet = f"open({str(fifo)!r}, 'w').close()\n" if fifo is not None else ""
    return script(f"import signal\nsignal.signal(signal.SIGTERM, signal.SIG_IGN)\n{meet}print({ready!r}, flush=True)\n" + PAUSE)


def after_fifo(fifo: Path, body: str) -> list[str]:
    """Runs ``body`` once another child opens ``fifo`` (a named pipe the test made): opening it for
    reading blocks until a writer opens it, so this child acts only after the other is set up."""
    return script(f"import sys\nopen({str(fifo)!r}).close()\n" + body)


def never_ready() -> list[str]:
    return script("print('booting forever')\n" + PAUSE)


def with_grandchild() -> list[str]:
    """Prints ``grandchild PID`` for a process it started, then ``ready``, then hangs."""
    return script(
        "import subprocess, sys\n"
        "p = subprocess.Popen([sys.executable, '-c', 'import signal\\nwhile True: signal.pause()'])\n"
        "print(f'grandchild {p.pid}')\nprint('ready parent')\n" + PAUSE
    )


def fake_sim_vehicles(count: int, *, control_port: int = 5555, ready: bool = True) -> list[str]:
    """Prints sim-vehicles' startup lines (or never ``ready``), then hangs until SIGTERM."""
    lines = [f"vehicle {i} sysid={i + 1} api=127.0.0.1:0->127.0.0.1:1" for i in range(count)]
    lines.append(f"control 127.0.0.1:{control_port}")
    if ready:
        lines.append(f"ready count={count} autopilot=px4 clock=external physics_hz=250")
    return script("".join(f"print({line!r})\n" for line in lines) + PAUSE)


class FakeCommands:
    """A FleetCommands stand-in: fixed fake argv per role; agent argv per id (default: hang)."""

    def __init__(self, *, sim: list[str] | None = None, world: list[str] | None = None,
                 agents: dict[int, list[str]] | None = None, agent_default: list[str] | None = None) -> None:
        self.sim, self.world_argv, self.agents = sim, world or ready_then_hang(), agents or {}
        self.agent_default = agent_default or ready_then_hang()
        self.seen: dict[str, object] = {}

    def sim_vehicles(self, plan: object) -> list[str]:
        self.seen["plan"] = plan
        return self.sim or fake_sim_vehicles(plan.agent_count)  # type: ignore[attr-defined]

    def world(self, plan: object, vehicles_control: str) -> list[str]:
        self.seen["vehicles_control"] = vehicles_control
        return self.world_argv

    def agent(self, plan: object, agent_id: int) -> list[str]:
        return self.agents.get(agent_id, self.agent_default)


def gone_within(pid: int, timeout_s: float) -> bool:
    """True once ``pid`` has exited (or was never there), waiting on its pidfd up to ``timeout_s``.

    For a process that is not our child (a grandchild), SIGKILL is delivered asynchronously: it
    may still be running for a moment after the signal was sent.
    """
    import select

    from mass_fleet.launch.processes import pid_alive

    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return True
    try:
        select.select([fd], [], [], timeout_s)
    finally:
        os.close(fd)
    return not pid_alive(pid)
