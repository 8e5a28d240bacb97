name: launch_two
description: smallest valid fleet, for the supervisor tests (the children are fakes)
run: {duration_s: 20}
source:
  gaussians: [{amplitude: 20.0, sigma_x_m: 20.0, sigma_y_m: 20.0}]
  start_m: [30.0, 0.0]
obstacles: []
fleet:
  formation_m: [[0.0, 0.0], [-5.0, 2.5]]
  start_m: [1.0, -2.0]
  edges: [[1, 2]]
control:
  gains: {k_F: 0.5, k_v: 6.0, k_rep: 0.01, k_r: 1.0, gamma: 0.5, beta: 1.0}
  avoidance: {method: mapf}
