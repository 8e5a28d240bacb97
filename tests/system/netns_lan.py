"""Machines made of Linux network namespaces on one private LAN, for the multi-machine tests.

A switch namespace holds a bridge; each host namespace has ``lo`` and ``eth0`` (one end of a veth
pair whose other end is a bridge port) with the address ``10.213.0.<k>/24``. Nothing joins the
test's own namespace: no veth end, no route, and a host has no default route, so a process in a
host reaches only the other hosts. IPv6 is off and ARP is replaced by static neighbour entries,
so the only frames on the LAN are the IPv4 unicast the processes send (and the interface
counters count exactly that). Every name carries the creating pid, so parallel runs do not meet.
"""

from __future__ import annotations

import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

SUBNET = "10.213.0"
"""A private /24 used only inside these namespaces."""

_PROBE_TCP = """
import socket, sys
hosts = sys.argv[1:]
with socket.socket() as s:
    s.bind((hosts[0], 0)); port = s.getsockname()[1]
    others = [socket.socket() for _ in hosts[1:]]
    for o, h in zip(others, hosts[1:]): o.bind((h, port))
    for o in others: o.close()
print(port)
"""
_PROBE_UDP_BLOCK = """
import socket, sys
count = int(sys.argv[1])
for _ in range(50):
    held = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM)]
    held[0].bind(("127.0.0.1", 0)); base = held[0].getsockname()[1]
    try:
        for port in range(base + 1, base + count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); held.append(s); s.bind(("127.0.0.1", port))
    except OSError:
        continue
    finally:
        for s in held: s.close()
    print(base); break
else:
    sys.exit("no free block")
"""


def netns_unavailable_reason() -> str | None:
    """Why this machine cannot build namespace hosts, or None if it can."""
    if os.geteuid() != 0:
        return "needs root to create network namespaces (ip netns add)"
    if shutil.which("ip") is None:
        return "needs iproute2's `ip` command"
    probe = f"mfprobe{os.getpid()}"
    done = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if done.returncode != 0:
        return f"`ip netns add` fails here: {done.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def _ip(*args: str) -> str:
    done = subprocess.run(["ip", *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {done.stderr.strip()}")
    return done.stdout


@dataclass(frozen=True)
class LinkCounters:
    """eth0's kernel counters of one host."""

    rx_bytes: int
    tx_bytes: int
    rx_packets: int
    tx_packets: int
    rx_multicast: int

    def __sub__(self, other: LinkCounters) -> LinkCounters:
        return LinkCounters(*(getattr(self, f) - getattr(other, f) for f in self.__dataclass_fields__))


class HostProcess:
    """One process started in a host: its output goes to a log file and is searchable as it arrives."""

    def __init__(self, name: str, argv: Sequence[str], log_path: Path, exits: queue.Queue[HostProcess],
                 cwd: Path) -> None:
        self.name = name
        self.log_path = log_path
        self._lines: list[str] = []
        self._new_line = threading.Condition()
        self._exits = exits
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(list(argv), cwd=cwd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        self._log: IO[str] = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed by the reader
        self._reader = threading.Thread(target=self._read, name=f"read-{name}", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for raw in self.proc.stdout:
            line = raw.decode("utf-8", "replace").rstrip("\n")
            self._log.write(line + "\n")
            self._log.flush()
            with self._new_line:
                self._lines.append(line)
                self._new_line.notify_all()
        self.proc.wait()
        self._log.close()
        with self._new_line:
            self._new_line.notify_all()
        self._exits.put(self)

    @property
    def returncode(self) -> int | None:
        return self.proc.poll()

    def text(self) -> str:
        with self._new_line:
            return "\n".join(self._lines)

    def tail(self, lines: int = 30) -> str:
        with self._new_line:
            return "\n".join(self._lines[-lines:])

    def wait_for_line(self, pattern: str, timeout_s: float) -> re.Match[str]:
        """The first output line matching ``pattern``; raises if the process ends or time runs out first."""
        regex = re.compile(pattern)
        seen = 0
        deadline = time.monotonic() + timeout_s
        with self._new_line:
            while True:
                for line in self._lines[seen:]:
                    if match := regex.search(line):
                        return match
                seen = len(self._lines)
                if not self._reader.is_alive():
                    raise AssertionError(f"{self.name} ended (code {self.proc.poll()}) before printing "
                                         f"/{pattern}/:\n{self.tail()}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"{self.name} did not print /{pattern}/ in {timeout_s:g} s:\n{self.tail()}")
                self._new_line.wait(left)

    def wait(self, timeout_s: float) -> int:
        """Exit code, once the process has ended and its output is all read."""
        self._reader.join(timeout_s)
        if self._reader.is_alive():
            raise AssertionError(f"{self.name} still running after {timeout_s:g} s:\n{self.tail()}")
        return self.proc.wait()

    def stop(self, grace_s: float = 5.0) -> None:
        """SIGTERM to its process group, SIGKILL after ``grace_s``; a no-op once it has ended."""
        for sig in (signal.SIGTERM, signal.SIGKILL):
            if self.proc.poll() is not None:
                break
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(grace_s)
            except subprocess.TimeoutExpired:
                continue
        self._reader.join(grace_s)


class Host:
    """One namespace of the LAN, standing for one machine."""

    def __init__(self, lan: NetnsLan, name: str, netns: str, address: str) -> None:
        self.lan, self.name, self.netns, self.address = lan, name, netns, address

    def exec_argv(self, argv: Sequence[str]) -> list[str]:
        return ["ip", "netns", "exec", self.netns, *argv]

    def run(self, argv: Sequence[str], timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
        """Run a short command in this host and return what it did."""
        return subprocess.run(self.exec_argv(argv), capture_output=True, text=True, timeout=timeout_s)

    def start(self, name: str, argv: Sequence[str]) -> HostProcess:
        """Start a long-running process in this host (stopped by the LAN's close at the latest)."""
        return self.lan.start(self, name, argv)

    def free_tcp_port(self, *hosts: str) -> int:
        """A TCP port free on every one of ``hosts`` (addresses of this host) a moment ago."""
        done = self.run([sys.executable, "-c", _PROBE_TCP, *(hosts or (self.address,))])
        if done.returncode != 0:
            raise RuntimeError(f"no free TCP port in {self.name}: {done.stderr}")
        return int(done.stdout)

    def free_udp_block(self, count: int) -> int:
        """The first of ``count`` consecutive UDP ports free on this host's 127.0.0.1 a moment ago."""
        done = self.run([sys.executable, "-c", _PROBE_UDP_BLOCK, str(count)])
        if done.returncode != 0:
            raise RuntimeError(f"no free UDP block in {self.name}: {done.stderr}")
        return int(done.stdout)

    def counters(self) -> LinkCounters:
        (link,) = json.loads(_ip("-n", self.netns, "-j", "-s", "link", "show", "dev", "eth0"))
        rx, tx = link["stats64"]["rx"], link["stats64"]["tx"]
        return LinkCounters(rx["bytes"], tx["bytes"], rx["packets"], tx["packets"], rx["multicast"])

    def routes(self) -> str:
        return _ip("-n", self.netns, "route", "show")


class NetnsLan:
    """A bridge in a switch namespace and hosts on it; ``close()`` stops their processes and removes all.

    Nothing is created until the first :meth:`add_host`, so building it inside ``try``/``finally``
    (or ``with``) cleans up whatever step fails.
    """

    def __init__(self, tag: str, log_dir: Path, cwd: Path) -> None:
        self.tag, self.log_dir, self.cwd = tag, log_dir, cwd
        self.hosts: list[Host] = []
        self.processes: list[HostProcess] = []
        self.exits: queue.Queue[HostProcess] = queue.Queue()
        self._namespaces: list[str] = []
        self._switch: str | None = None
        log_dir.mkdir(parents=True, exist_ok=True)

    @property
    def switch(self) -> str:
        """The switch namespace (made with the first host)."""
        if self._switch is None:
            self._switch = self._add_netns("sw")
            _ip("-n", self._switch, "link", "add", "name", "br0", "type", "bridge")
            _ip("-n", self._switch, "link", "set", "br0", "up")
        return self._switch

    def _add_netns(self, name: str) -> str:
        netns = f"{self.tag}-{name}"
        _ip("netns", "add", netns)
        self._namespaces.append(netns)
        for key in ("all", "default"):
            done = subprocess.run(["ip", "netns", "exec", netns, "sysctl", "-q", "-w", f"net.ipv6.conf.{key}.disable_ipv6=1"],
                                  capture_output=True, text=True)
            if done.returncode != 0:
                raise RuntimeError(f"cannot turn IPv6 off in {netns}: {done.stderr}")
        _ip("-n", netns, "link", "set", "lo", "up")
        return netns

    def add_host(self, name: str) -> Host:
        """A new host ``name`` with the next address, wired to the bridge, with static neighbours."""
        k = len(self.hosts) + 1
        switch = self.switch
        netns = self._add_netns(name)
        mac = f"02:13:00:00:00:{k:02x}"
        port = f"port-{name}"
        _ip("-n", switch, "link", "add", "name", port, "type", "veth", "peer", "name", "eth0", "netns", netns)
        _ip("-n", switch, "link", "set", port, "master", "br0")
        _ip("-n", switch, "link", "set", port, "up")
        _ip("-n", netns, "link", "set", "eth0", "address", mac, "arp", "off")
        _ip("-n", netns, "addr", "add", f"{SUBNET}.{k}/24", "dev", "eth0")
        _ip("-n", netns, "link", "set", "eth0", "up")
        host = Host(self, name, netns, f"{SUBNET}.{k}")
        for j, other in enumerate(self.hosts, start=1):
            _ip("-n", netns, "neigh", "add", other.address, "lladdr", f"02:13:00:00:00:{j:02x}", "dev", "eth0", "nud", "permanent")
            _ip("-n", other.netns, "neigh", "add", host.address, "lladdr", mac, "dev", "eth0", "nud", "permanent")
        self.hosts.append(host)
        return host

    def start(self, host: Host, name: str, argv: Sequence[str]) -> HostProcess:
        process = HostProcess(name, host.exec_argv(argv), self.log_dir / f"{name}.log", self.exits, self.cwd)
        self.processes.append(process)
        return process

    def stop_processes(self, since: int = 0) -> None:
        """Stop the processes started here from the ``since``-th on, newest first (SIGTERM, then SIGKILL)."""
        for process in reversed(self.processes[since:]):
            process.stop()

    def close(self) -> None:
        """Stop every process started here, then anything else left in the namespaces, then remove them."""
        self.stop_processes()
        for netns in self._namespaces:
            pids = subprocess.run(["ip", "netns", "pids", netns], capture_output=True, text=True).stdout.split()
            for pid in pids:  # only ever processes that live in our own namespaces
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
        for netns in reversed(self._namespaces):
            subprocess.run(["ip", "netns", "del", netns], capture_output=True)
        self._namespaces.clear()
        self._switch = None

    def __enter__(self) -> NetnsLan:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
