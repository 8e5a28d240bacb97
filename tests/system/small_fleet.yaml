name: small_fleet
description: >-
  Four agents (a leader inside a triangle) and a source 25 m away at 50 Hz: the smallest fleet that
  still estimates a gradient with an agent missing, for the fault and network tests (a run is ~20 s).
run: {control_rate_hz: 50, duration_s: 60}
source:
  gaussians:
    - {amplitude: 20.0, sigma_x_m: 20.0, sigma_y_m: 20.0}
    - {amplitude: 45.0, sigma_x_m: 70.0, sigma_y_m: 70.0}
  start_m: [25.0, 8.0]
obstacles:
  - {name: O1, centre_m: [12.0, -6.0], radius_m: 3.0}
fleet:
  altitude_m: 4.0  # not the default 10: the law is planar, and a realtime test climbs and lands in wall time
  formation_m: [[0.0, 0.0], [4.0, 0.0], [-2.0, 3.464102], [-2.0, -3.464102]]
  start_m: [0.0, 0.0]
  edges: [[1, 2], [1, 3], [1, 4], [2, 3], [3, 4], [4, 2]]
control:
  gains: {k_F: 0.5, k_v: 6.0, k_rep: 0.01, k_r: 1.0, gamma: 0.5, beta: 1.0}
  avoidance: {method: mapf}
