"""A real third-party client (MAVSDK 4.x, ctypes binding) flies the stub like PX4 SITL."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Callable
from typing import Any, TypeVar

import pytest
from sv_helpers import StubProcess, free_udp_port

mavsdk_asyncio = pytest.importorskip("mavsdk.asyncio")
pytestmark = [pytest.mark.slow, pytest.mark.mavsdk, pytest.mark.timeout(120)]
T = TypeVar("T")


async def first(gen: AsyncIterator[T], pred: Callable[[T], bool], timeout: float) -> T:
    """First item of an async stream satisfying pred, within timeout (an event wait, not a sleep)."""

    async def scan() -> T:
        async for item in gen:
            if pred(item):
                return item
        raise AssertionError("stream ended")

    return await asyncio.wait_for(scan(), timeout)


async def fly(port: int) -> dict[str, Any]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    out: dict[str, Any] = {}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(10)
        assert system is not None
        out["autopilot"] = int(await system.autopilot_type())
        telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
        health = await first(telemetry.subscribe_health(), lambda h: h.is_global_position_ok
                             and h.is_local_position_ok and h.is_home_position_ok and h.is_armable, 15)
        out["health"] = health
        await action.arm()
        await first(telemetry.subscribe_armed(), bool, 5)
        await action.takeoff()
        await first(telemetry.subscribe_position_velocity_ned(), lambda p: p.position.down_m < -2.3, 15)
        await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 10)
        await offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5)
        pv = await first(telemetry.subscribe_position_velocity_ned(), lambda p: p.velocity.north_m_s > 1.97, 10)
        north0, t0 = pv.position.north_m, time.monotonic()
        pv = await first(telemetry.subscribe_position_velocity_ned(), lambda p: time.monotonic() - t0 >= 2.0, 10)
        out["speed"] = (pv.position.north_m - north0) / (time.monotonic() - t0)
        out["down_m"] = pv.position.down_m
        await offboard.stop()
        await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 5)
        await first(telemetry.subscribe_position_velocity_ned(), lambda p: abs(p.velocity.north_m_s) < 0.05, 10)
        await action.land()
        await first(telemetry.subscribe_landed_state(), lambda s: s.name == "ON_GROUND", 20)
        out["disarmed"] = not await first(telemetry.subscribe_armed(), lambda a: not a, 10)
    return out


def test_that_mavsdk_arms_takes_off_flies_offboard_holds_and_lands() -> None:
    port = free_udp_port()
    stub = StubProcess("--count", "1", "--api-port", str(port), "--api-bind-port", "0", "--gcs-port", "0")
    try:
        out = asyncio.run(fly(port))
    finally:
        assert stub.stop() == 0, stub.stderr[-20:]
    assert out["autopilot"] == 1  # MAVSDK Autopilot.PX4
    assert out["health"].is_armable
    # 2 m/s commanded; wall-clock timing of a shared 2-core box allows +-10 %.
    assert out["speed"] == pytest.approx(2.0, rel=0.1)
    assert out["down_m"] == pytest.approx(-2.5, abs=0.1)
    assert out["disarmed"]
