"""Free-port helper of the MAVLink tests (own module: test folders share one ``conftest`` name)."""

import socket


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (bound, then closed)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return int(port)
