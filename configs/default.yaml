# The paper's parameters (docs/paper.md). Every key is checked; see `reachnav --help`.
robot:
  v_max: 0.6            # m/s
  w_max: 1.1            # rad/s
  a_max: 0.4            # m/s^2
  radius: 0.18          # obstacles are dilated by this (m)
  disturbance_xy: 0.05  # worst-case xy disturbance disc (m/s)
  disturbance_phi: 0.15 # worst-case heading disturbance (rad/s)
camera:
  height_m: 0.8
  tilt_deg: 45.0
  fov_deg: 90.0
  width: 224
  height: 224
buildings:
  resolution: 0.05
  train:
    - procedural: {seed: 1, width_m: 16, height_m: 12}
    - procedural: {seed: 2, width_m: 16, height_m: 12}
    - procedural: {seed: 3, width_m: 16, height_m: 12}
  test:
    - procedural: {seed: 101, width_m: 16, height_m: 12}
tasks:
  train_per_building: 200
  test_per_building: 200
  seed: 0
  start_clearance: 0.5
  goal_clearance: 0.5
  max_geodesic: 6.0
  min_geodesic: 1.0
  detour_max: 0.5
values:
  xy_spacing: 0.1
  ttc_spacing: 0.05     # TTC solved at 0.05 m and stored at 0.1 m, as the paper
  v_cells: 9            # 0.1 m/s over [-0.1, 0.7]; the outer two are guards
  v_lo: -0.1
  v_hi: 0.7
  phi_cells: 30         # 12 degree cells
  window_margin: 2.0
  goal_radius: 0.1
  cap: 100.0
generate:
  experts: [reachability, heuristic]
  replan_s: 1.5
  horizon_s: 6.0
  alpha: 30.0
  episode_s: 80.0
  goal_radius: 0.3
  keep_failures: false
  episodes_per_shard: 25
  seed: 0
train:
  heads: [wayptnav, e2e]
  backbone: small
  backbone_weights: ""
  image_size: 96
  batch_size: 48
  lr: 1.0e-4
  weight_decay: 1.0e-6
  epochs: 10
  augment_prob: 0.5
  val_fraction: 0.1
  split_by: episode
  seed: 0
evaluate:
  agents: [wayptnav-reachability, wayptnav-heuristic, e2e-reachability, e2e-heuristic,
           expert-reachability, expert-heuristic]
  replan_hz: 4.0
  sweep_hz: []
  episode_s: 80.0
  plot_tasks: 4
