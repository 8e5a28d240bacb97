"""VehicleClient.discard_pending: telemetry queued while the companion was busy is dropped, unparsed."""

from __future__ import annotations

import socket

from pymavlink.dialects.v20 import common as mavlink

from mass_fleet.mavlink.vehicle import VehicleClient
from mavlink_ports import free_udp_port


def test_that_queued_datagrams_are_dropped_and_later_ones_are_read() -> None:
    # given a companion link with five stale HEARTBEATs queued (loopback delivers on sendto)
    port = free_udp_port()
    client = VehicleClient(f"udpin://127.0.0.1:{port}")
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    heartbeat = mavlink.MAVLink_heartbeat_message(2, 12, 29, 0, 3, 3)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
        for _ in range(5):
            sender.sendto(heartbeat.pack(mav), ("127.0.0.1", port))
        try:
            # when they are discarded
            dropped = client.discard_pending()
            # then all five are gone unparsed, and the next one is read as usual
            assert dropped == 5 and client.counters["rx_discarded"] == 5
            assert client.poll() == 0 and client.sysid is None
            sender.sendto(heartbeat.pack(mav), ("127.0.0.1", port))
            assert client.poll() == 1 and client.sysid == 1
        finally:
            client.close()
