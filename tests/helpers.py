"""Domain helpers shared by the tests."""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"


def scenario_text(name: str = "static_mapf") -> str:
    return (SCENARIOS / f"{name}.yaml").read_text()


def assert_vec_close(actual: np.ndarray, expected: np.ndarray, atol: float) -> None:
    actual, expected = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    err = float(np.max(np.abs(actual - expected))) if actual.size else 0.0
    assert actual.shape == expected.shape, f"shape {actual.shape} != {expected.shape}"
    assert err <= atol, f"max |difference| {err:.3g} > {atol:.3g}:\nactual   {actual}\nexpected {expected}"


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago, below the ephemeral range
    (mass_fleet/free_ports.py), so that no other process's ``:0`` bind takes it before the test binds it."""
    import socket

    from mass_fleet.free_ports import free_port

    return free_port(socket.SOCK_DGRAM)


def stop_process(proc: subprocess.Popen, grace_s: float = 10.0) -> None:
    """SIGTERM, then SIGKILL after ``grace_s``; returns once the process is gone."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(grace_s)


@contextmanager
def zenoh_router() -> Iterator[str]:
    """A Zenoh router in this process on a free 127.0.0.1 port (multicast scouting off, as every
    config the project opens); yields its endpoint and closes it after."""
    from mass_fleet.comms.zenoh_config import ZenohEndpoint, free_tcp_endpoint, open_session

    endpoint = free_tcp_endpoint()
    router = open_session(ZenohEndpoint(mode="router", listen=(endpoint,)))
    try:
        yield endpoint
    finally:
        router.close()
