name: hex_7
description: 7-agent hexagonal fleet (1 rings, 5 m spacing) on static_mapf's layout
run: {dt_s: 0.01, control_rate_hz: 100, duration_s: 150, stop_at_capture: true, capture_radius_m: 1.0, seed: 0}
source:
  gaussians:
  - {amplitude: 20.0, sigma_x_m: 20.0, sigma_y_m: 20.0}
  - {amplitude: 45.0, sigma_x_m: 70.0, sigma_y_m: 70.0}
  start_m: [65.0, 20.0]
  end_m: [75.0, -5.0]
  speed_m_s: 0.8
  sinusoid: {amplitude_m: 0.0, omega_rad_s: 0.0}
  scaling:
    period_s: 0.0
    factors: [1.0]
  sensor_noise: 0.0
  range_beacon: true
obstacles:
- name: O1
  centre_m: [18.0, 13.6]
  radius_m: 5.0
- name: O2
  centre_m: [32.0, -7.2]
  radius_m: 6.0
- name: O3
  centre_m: [50.0, 8.2]
  radius_m: 4.0
fleet:
  altitude_m: 10.0
  formation_m:
  - [0.0, 0.0]
  - [5.0, 0.0]
  - [2.5, 4.330127]
  - [-2.5, 4.330127]
  - [-5.0, 0.0]
  - [-2.5, -4.330127]
  - [2.5, -4.330127]
  start_m: [0.0, 0.0]
  edges:
  - [1, 2]
  - [1, 3]
  - [1, 4]
  - [1, 5]
  - [1, 6]
  - [1, 7]
  - [2, 3]
  - [2, 7]
  - [3, 4]
  - [4, 5]
  - [5, 6]
  - [6, 7]
  limits: {accel_max_m_s2: 3.0, speed_max_m_s: 5.0}
  max_age_s: 0.5
control:
  gains: {k_F: 0.5, k_v: 6.0, k_rep: 0.01, k_r: 1.0, gamma: 0.5, beta: 1.0}
  avoidance: {method: mapf, rho0_m: 5.0, rho_floor_m: 0.05, k_rep_vapf: 1.0, k_vir: 2.0}
  shrink: {zeta: 1.0, d0_m: 8.0, d0_hysteresis_m: 1.0, rate_per_s: 0.2}
