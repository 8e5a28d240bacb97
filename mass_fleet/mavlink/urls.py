"""The companion's ``--vehicle URL``, parsed in one place into what pymavlink's
``mavutil.mavlink_connection`` wants.

Accepted schemes (nothing else):

* ``udpin://HOST:PORT``  listen on HOST:PORT; the PX4 SITL API-link convention (instance i sends
  to 127.0.0.1:14540+i). Replies go to whoever wrote to us.
* ``udpout://HOST:PORT`` send to HOST:PORT (e.g. PX4's own bound port); the vehicle answers the source.
* ``tcp://HOST:PORT``    TCP client (ArduPilot SITL SERIAL0 on 5760 + 10 i).
* ``serial:///dev/ttyACM0:921600``  serial device and baud rate (baud optional, default 921600,
  PX4's companion-link default).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

SCHEMES = ("udpin", "udpout", "tcp", "serial")
DEFAULT_SERIAL_BAUD = 921600
_HOST_RE = re.compile(r"^[A-Za-z0-9.\-]+$")


@dataclass(frozen=True)
class VehicleUrl:
    """A parsed vehicle URL. ``host``/``port`` for network schemes, ``device``/``baud`` for serial."""

    scheme: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0
    text: str = ""
    """The URL as given (for messages)."""

    @property
    def is_stream(self) -> bool:
        """True for byte-stream links (TCP, serial), where an EOF/close means the link is gone."""
        return self.scheme in ("tcp", "serial")

    def pymavlink_device(self) -> str:
        """The ``device`` argument of ``mavutil.mavlink_connection``."""
        if self.scheme == "serial":
            return self.device
        return f"{self.scheme}:{self.host}:{self.port}"

    def pymavlink_kwargs(self) -> dict[str, Any]:
        """Extra keyword arguments of ``mavutil.mavlink_connection`` for this scheme."""
        if self.scheme == "serial":
            return {"baud": self.baud}
        if self.scheme == "tcp":
            return {"autoreconnect": False, "retries": 0}
        return {}


def _bad(url: str, why: str) -> ValueError:
    return ValueError(f"bad vehicle URL {url!r}: {why} (expected udpin://HOST:PORT, udpout://HOST:PORT, "
                      f"tcp://HOST:PORT or serial:///dev/DEVICE[:BAUD])")


def _port(url: str, text: str) -> int:
    if not text.isdigit():
        raise _bad(url, f"port {text!r} is not a number")
    port = int(text)
    if not 1 <= port <= 65535:
        raise _bad(url, f"port {port} is outside 1..65535")
    return port


def parse_vehicle_url(url: str) -> VehicleUrl:
    """Parse a vehicle URL; raises ``ValueError`` naming the URL for anything not understood."""
    if not isinstance(url, str):
        raise TypeError(f"vehicle URL must be a str, not {type(url).__name__}")
    scheme, sep, rest = url.partition("://")
    if not sep:
        raise _bad(url, "missing scheme://")
    if scheme not in SCHEMES:
        raise _bad(url, f"unknown scheme {scheme!r}")
    if scheme == "serial":
        if not rest.startswith("/"):
            raise _bad(url, "serial device must be an absolute path")
        device, baud = rest, DEFAULT_SERIAL_BAUD
        head, colon, tail = rest.rpartition(":")
        if colon:
            if not tail.isdigit() or int(tail) <= 0:
                raise _bad(url, f"baud rate {tail!r} is not a positive number")
            device, baud = head, int(tail)
        if device in ("", "/") or device.endswith("/"):
            raise _bad(url, "missing serial device")
        return VehicleUrl("serial", device=device, baud=baud, text=url)
    if "/" in rest or "?" in rest or "@" in rest:
        raise _bad(url, "only HOST:PORT is allowed after the scheme")
    host, colon, port_text = rest.rpartition(":")
    if not colon or not host:
        raise _bad(url, "missing HOST:PORT")
    if not _HOST_RE.match(host):
        raise _bad(url, f"host {host!r} is not a hostname or IPv4 address")
    return VehicleUrl(scheme, host=host, port=_port(url, port_text), text=url)
