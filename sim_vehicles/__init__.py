"""PX4/ArduPilot-like double-integrator vehicles over MAVLink; never imports mass_fleet (docs/sim_vehicles.md)."""
