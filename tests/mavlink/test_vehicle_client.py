"""VehicleClient against a scripted fake autopilot on 127.0.0.1 (no stub): parsing, filtering, retries, EOF.

Time is an injected clock the test advances, so retries and timeouts are exact and nothing sleeps.
"""

from __future__ import annotations

import select
import socket
from collections.abc import Iterator

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mass_fleet.mavlink import messages
from mass_fleet.mavlink.errors import LinkTimeout, VehicleLost, VehicleRejected
from mass_fleet.mavlink.vehicle import LinkState, VehicleClient

from helpers import free_udp_port

WAIT_S = 2.0


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class FakeVehicle:
    """A UDP 'autopilot' with its own codec; sends to the client's udpin port."""

    def __init__(self, client_port: int, sysid: int = 7, compid: int = 1) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.dest = ("127.0.0.1", client_port)
        self.codec = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)

    def send(self, msg: object, codec: mavlink.MAVLink | None = None) -> None:
        self.sock.sendto(msg.pack(codec or self.codec), self.dest)  # type: ignore[attr-defined]

    def heartbeat(self, autopilot: int = 12, custom_mode: int = 0x03040000, base_mode: int = 29) -> None:
        self.send(mavlink.MAVLink_heartbeat_message(2, autopilot, base_mode, custom_mode, 3, 3))

    def receive(self, kind: str, timeout: float = WAIT_S) -> list[object]:
        """Every message of `kind` that the client sent (waits up to timeout for the first)."""
        out: list[object] = []
        codec = mavlink.MAVLink(None)
        ready, _, _ = select.select([self.sock], [], [], timeout)
        while ready:
            data, _ = self.sock.recvfrom(65535)
            out.extend(x for x in codec.parse_buffer(data) or [] if x.get_type() == kind)
            ready, _, _ = select.select([self.sock], [], [], 0)
        return out

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def rig() -> Iterator[tuple[VehicleClient, FakeVehicle, FakeClock]]:
    clock = FakeClock()
    port = free_udp_port()
    client = VehicleClient(f"udpin://127.0.0.1:{port}", clock=clock, heartbeat_timeout_s=3.0)
    fake = FakeVehicle(port)
    yield client, fake, clock
    client.close()
    fake.close()


def _poll_until(client: VehicleClient, cond, what: str) -> None:  # noqa: ANN001
    """Poll until cond(); the data is already in the socket buffer (loopback), so this is a bounded wait."""
    fd = client.fileno()
    for _ in range(200):
        client.poll()
        if cond():
            return
        select.select([fd], [], [], 0.01)
    raise AssertionError(f"never: {what}")


def test_first_autopilot_heartbeat_sets_sysid_profile_and_our_source_ids(rig) -> None:  # noqa: ANN001
    client, fake, _ = rig
    fake.send(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), mavlink.MAVLink(None, 9, 190))  # a GCS
    fake.heartbeat()
    _poll_until(client, lambda: client.connected, "connected")
    assert (client.sysid, client.quirks.name, client.source_system, client.source_component) == (7, "px4", 7, 191)
    assert client.heartbeat.custom_mode == 0x03040000 and not client.heartbeat.armed
    assert client.counters["rx_before_connect"] == 1
    hb = fake.receive("HEARTBEAT")[0]  # our 1 Hz companion heartbeat reached the vehicle
    assert (hb.type, hb.autopilot, hb.get_srcSystem(), hb.get_srcComponent()) == (18, 8, 7, 191)


def test_garbage_foreign_sysids_and_other_components_are_counted_and_dropped(rig) -> None:  # noqa: ANN001
    client, fake, _ = rig
    fake.heartbeat()
    _poll_until(client, lambda: client.connected, "connected")
    good = mavlink.MAVLink_local_position_ned_message(1500, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3)
    frame = bytearray(good.pack(mavlink.MAVLink(None, 7, 1)))
    bad_crc = bytes(frame[:-1]) + bytes([frame[-1] ^ 0xFF])
    for junk in (b"\x00\x01garbage\xff" * 5, b"\xfd\x09\x00", bad_crc, bytes(range(256)), b"\xfe" * 300):
        fake.sock.sendto(junk, fake.dest)
    fake.send(mavlink.MAVLink_local_position_ned_message(1, 9.0, 9.0, 9.0, 0, 0, 0), mavlink.MAVLink(None, 9, 1))
    fake.send(mavlink.MAVLink_local_position_ned_message(1, 8.0, 8.0, 8.0, 0, 0, 0), mavlink.MAVLink(None, 7, 100))
    fake.send(good)
    _poll_until(client, lambda: client.position is not None, "position")
    p = client.position
    assert (p.time_boot_ms, p.north_m, p.east_m, p.down_m) == (1500, 1.0, 2.0, -3.0)
    assert p.vd_m_s == pytest.approx(0.3)
    assert client.counters["rx_garbage"] == 5
    assert client.counters["rx_foreign_sysid"] == 1 and client.counters["rx_other_component"] == 1
    assert client.connected


def test_statustext_and_landed_state_are_kept(rig) -> None:  # noqa: ANN001
    client, fake, _ = rig
    fake.heartbeat()
    fake.send(mavlink.MAVLink_statustext_message(2, b"Preflight Fail: no valid local position"))
    fake.send(mavlink.MAVLink_extended_sys_state_message(0, mavlink.MAV_LANDED_STATE_ON_GROUND))
    _poll_until(client, lambda: client.landed_state is not None and client.statustexts, "text + landed")
    assert client.last_statustext == "Preflight Fail: no valid local position"
    assert client.statustexts[-1].severity == 2 and client.landed_state == 1


def test_command_is_resent_unchanged_every_timeout_then_times_out_after_four_sends(rig) -> None:  # noqa: ANN001
    client, fake, clock = rig
    fake.heartbeat()
    _poll_until(client, lambda: client.connected, "connected")
    pending = client.start_command(messages.arm())
    sends = []
    for step in range(9):  # t = 0, 0.25, ... 2.0 s
        client.poll()
        sends += fake.receive("COMMAND_LONG", timeout=0.05)
        clock.t += 0.25
    assert len(sends) == 4  # 1 + 3 retries at 0.5 s
    assert {(m.command, m.param1, m.param2, m.confirmation, m.target_system, m.target_component) for m in sends} == \
        {(400, 1.0, 0.0, 0, 7, 1)}
    assert pending.done and isinstance(pending.error, LinkTimeout)


def test_a_new_mode_request_stops_the_retries_of_an_older_one_whose_ack_was_lost(rig) -> None:  # noqa: ANN001
    client, fake, clock = rig
    fake.heartbeat()
    _poll_until(client, lambda: client.connected, "connected")
    # given a HOLD request (DO_SET_MODE) whose ACK never comes, and an arm request in flight
    hold = client.start_command(messages.do_set_mode(4, 3, armed=True))
    client.start_command(messages.arm())
    assert [m.command for m in fake.receive("COMMAND_LONG", timeout=0.05)] == [176, 400]
    # when LAND is requested (the HEARTBEAT showed HOLD, so the shutdown moved on)
    land = client.start_command(messages.nav_land())
    fake.send(mavlink.MAVLink_command_ack_message(21, 0, 0, 0, 7, 191))
    _poll_until(client, lambda: land.done, "LAND ack")
    # then HOLD is never sent again (its retry would fly the vehicle back out of LAND) and says why,
    # while the arm request, not a mode change, is still retried
    resent = []
    for _ in range(4):
        clock.t += 0.5
        client.poll()
        resent += [m.command for m in fake.receive("COMMAND_LONG", timeout=0.05)]
    assert 176 not in resent and 400 in resent
    assert hold.done and "superseded by MAV_CMD_NAV_LAND" in str(hold.error)
    assert land.result == 0


def test_ack_is_matched_on_command_and_source_and_rejections_carry_the_result(rig) -> None:  # noqa: ANN001
    client, fake, clock = rig
    fake.heartbeat()
    _poll_until(client, lambda: client.connected, "connected")
    pending = client.start_command(messages.arm())
    fake.send(mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 7, 191), mavlink.MAVLink(None, 7, 100))  # wrong comp
    fake.send(mavlink.MAVLink_command_ack_message(176, 0, 0, 0, 7, 191))  # other command
    fake.send(mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 9, 191))  # addressed to someone else
    client.poll()
    fake.send(mavlink.MAVLink_command_ack_message(400, 1, 0, 0, 7, 191))
    _poll_until(client, lambda: pending.done, "ack")
    assert pending.result == 1 and client.counters["rx_ack_for_other"] == 1
    assert client.counters["rx_other_component"] == 1 and client.counters["rx_unmatched_ack"] == 1
    with pytest.raises(VehicleRejected) as info:
        pending.result_or_raise()
    assert (info.value.command, info.value.result) == (400, 1)


def test_no_heartbeat_for_the_timeout_means_lost_and_a_new_one_reconnects(rig) -> None:  # noqa: ANN001
    client, fake, clock = rig
    fake.heartbeat()
    _poll_until(client, lambda: client.connected, "connected")
    pending = client.start_command(messages.arm())
    clock.t += 2.9
    client.poll()
    assert client.state is LinkState.CONNECTED
    clock.t += 0.2
    client.poll()
    assert client.state is LinkState.LOST and "3 s" in client.lost_reason
    assert isinstance(pending.error, VehicleLost)
    with pytest.raises(VehicleLost):
        client.check_alive()
    fake.heartbeat()
    _poll_until(client, lambda: client.connected, "reconnected")


def test_a_vehicle_whose_telemetry_keeps_coming_is_not_lost_for_missing_heartbeats(rig) -> None:  # noqa: ANN001
    client, fake, clock = rig
    fake.heartbeat()
    _poll_until(client, lambda: client.connected, "connected")
    # HEARTBEATs lost on a lossy link for 5 s, while telemetry arrives every 0.5 s
    for k in range(10):
        clock.t += 0.5
        fake.send(mavlink.MAVLink_local_position_ned_message(1000 + k, float(k), 0.0, -3.0, 0.0, 0.0, 0.0))
        _poll_until(client, lambda k=k: client.position is not None and client.position.time_boot_ms == 1000 + k, "position")
        assert client.state is LinkState.CONNECTED, (k, client.lost_reason)
    # then silence: lost once nothing at all came for the timeout
    clock.t += 3.1
    client.poll()
    assert client.state is LinkState.LOST and "any other message" in client.lost_reason


def test_tcp_eof_is_vehicle_lost_not_an_endless_loop() -> None:
    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    clock = FakeClock()
    client = VehicleClient(f"tcp://127.0.0.1:{server.getsockname()[1]}", clock=clock)
    try:
        peer, _ = server.accept()
        codec = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        peer.sendall(mavlink.MAVLink_heartbeat_message(2, 3, 81, 0, 3, 3).pack(codec))
        _poll_until(client, lambda: client.connected, "connected")
        assert client.quirks.name == "ardupilot"
        peer.shutdown(socket.SHUT_WR)  # FIN: the client reads EOF (a close with unread data would be a RST)
        _poll_until(client, lambda: client.lost, "lost")
        peer.close()
        assert client.lost_reason == "EOF on TCP socket" and client.fileno() == -1
        assert client.poll() == 0  # dead link: nothing to read, no spin, no raise
        with pytest.raises(VehicleLost):
            client.command(messages.arm())
    finally:
        client.close()
        server.close()
