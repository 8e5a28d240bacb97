"""The conductor's control channel: newline-delimited JSON over TCP on 127.0.0.1.

Not MAVLink: this is the simulator's own side door (like Gazebo's world control). Each request
line gets exactly one response line, in order. This module only frames and parses; the server
decides what an op means. Bad JSON is answered with an error, never a crash.
"""

from __future__ import annotations

import json
import logging
import socket
from collections import deque
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger(__name__)
MAX_LINE_BYTES = 1 << 20


@dataclass
class Connection:
    """One conductor connection with its unparsed bytes and queued requests."""

    sock: socket.socket
    buf: bytearray = field(default_factory=bytearray)
    pending: deque[dict[str, Any]] = field(default_factory=deque)
    closed: bool = False

    def reply(self, obj: dict[str, Any]) -> None:
        if self.closed:
            return
        try:
            self.sock.setblocking(True)
            self.sock.sendall((json.dumps(obj, separators=(",", ":")) + "\n").encode())
            self.sock.setblocking(False)
        except OSError:
            self.closed = True


class ControlServer:
    """Listening socket plus connections; `read(conn)` turns bytes into queued requests."""

    def __init__(self, port: int) -> None:
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", port))
        self.listener.listen(8)
        self.listener.setblocking(False)
        self.port = self.listener.getsockname()[1]
        self.connections: dict[int, Connection] = {}

    def accept(self) -> Connection | None:
        try:
            sock, _ = self.listener.accept()
        except OSError:
            return None
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn = Connection(sock)
        self.connections[sock.fileno()] = conn
        return conn

    def read(self, conn: Connection) -> None:
        """Read what is available; queue each complete line (errors become error markers)."""
        try:
            data = conn.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:
            conn.closed = True
            return
        conn.buf += data
        while True:
            nl = conn.buf.find(b"\n")
            if nl < 0:
                if len(conn.buf) > MAX_LINE_BYTES:
                    conn.buf.clear()
                    conn.pending.append({"op": "__error__", "error": "line too long"})
                break
            line = bytes(conn.buf[:nl]).strip()
            del conn.buf[: nl + 1]
            if not line:
                continue
            try:
                req = json.loads(line)
                if not isinstance(req, dict):
                    raise ValueError("request must be a JSON object")
            except ValueError as err:
                req = {"op": "__error__", "error": f"bad request: {err}"}
            conn.pending.append(req)

    def drop(self, conn: Connection) -> None:
        self.connections.pop(conn.sock.fileno(), None)
        try:
            conn.sock.close()
        except OSError:
            pass

    def close(self) -> None:
        for conn in list(self.connections.values()):
            self.drop(conn)
        self.listener.close()
