"""Ports that were free a moment ago, drawn where no other process's ephemeral port can land.

A port found by binding to port 0 comes from the kernel's ephemeral range (32768-60999 on Linux),
which every ``:0`` bind and every outgoing TCP connection of every process draws from as well.
Released for the caller (or its child) to bind, it can be handed to one of those in between, and
the caller's bind fails with "Address already in use". So ports are drawn at random below that
range instead and probed by binding: only another caller drawing this way can take one in
between, and the draws of two such callers rarely meet.
"""

from __future__ import annotations

import random
import socket

BELOW_EPHEMERAL = (20000, 32000)
"""Where ports are drawn from: below the Linux ephemeral range, above the well-known services."""


def free_port(kind: int = socket.SOCK_STREAM, host: str = "127.0.0.1", *, attempts: int = 200,
              rng: random.Random | None = None) -> int:
    """A ``kind`` (SOCK_STREAM or SOCK_DGRAM) port on ``host`` that was free a moment ago (bound,
    then released), drawn from :data:`BELOW_EPHEMERAL`. Raises OSError after ``attempts`` taken ones."""
    rng = rng or random.Random()
    low, high = BELOW_EPHEMERAL
    for _ in range(attempts):
        port = rng.randint(low, high)
        with socket.socket(socket.AF_INET, kind) as sock:
            try:
                sock.bind((host, port))
            except OSError:
                continue
        return port
    raise OSError(f"no free port on {host} in {low}-{high} after {attempts} tries")
