"""The fleet supervisor behind ``mass-fleet up``: ports, child processes, bring-up, watch, teardown.

``run_fleet(scenario, overrides, clock, out_dir) -> FleetOutcome`` is the entry point; see
:mod:`mass_fleet.launch.supervisor`. :class:`ProcessRunner` is the reusable process layer.
"""

from __future__ import annotations

from mass_fleet.free_ports import free_port
from mass_fleet.launch.errors import ChildError, ChildExited, LaunchError, PortAllocationError, ReadinessTimeout
from mass_fleet.launch.plan import FleetCommands, FleetPlan, spawn_positions
from mass_fleet.launch.ports import PortReservation, new_fleet_id, reserve_udp_block
from mass_fleet.launch.processes import Child, ChildRecord, ProcessRunner, pid_alive
from mass_fleet.launch.supervisor import FleetOptions, FleetOutcome, run_fleet, run_fleet_async

__all__ = [
    "Child", "ChildError", "ChildExited", "ChildRecord", "FleetCommands", "FleetOptions", "FleetOutcome",
    "FleetPlan", "LaunchError", "PortAllocationError", "PortReservation", "ProcessRunner", "ReadinessTimeout",
    "free_port", "new_fleet_id", "pid_alive", "reserve_udp_block", "run_fleet", "run_fleet_async",
    "spawn_positions",
]
