"""What each control-channel op does (step, place, state, shutdown), in request order.

`step` may have to wait for setpoints: it stays pending (the event loop keeps serving UDP)
until every awaited vehicle has a fresh valid setpoint or its wall-clock timeout expires;
later requests on that connection wait behind it. ``await`` names vehicles to wait for always,
``await_offboard`` vehicles to wait for while they are in PX4 OFFBOARD: a conductor stepping
vehicles through bring-up must not let their clock outrun a slow companion's stream. With
``offboard_slack_us`` those are waited for only when the step would leave their newest setpoint
older than that (vehicle time), so a stream that keeps up never holds the clock back.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from sim_vehicles.control import Connection
    from sim_vehicles.server import FleetServer

MAX_STEP_US = 60_000_000


class OpError(ValueError):
    """A request the server understood but refuses; answered with ok=false."""


def _number(req: dict[str, Any], key: str, default: float | None = None) -> float:
    value = req.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise OpError(f"'{key}' must be a finite number")
    return float(value)


def service(srv: FleetServer) -> None:
    """Complete a pending step if it can, then run queued requests until one must wait."""
    if srv.control is None:
        return
    if srv._pending_step is not None and not _try_finish_step(srv):
        return
    for conn in list(srv.control.connections.values()):
        while conn.pending and srv._pending_step is None and srv.running:
            req = conn.pending.popleft()
            try:
                reply = _dispatch(srv, conn, req)
            except OpError as err:
                reply = {"ok": False, "error": str(err)}
            except Exception as err:  # noqa: BLE001 - a bad request must never kill the simulator
                reply = {"ok": False, "error": f"internal error: {err!r}"}
            if reply is not None:
                conn.reply(reply)
            if req.get("op") == "shutdown":
                srv.stop()
                return


def _dispatch(srv: FleetServer, conn: Connection, req: dict[str, Any]) -> dict[str, Any] | None:
    op = req.get("op")
    if op == "__error__":
        return {"ok": False, "error": req.get("error", "bad request")}
    if op == "state":
        return srv.state()
    if op == "time":
        return {"ok": True, "time_us": srv.t_us}
    if op == "shutdown":
        return {"ok": True, "time_us": srv.t_us}
    if op == "place":
        sysid = req.get("sysid")
        if not isinstance(sysid, int) or sysid not in srv.by_sysid:
            raise OpError(f"unknown sysid {sysid!r}")
        pos = np.array([_number(req, k, 0.0) for k in ("n", "e", "d")])
        vel = np.array([_number(req, k, 0.0) for k in ("vn", "ve", "vd")])
        srv.place(sysid, pos, vel)
        return {"ok": True, "time_us": srv.t_us}
    if op == "step":
        if srv.cfg.clock != "external":
            raise OpError("step needs --clock external")
        dt_us = req.get("dt_us")
        if isinstance(dt_us, bool) or not isinstance(dt_us, int) or not 0 < dt_us <= MAX_STEP_US:
            raise OpError(f"'dt_us' must be an integer in 1..{MAX_STEP_US}")
        awaited, while_offboard = _vehicle_indices(srv, req, "await"), _vehicle_indices(srv, req, "await_offboard")
        timeout_s = _number(req, "timeout_s", 2.0)
        stamp_ms = req.get("await_stamp_ms")
        if stamp_ms is not None and (isinstance(stamp_ms, bool) or not isinstance(stamp_ms, int)):
            raise OpError("'await_stamp_ms' must be an integer (a time_boot_ms)")
        slack_us = req.get("offboard_slack_us", 0)
        if isinstance(slack_us, bool) or not isinstance(slack_us, int) or slack_us < 0:
            raise OpError("'offboard_slack_us' must be an integer >= 0")
        srv._pending_step = (conn, {"dt_us": dt_us, "stamp_ms": stamp_ms, "offboard": while_offboard,
                                    "offboard_slack_us": slack_us}, time.monotonic() + max(0.0, timeout_s), awaited)
        _try_finish_step(srv)
        return None
    raise OpError(f"unknown op {op!r}")


def _vehicle_indices(srv: FleetServer, req: dict[str, Any], key: str) -> list[int]:
    """The vehicles (indices) a list of sysids under ``key`` names; refused unless all are known."""
    sysids = req.get(key, [])
    if not isinstance(sysids, list) or not all(isinstance(s, int) and s in srv.by_sysid for s in sysids):
        raise OpError(f"'{key}' must be a list of known sysids")
    return [srv.by_sysid[s] for s in sysids]


def _try_finish_step(srv: FleetServer) -> bool:
    """Run the pending step if its setpoints are in (or it timed out); True when none is pending."""
    assert srv._pending_step is not None
    conn, req, deadline, indices = srv._pending_step
    # await_offboard: those only while a pause of their setpoint stream would fail them safe, and
    # (with a slack) only once the step would leave their newest setpoint older than the slack
    after_us, slack_us = srv.t_us + req["dt_us"], req["offboard_slack_us"]
    indices = indices + [i for i in req["offboard"] if (ap := srv.vehicles[i].ap).fails_safe_without_setpoints()
                         and (slack_us == 0 or after_us - ap.last_sp_us > slack_us)]
    stamp_ms = req["stamp_ms"]
    if stamp_ms is None:
        missing = [i for i in indices if srv.vehicles[i].ap.setpoint_count <= srv._sp_marks[i]]
    else:  # a setpoint counts only if its sender stamped it with this tick's time (or later)
        missing = [i for i in indices if srv.vehicles[i].ap.last_sp_stamp_ms < stamp_ms]
    if missing and time.monotonic() < deadline:
        return False
    srv._pending_step = None
    srv.advance(req["dt_us"])
    srv._sp_marks = [v.ap.setpoint_count for v in srv.vehicles]
    srv.stats["steps"] += 1
    if missing:
        srv.stats["late_vehicles"] += len(missing)
    conn.reply({"ok": True, "time_us": srv.t_us, "late": [srv.vehicles[i].ap.sysid for i in missing]})
    return True
