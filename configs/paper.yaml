# The paper-scale run, for a GPU machine: 25 procedural training buildings x 500 tasks (about 150k
# samples at 1.5 s replans), 224 x 224 images, ResNet-50, 200 held-out test tasks, the replan sweep.
# Set train.backbone_weights to a local torchvision ResNet-50 ImageNet state dict to fine-tune as
# the paper did; nothing is downloaded. See the README for its cost in time and disk.
robot: {v_max: 0.6, w_max: 1.1, a_max: 0.4, radius: 0.18, disturbance_xy: 0.05, disturbance_phi: 0.15}
camera: {height_m: 0.8, tilt_deg: 45.0, fov_deg: 90.0, width: 224, height: 224}
buildings:
  resolution: 0.05
  train:
  - procedural: {seed: 1, width_m: 20, height_m: 16}
  - procedural: {seed: 2, width_m: 20, height_m: 16}
  - procedural: {seed: 3, width_m: 20, height_m: 16}
  - procedural: {seed: 4, width_m: 20, height_m: 16}
  - procedural: {seed: 5, width_m: 20, height_m: 16}
  - procedural: {seed: 6, width_m: 20, height_m: 16}
  - procedural: {seed: 7, width_m: 20, height_m: 16}
  - procedural: {seed: 8, width_m: 20, height_m: 16}
  - procedural: {seed: 9, width_m: 20, height_m: 16}
  - procedural: {seed: 10, width_m: 20, height_m: 16}
  - procedural: {seed: 11, width_m: 20, height_m: 16}
  - procedural: {seed: 12, width_m: 20, height_m: 16}
  - procedural: {seed: 13, width_m: 20, height_m: 16}
  - procedural: {seed: 14, width_m: 20, height_m: 16}
  - procedural: {seed: 15, width_m: 20, height_m: 16}
  - procedural: {seed: 16, width_m: 20, height_m: 16}
  - procedural: {seed: 17, width_m: 20, height_m: 16}
  - procedural: {seed: 18, width_m: 20, height_m: 16}
  - procedural: {seed: 19, width_m: 20, height_m: 16}
  - procedural: {seed: 20, width_m: 20, height_m: 16}
  - procedural: {seed: 21, width_m: 20, height_m: 16}
  - procedural: {seed: 22, width_m: 20, height_m: 16}
  - procedural: {seed: 23, width_m: 20, height_m: 16}
  - procedural: {seed: 24, width_m: 20, height_m: 16}
  - procedural: {seed: 25, width_m: 20, height_m: 16}
  test:
  - procedural: {seed: 1001, width_m: 20, height_m: 16}
tasks: {train_per_building: 500, test_per_building: 200, seed: 0, start_clearance: 0.5, goal_clearance: 0.5,
  max_geodesic: 6.0, min_geodesic: 1.0, detour_max: 0.5}
values: {xy_spacing: 0.1, ttc_spacing: 0.05, v_cells: 9, v_lo: -0.1, v_hi: 0.7, phi_cells: 30, window_margin: 2.0,
  goal_radius: 0.1, cap: 100.0}
generate:
  experts: [reachability, heuristic, reachability-nodstb]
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
  backbone: resnet50
  backbone_weights: ''
  image_size: 224
  batch_size: 48
  lr: 0.0001
  weight_decay: 1.0e-06
  epochs: 20
  augment_prob: 0.5
  val_fraction: 0.1
  split_by: episode
  seed: 0
evaluate:
  agents: [wayptnav-reachability, wayptnav-heuristic, wayptnav-reachability-nodstb, e2e-reachability,
    e2e-heuristic, expert-reachability, expert-heuristic]
  replan_hz: 4.0
  sweep_hz: [0.67, 1.0, 2.0, 4.0, 6.67]
  episode_s: 80.0
  plot_tasks: 4
