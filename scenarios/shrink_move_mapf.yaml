name: shrink_move_mapf
description: Table 2 row 5 - gap layout with moving O3, shrinking, modified APF (paper Figs. 7-8)
run:
  dt_s: 0.01               # physics step of the in-process simulator
  control_rate_hz: 100     # the law runs at this rate in sim and fleet alike (ZOH between); default 50
  duration_s: 150          # give up after this: seeking time then null
  stop_at_capture: true
  capture_radius_m: 1.0
  seed: 0
source:
  gaussians:               # Eq. 1, both centred on c(t)
    - {amplitude: 20.0, sigma_x_m: 20.0, sigma_y_m: 20.0}
    - {amplitude: 45.0, sigma_x_m: 70.0, sigma_y_m: 70.0}
  start_m: [65.0, 20.0]    # c0
  end_m: [75.0, -5.0]      # c_end; the source stops there
  speed_m_s: 0.8
  sinusoid: {amplitude_m: 0.0, omega_rad_s: 0.0}
  scaling: {period_s: 0.0, factors: [1.0]}   # Eq. 4; period 0 = off
  sensor_noise: 0.0        # std of noise on psi
  range_beacon: true       # rho_t of MAPF is a range reading; false: rho_t = 1
obstacles:                 # gap layout with O3 moving: it crosses the route ahead of the fleet
  - {name: O1, centre_m: [30.0, -4.8], radius_m: 5.0}
  - {name: O2, centre_m: [30.0, 11.2], radius_m: 5.0}
  - {name: O3, centre_m: [52.0, -11.0], radius_m: 4.0, velocity_m_s: [0.0, 0.4], end_m: [52.0, 9.0]}
fleet:
  altitude_m: 10.0
  formation_m:             # r_F per agent, agent 1 (the centre) first: hexagon of 5 m, vertex forward
    - [0.0, 0.0]
    - [5.0, 0.0]
    - [2.5, 4.330127]
    - [-2.5, 4.330127]
    - [-5.0, 0.0]
    - [-2.5, -4.330127]
    - [2.5, -4.330127]
  start_m: [0.0, 0.0]      # formation centre at release; agent i starts at start_m + formation_m[i]
  edges: [[1,2],[1,3],[1,4],[1,5],[1,6],[1,7],[2,3],[3,4],[4,5],[5,6],[6,7],[7,2]]   # wheel
  limits: {accel_max_m_s2: 3.0, speed_max_m_s: 5.0}
  max_age_s: 0.5           # neighbour data older than this counts as missing
control:
  gains: {k_F: 0.5, k_v: 6.0, k_rep: 0.01, k_r: 1.0, gamma: 0.5, beta: 1.0}
  avoidance:
    method: mapf           # mapf | vapf
    rho0_m: 5.0
    rho_floor_m: 0.05
    k_rep_vapf: 1.0        # VAPF radial coefficient (MODEL.md)
    k_vir: 2.0             # VAPF virtual-force gain
  shrink: {zeta: 0.4, d0_m: 8.0, d0_hysteresis_m: 1.0, rate_per_s: 0.2}   # shrinks to 0.4 within d0 of an obstacle
