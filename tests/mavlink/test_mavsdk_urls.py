"""MAVSDK's URL forms over real sockets on 127.0.0.1: a pymavlink "vehicle" dials a ``tcpin`` link,
or writes to a ``udpin://:PORT`` one, and the frames go both ways.

Every wait is a select on the link's fd with a deadline; nothing sleeps.
"""

from __future__ import annotations

import selectors
import socket
import time
from collections import Counter
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pymavlink import mavutil

from mass_fleet.agent.node import follow_fd
from mass_fleet.free_ports import free_port
from mass_fleet.mavlink import messages
from mass_fleet.mavlink.link import VehicleLink
from mass_fleet.mavlink.urls import parse_vehicle_url

WAIT_S = 5.0


class Owner:
    def __init__(self) -> None:
        self.types: list[str] = []
        self.dead: list[str] = []

    def messages(self, msgs: list[Any]) -> int:
        self.types.extend(m.get_type() for m in msgs)
        return len(msgs)


def open_link(url: str) -> tuple[VehicleLink, Owner]:
    owner = Owner()
    link = VehicleLink(parse_vehicle_url(url), source_system=1, source_component=191, counters=Counter(),
                       on_messages=owner.messages, on_dead=owner.dead.append)
    return link, owner


def serve_until(link: VehicleLink, selector: selectors.BaseSelector, done: Callable[[], bool], what: str) -> None:
    """Read the link whenever its fd (followed as the agent follows it) is readable, until ``done()``."""
    deadline = time.monotonic() + WAIT_S
    registered = -1
    while not done():
        left = deadline - time.monotonic()
        if left <= 0:
            raise AssertionError(f"never: {what}")
        registered = follow_fd(selector, registered, link.fileno())
        selector.select(left)
        link.receive()


def heartbeat_from(vehicle: Any) -> None:
    vehicle.mav.heartbeat_send(2, 12, 29, 0, 4)  # quadrotor, PX4


@pytest.fixture
def selector() -> Iterator[selectors.BaseSelector]:
    with selectors.DefaultSelector() as sel:
        yield sel


def test_that_a_tcpin_link_takes_the_vehicle_that_dials_it_and_dies_at_its_eof(selector) -> None:  # noqa: ANN001
    # given a companion listening on tcpin:// and a pymavlink TCP client as the vehicle
    port = free_port()
    link, owner = open_link(f"tcpin://127.0.0.1:{port}")
    listening_fd = link.fileno()
    vehicle = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=2, source_component=1, retries=0)
    try:
        # when the vehicle sends a HEARTBEAT, then the link reads it on the accepted connection
        heartbeat_from(vehicle)
        serve_until(link, selector, lambda: "HEARTBEAT" in owner.types, "the vehicle's HEARTBEAT")
        assert link.fileno() not in (-1, listening_fd)
        # and what the companion sends reaches the vehicle
        link.send(messages.companion_heartbeat())
        answer = vehicle.recv_match(type="HEARTBEAT", blocking=True, timeout=WAIT_S)
        assert answer is not None and answer.get_srcComponent() == 191
        # and a second vehicle is not taken: the link stopped listening
        with pytest.raises(ConnectionRefusedError), socket.create_connection(("127.0.0.1", port), timeout=WAIT_S):
            pass
        # when the vehicle hangs up, then the link is dead, as a tcpout link would be
        vehicle.port.shutdown(socket.SHUT_WR)
        serve_until(link, selector, lambda: bool(owner.dead), "the link's death")
        assert owner.dead == ["EOF on TCP socket"] and link.dead == "EOF on TCP socket" and link.fileno() == -1
    finally:
        vehicle.close()
        link.close()


def test_that_a_tcpin_link_sends_nothing_and_reads_nothing_before_a_vehicle_connects(selector) -> None:  # noqa: ANN001
    # given a tcpin link nobody dialled yet
    link, owner = open_link(f"tcpin://:{free_port()}")
    try:
        # when it sends and reads, then nothing happens and it stays alive
        link.send(messages.companion_heartbeat())
        assert link.receive() == 0 and owner.types == [] and link.dead is None
        assert link.url.host == "127.0.0.1" and link.fileno() >= 0
    finally:
        link.close()


def test_that_a_udpin_link_with_no_host_listens_on_loopback_and_answers_the_vehicle(selector) -> None:  # noqa: ANN001
    # given udpin://:PORT (MAVSDK's form) and a pymavlink vehicle sending to 127.0.0.1:PORT
    port = free_port(socket.SOCK_DGRAM)
    link, owner = open_link(f"udpin://:{port}")
    vehicle = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=2, source_component=1)
    try:
        # when the vehicle sends a HEARTBEAT, then the link reads it
        heartbeat_from(vehicle)
        serve_until(link, selector, lambda: "HEARTBEAT" in owner.types, "the vehicle's HEARTBEAT")
        # and, locked onto the vehicle, the companion's HEARTBEAT reaches it
        link.lock_peer()
        link.send(messages.companion_heartbeat())
        answer = vehicle.recv_match(type="HEARTBEAT", blocking=True, timeout=WAIT_S)
        assert answer is not None and answer.get_srcComponent() == 191
    finally:
        vehicle.close()
        link.close()


def test_that_serial_flowcontrol_turns_on_rts_cts() -> None:
    # given a stand-in for pymavlink's serial connection that records what it is asked
    opened: dict[str, Any] = {}

    class SerialStandIn:
        def __init__(self, device: str, **kwargs: Any) -> None:
            opened.update(device=device, **kwargs)
            self.mav = mavutil.mavlink.MAVLink(self, 1, 191)
            self.fd = None

        def set_rtscts(self, enable: bool) -> None:
            opened["rtscts"] = enable

    # when links open serial_flowcontrol:// and serial://
    for url in ("serial_flowcontrol:///dev/ttyS0:4000000", "serial:///dev/ttyS1"):
        VehicleLink(parse_vehicle_url(url), source_system=1, source_component=191, counters=Counter(),
                    on_messages=len, on_dead=lambda _: None, connection_factory=SerialStandIn)
        # then only the first asked for RTS/CTS, each at its baud rate
        assert opened.pop("rtscts", False) is url.startswith("serial_flowcontrol")
        assert opened["baud"] == (4000000 if "ttyS0" in url else 921600)


def test_that_pymavlink_cannot_open_an_ipv6_host_which_is_why_such_urls_are_refused() -> None:
    # given pymavlink's own UDP and TCP classes (IPv4 sockets, HOST:PORT split on ':')
    for device in ("udpin:[::1]:24540", "tcpin:[::1]:24540"):
        # when asked for an IPv6 host / then they cannot (if this fails, urls.py could take IPv6)
        with pytest.raises(ValueError, match="must be specified as host:port"):
            mavutil.mavlink_connection(device)
    with pytest.raises(ValueError, match="IPv6 hosts are not supported"):
        parse_vehicle_url("udpin://[::1]:24540")
