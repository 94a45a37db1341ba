# A small run of the whole pipeline that finishes in minutes on a 2-core laptop:
# two procedural training buildings and a held-out one, both experts, both network heads.
robot: {v_max: 0.6, w_max: 1.1, a_max: 0.4, radius: 0.18, disturbance_xy: 0.05, disturbance_phi: 0.15}
camera: {height_m: 0.8, tilt_deg: 45.0, fov_deg: 90.0, width: 128, height: 128}
buildings:
  resolution: 0.05
  train:
    - procedural: {seed: 1, width_m: 10, height_m: 8}
    - procedural: {seed: 2, width_m: 10, height_m: 8}
  test:
    - procedural: {seed: 101, width_m: 10, height_m: 8}
tasks: {train_per_building: 20, test_per_building: 10, seed: 0}
values: {xy_spacing: 0.1, ttc_spacing: 0.05, v_cells: 9, v_lo: -0.1, v_hi: 0.7, phi_cells: 24, window_margin: 1.5}
generate: {experts: [reachability, heuristic], replan_s: 1.5, episodes_per_shard: 10}
# lr 5e-4 instead of the paper's 1e-4: a few hundred samples need more steps per sample to learn;
# batch 16: the heuristic expert times out in front of most doors, and its data is a few dozen samples
train: {heads: [wayptnav, e2e], backbone: small, image_size: 64, epochs: 30, batch_size: 16, lr: 5.0e-4}
evaluate:
  agents: [wayptnav-reachability, wayptnav-heuristic, e2e-reachability, e2e-heuristic,
           expert-reachability, expert-heuristic]
  replan_hz: 4.0
  plot_tasks: 4
