"""The companion's MAVLink side: a client of ONE vehicle (PX4 or ArduPilot) and its offboard bring-up.

Layers: ``urls`` (parse ``--vehicle URL``), ``messages`` (pure builders), ``autopilots`` (quirks per
autopilot), ``vehicle`` (``VehicleClient``: one pymavlink connection, non-blocking core),
``bringup`` (phase machines CONNECT..READY and HOLD..DISARMED, step-wise or blocking).
"""
