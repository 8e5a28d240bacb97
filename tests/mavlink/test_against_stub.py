"""VehicleClient + bring-up against the sim_vehicles stub as a subprocess on free ports.

Realtime tests use the blocking helpers; lockstep tests drive BringUp.step / Shutdown.step with
the stub's sim time (`--clock external`), as a conductor would. Waits are deadlines on events.
"""

from __future__ import annotations

import select
import time

import pytest

from mass_fleet.mavlink.autopilots import ModeKind
from mass_fleet.mavlink.bringup import (BringUp, BringUpConfig, Phase, PhaseFailed, Shutdown, Status, Target,
                                        bring_up, shut_down)
from mass_fleet.mavlink.errors import VehicleLost, VehicleRejected
from mass_fleet.mavlink.vehicle import VehicleClient

from helpers import free_udp_port

pytestmark = pytest.mark.slow
PX4_BRINGUP = [Phase.CONNECT, Phase.CONFIGURE, Phase.PREFLIGHT, Phase.STREAM, Phase.OFFBOARD, Phase.ARM, Phase.CLIMB, Phase.GOTO,
               Phase.READY]
AP_BRINGUP = [Phase.CONNECT, Phase.CONFIGURE, Phase.PREFLIGHT, Phase.OFFBOARD, Phase.ARM, Phase.TAKEOFF, Phase.GOTO, Phase.READY]


def _stream_for(client: VehicleClient, seconds: float, setpoint, rate_hz: float = 20.0) -> int:  # noqa: ANN001
    """Realtime setpoint stream on absolute deadlines: setpoint(t) -> (vel, acc); blocks on the socket between sends."""
    start = time.monotonic()
    next_send, sent = start, 0
    while (now := time.monotonic()) < start + seconds:
        client.poll()
        if now >= next_send:
            client.send_setpoint(*setpoint(now - start))
            sent += 1
            next_send += 1.0 / rate_hz
        select.select([client.fileno()], [], [], max(0.0, min(next_send, start + seconds) - time.monotonic()))
    return sent


def test_px4_bring_up_stream_and_shutdown_realtime(start_stub) -> None:  # noqa: ANN001
    port = free_udp_port()
    client = VehicleClient(f"udpin://127.0.0.1:{port}")
    stub = start_stub(port, "--start", "10,20")  # spawn point = LOCAL_NED origin, like PX4 SITL
    lines: list[Status] = []
    stub_setpoints_at_offboard: list[int] = []

    def on_status(s: Status) -> None:
        lines.append(s)
        if s.phase is Phase.OFFBOARD and not s.retry and not stub_setpoints_at_offboard:
            stub_setpoints_at_offboard.append(stub.state(1)["setpoints"])

    try:
        m = bring_up(client, Target(altitude_m=2.0, north_m=3.0, east_m=-2.0),
                     config=BringUpConfig(position_rate_hz=50.0), on_status=on_status)
        assert m.history == PX4_BRINGUP
        s = stub.state(1)
        assert s["armed"] and s["mode"] == "OFFBOARD"
        assert s["d"] == pytest.approx(-2.0, abs=0.2)
        assert (s["n"], s["e"]) == (pytest.approx(3.0, abs=0.3), pytest.approx(-2.0, abs=0.3))
        assert stub_setpoints_at_offboard[0] >= 10  # >= 1 s at >= 10 Hz before DO_SET_MODE
        assert client.counters["rx_garbage"] == 0 and "invalid_setpoint" not in s["counters"]

        # Accelerate at u = 1 m/s^2 north for 1 s (v_sp = v + u Tc, a_ff = u), then cruise at 1 m/s for 1 s.
        u, tc = 1.0, 0.05
        p0 = client.position
        sent = _stream_for(client, 1.0, lambda t: ((u * (t + tc), 0.0, 0.0), (u, 0.0, 0.0)))
        p1 = client.position
        assert sent >= 19
        assert p1.time_boot_ms - p0.time_boot_ms == pytest.approx(1000, abs=120)
        assert p1.vn_m_s == pytest.approx(1.0, abs=0.15)
        assert p1.north_m - p0.north_m == pytest.approx(0.5, abs=0.15)
        _stream_for(client, 1.0, lambda t: ((1.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        p2 = client.position
        assert p2.north_m - p1.north_m == pytest.approx(1.0, abs=0.15)
        assert p2.vn_m_s == pytest.approx(1.0, abs=0.05)
        assert abs(p2.east_m - p0.east_m) < 0.1 and abs(p2.down_m - p0.down_m) < 0.1

        t0 = time.monotonic()
        sd = shut_down(client, on_status=lines.append)
        assert sd.history == [Phase.HOLD, Phase.LAND, Phase.DISARMED]
        s = stub.state(1)
        assert not s["armed"] and s["d"] == pytest.approx(0.0, abs=0.05)
        assert time.monotonic() - t0 < 15.0
        assert not client.heartbeat.armed
    finally:
        client.close()


def test_a_setup_request_whose_acks_are_all_lost_is_sent_again_and_the_bring_up_goes_on(start_stub) -> None:  # noqa: ANN001
    port = free_udp_port()
    client = VehicleClient(f"udpin://127.0.0.1:{port}")
    stub = start_stub(port)
    # given a link that loses the vehicle's first four COMMAND_ACKs (every answer to MAVSDK's four
    # sends of the first setup command, as a 10 % lossy radio link now and then does)
    receive, lost = client.link._receive_datagram, []

    def lossy_receive():  # noqa: ANN202
        while True:
            data, sender = receive()
            is_ack = data is not None and len(data) > 9 and data[0] == 0xFD and data[7] | data[8] << 8 | data[9] << 16 == 77
            if not (is_ack and len(lost) < 4):
                return data, sender
            lost.append(data)

    client.link._receive_datagram = lossy_receive  # type: ignore[method-assign]
    lines: list[Status] = []
    try:
        # when it brings the vehicle up
        m = bring_up(client, Target(altitude_m=2.0, north_m=0.0, east_m=0.0),
                     config=BringUpConfig(position_rate_hz=50.0), on_status=lines.append)
        # then the unanswered request went again, and the bring-up finished
        assert len(lost) == 4
        assert any("no answer to" in s.text and s.phase is Phase.CONFIGURE for s in lines), [s.text for s in lines]
        assert m.history == PX4_BRINGUP
        assert stub.state(1)["armed"]
    finally:
        client.close()


def test_offboard_without_setpoints_is_rejected_with_result_1(start_stub) -> None:  # noqa: ANN001
    port = free_udp_port()
    client = VehicleClient(f"udpin://127.0.0.1:{port}")
    start_stub(port)
    try:
        client.wait_connected(10.0)
        with pytest.raises(VehicleRejected) as info:
            client.command(client.quirks.set_mode(ModeKind.OFFBOARD, armed=False))
        assert (info.value.command, info.value.result) == (176, 1)
        client.wait_until(lambda: "offboard" in client.last_statustext.lower(), 3.0, "STATUSTEXT")
        assert client.quirks.is_mode(client.heartbeat.custom_mode, ModeKind.HOLD)
    finally:
        client.close()


def test_vehicle_that_vanishes_is_lost_within_the_timeout(start_stub) -> None:  # noqa: ANN001
    port = free_udp_port()
    client = VehicleClient(f"udpin://127.0.0.1:{port}", heartbeat_timeout_s=1.0)
    stub = start_stub(port)
    try:
        client.wait_connected(10.0)
        client.wait_until(lambda: client.position is not None, 3.0, "LOCAL_POSITION_NED")
        stub.kill()
        t_kill = time.monotonic()
        pending = client.start_command(client.quirks.arm())
        with pytest.raises(VehicleLost):
            client.wait_until(lambda: False, 5.0, "nothing")
        elapsed = time.monotonic() - t_kill
        assert elapsed <= 1.0 + 0.3  # last HEARTBEAT <= 1 s old at the kill, plus scheduling slack
        assert client.lost and isinstance(pending.error, VehicleLost)
    finally:
        client.close()


def _lockstep_stub(start_stub, *args: str):  # noqa: ANN001, ANN202
    """A stub on the external clock and a client on its sim time: (clock cell, client, stub)."""
    port = free_udp_port()
    t = [0.0]
    client = VehicleClient(f"udpin://127.0.0.1:{port}", clock=lambda: t[0])
    return t, client, start_stub(port, "--clock", "external", *args)


def _lockstep(client_clock: list[float], stub, machine, sysid: int, dt_us: int = 20_000,  # noqa: ANN001
              max_steps: int = 3000) -> list[int]:
    """Drive machine.step with the stub's sim time; returns the stub's setpoint counter per step."""
    counts = []
    for _ in range(max_steps):
        r = machine.step(client_clock[0])
        if r.done:
            return counts
        reply = stub.ctl.step(dt_us, [sysid] if r.sent_setpoint else None)
        client_clock[0] = reply["time_us"] / 1e6
        counts.append(len(reply.get("late", [])))
    raise AssertionError(f"not done after {max_steps} steps: {machine.phase}")


def test_ardupilot_profile_guided_arm_takeoff_then_velocity_lockstep(start_stub) -> None:  # noqa: ANN001
    port = free_udp_port()
    t = [0.0]
    client = VehicleClient(f"udpin://127.0.0.1:{port}", clock=lambda: t[0])
    stub = start_stub(port, "--clock", "external", "--autopilot", "ardupilot", "--sysid-base", "3",
                      "--start", "0,0")
    lines: list[Status] = []
    setpoints_before_goto: list[int] = []

    def on_status(s: Status) -> None:
        lines.append(s)
        if s.phase is Phase.GOTO and not s.retry and not setpoints_before_goto:
            setpoints_before_goto.append(stub.state(3)["setpoints"])

    try:
        m = BringUp(client, Target(3.0, -4.0, 2.0), BringUpConfig(position_rate_hz=50.0), on_status)
        late = _lockstep(t, stub, m, 3)
        assert m.history == AP_BRINGUP and client.sysid == 3 and client.quirks.name == "ardupilot"
        # it waited in PREFLIGHT for the EKF instead of having GUIDED refused (real ArduCopter refuses
        # GUIDED without a position)
        assert not any("GUIDED temporarily rejected" in x.text for x in lines)
        assert setpoints_before_goto == [0]  # no velocity setpoint before the takeoff finished
        assert sum(late) == 0  # every awaited tick had its setpoint
        s = stub.state(3)
        assert s["mode"] == "GUIDED" and s["armed"]
        assert s["d"] == pytest.approx(-3.0, abs=0.2)
        assert (s["n"], s["e"]) == (pytest.approx(-4.0, abs=0.3), pytest.approx(2.0, abs=0.3))
        sd = Shutdown(client, BringUpConfig(), lines.append)
        _lockstep(t, stub, sd, 3)
        assert sd.history == [Phase.HOLD, Phase.LAND, Phase.DISARMED]
        s = stub.state(3)
        assert not s["armed"] and s["d"] == pytest.approx(0.0, abs=0.05) and s["mode"] == "LAND"
    finally:
        client.close()


def test_px4_offboard_refused_without_local_position_is_a_named_offboard_failure_lockstep(start_stub) -> None:  # noqa: ANN001
    port = free_udp_port()
    t = [0.0]
    client = VehicleClient(f"udpin://127.0.0.1:{port}", clock=lambda: t[0])
    stub = start_stub(port, "--clock", "external", "--ekf-delay-s", "1000")  # never a valid local position
    lines: list[Status] = []
    try:
        m = BringUp(client, Target(2.0), BringUpConfig(offboard_timeout_s=5.0, position_rate_hz=50.0,
                                                       wait_for_preflight=False), lines.append)
        with pytest.raises(PhaseFailed) as info:
            _lockstep(t, stub, m, 1)
        # PX4 (and the stub) refuse OFFBOARD without a valid position: named failure in OFFBOARD, result 1
        assert info.value.phase is Phase.OFFBOARD and info.value.result == 1
        assert "no valid local position" in str(info.value)
        # retried every second, the vehicle's words reported every 5 s (then the failure itself)
        assert "after 5 attempt(s)" in str(info.value)
        retries = [x for x in lines if x.retry and x.phase is Phase.OFFBOARD and "retrying" in x.text]
        assert len(retries) == 1 and "vehicle says: Preflight Fail" in retries[0].text
        assert m.phase is Phase.FAILED
    finally:
        client.close()


def test_a_vehicle_without_a_position_estimate_is_waited_for_then_a_named_preflight_failure_lockstep(start_stub) -> None:  # noqa: ANN001
    t, client, stub = _lockstep_stub(start_stub, "--autopilot", "ardupilot", "--ekf-delay-s", "1000")
    lines: list[Status] = []
    try:
        # given an ArduCopter whose EKF never gets a position, and a 20 s pre-arm wait
        m = BringUp(client, Target(2.0), BringUpConfig(preflight_timeout_s=20.0, position_rate_hz=50.0), lines.append)
        with pytest.raises(PhaseFailed) as info:
            _lockstep(t, stub, m, 1)
        # then the bring-up waited, saying so every 5 s with the vehicle's own words, and failed
        # in PREFLIGHT naming the timeout -- it never asked for GUIDED or arming
        assert info.value.phase is Phase.PREFLIGHT and "timed out after 20 s" in str(info.value)
        waits = [x for x in lines if x.retry and x.phase is Phase.PREFLIGHT and "pre-arm checks not passed yet" in x.text]
        assert len(waits) >= 3
        assert "PreArm: Need Position Estimate" in waits[-1].text
        assert Phase.OFFBOARD not in m.history
    finally:
        client.close()


def _entered(lines: list[Status], phase: Phase) -> float:
    return next(x.now for x in lines if x.phase is phase and not x.retry)


def test_a_bring_up_meets_real_arducopters_habits_and_flies_lockstep(start_stub) -> None:  # noqa: ANN001
    # given the stub's ArduCopter with real SITL's timing: HEARTBEAT only until asked, pre-arm checks
    # passed at 22 s, arming FAILED ("Arm: Need Position Estimate") until 40 s, streams it has not DENIED
    t, client, stub = _lockstep_stub(start_stub, "--autopilot", "ardupilot", "--ekf-delay-s", "40", "--start", "0,0")
    lines: list[Status] = []
    try:
        config = BringUpConfig(position_rate_hz=50.0, extra_intervals_hz=((141, -1.0), (111, -1.0), (30, -1.0)))
        m = BringUp(client, Target(3.0), config, lines.append)
        _lockstep(t, stub, m, 1, dt_us=50_000, max_steps=2000)
        # then it went on past the refused niceties, naming them and the vehicle's words
        assert m.history == AP_BRINGUP
        texts = [x.text for x in lines if x.retry]
        assert any("ALTITUDE off refused (DENIED; vehicle says: No ap_message for mavlink id (141)); going on" in x
                   for x in texts)
        assert any("TIMESYNC off refused (DENIED" in x for x in texts)
        # it waited for the pre-arm checks, then retried the FAILED arm, saying why every 5 s, not every try
        assert _entered(lines, Phase.OFFBOARD) == pytest.approx(22.0, abs=0.5)
        arm_lines = [x for x in lines if x.retry and x.phase is Phase.ARM]
        assert 3 <= len(arm_lines) <= 5
        assert all("refused (FAILED)" in x.text and "Arm: Need Position Estimate" in x.text for x in arm_lines)
        # and the takeoff followed the accepted arm at once, well inside the 10 s auto-disarm
        assert _entered(lines, Phase.TAKEOFF) == pytest.approx(40.0, abs=1.2)
        s = stub.state(1)
        assert s["mode"] == "GUIDED" and s["armed"] and s["d"] == pytest.approx(-3.0, abs=0.2)
    finally:
        client.close()


def test_silence_is_not_taken_for_passed_pre_arm_checks_lockstep(start_stub) -> None:  # noqa: ANN001
    # given an ArduCopter that sends no SYS_STATUS until asked, and a configuration that does not ask
    t, client, stub = _lockstep_stub(start_stub, "--autopilot", "ardupilot", "--ekf-delay-s", "30")
    lines: list[Status] = []
    try:
        m = BringUp(client, Target(2.0), BringUpConfig(position_rate_hz=50.0, status_rate_hz=None), lines.append)
        _lockstep(t, stub, m, 1, dt_us=50_000, max_steps=2000)
        # then PREFLIGHT asked for SYS_STATUS itself and waited for the checks (at 12 s), where 3 s of
        # silence used to pass for "checks passed" and GUIDED was asked of a vehicle not ready for it
        assert any("no SYS_STATUS from the vehicle yet" in x.text for x in lines if x.phase is Phase.PREFLIGHT)
        assert _entered(lines, Phase.OFFBOARD) == pytest.approx(12.0, abs=0.5)
        assert m.history == AP_BRINGUP
    finally:
        client.close()


def test_needed_streams_are_asked_with_request_data_stream_where_set_message_interval_is_refused_lockstep(start_stub) -> None:  # noqa: ANN001
    # given an ArduCopter that answers SET_MESSAGE_INTERVAL UNSUPPORTED (ArduPilot before 4.0)
    t, client, stub = _lockstep_stub(start_stub, "--autopilot", "ardupilot", "--ekf-delay-s", "2", "--no-message-interval")
    lines: list[Status] = []
    try:
        m = BringUp(client, Target(2.0), BringUpConfig(position_rate_hz=50.0), lines.append)
        _lockstep(t, stub, m, 1, dt_us=50_000, max_steps=2000)
        # then it asked for position and status the old way, said so, and came up on those streams
        texts = [x.text for x in lines if x.retry and x.phase is Phase.CONFIGURE]
        assert any("LOCAL_POSITION_NED at 50 Hz refused (UNSUPPORTED" in x and "REQUEST_DATA_STREAM (stream 6)" in x
                   for x in texts), texts
        assert any("SYS_STATUS at 2 Hz refused (UNSUPPORTED" in x and "REQUEST_DATA_STREAM (stream 2)" in x for x in texts)
        assert m.history == AP_BRINGUP and client.prearm_ok is True
        assert stub.state(1)["armed"]
    finally:
        client.close()


def test_a_companions_bring_up_leaves_a_px4_vehicle_streaming_little_beyond_what_it_reads(start_stub, tmp_path) -> None:  # noqa: ANN001
    # given the PX4-profile stub, which streams PX4's onboard defaults (HIGHRES_IMU 50 Hz, ODOMETRY 30 Hz ...)
    from pymavlink import mavutil

    from mass_fleet.agent.node import _UNNEEDED_STREAMS

    port = free_udp_port()
    tlog = tmp_path / "api.tlog"
    client = VehicleClient(f"udpin://127.0.0.1:{port}", tlog=tlog)
    start_stub(port)
    try:
        # when a companion's bring-up (its stream requests included) reaches READY and it streams 2 s on
        config = BringUpConfig(position_rate_hz=50.0, extra_intervals_hz=tuple((m, -1.0) for m in _UNNEEDED_STREAMS))
        bring_up(client, Target(altitude_m=2.0), config=config, on_status=lambda _s: None)
        ready_unix_s = time.time()
        _stream_for(client, 2.0, lambda _t: ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    finally:
        client.close()
    # then what came in since is the position at the control rate and a few messages a second besides
    log = mavutil.mavlink_connection(str(tlog))
    counts: dict[str, int] = {}
    while (msg := log.recv_match()) is not None:
        if msg._timestamp > ready_unix_s and msg.get_srcSystem() == 1:
            counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    assert counts.get("LOCAL_POSITION_NED", 0) >= 80, counts
    others = sum(n for name, n in counts.items() if name not in ("LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED"))
    assert others <= 2 * 12, counts  # HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE, SYSTEM_TIME, PING, HOME, BATTERY
