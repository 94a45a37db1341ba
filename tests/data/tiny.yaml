# A pipeline small enough for the test suite: all four stages in well under a minute.
camera: {width: 32, height: 32}
buildings:
  train:
    - procedural: {seed: 1, width_m: 6, height_m: 5, corridor: false, min_room_m: 2.5}
  test:
    - procedural: {seed: 2, width_m: 6, height_m: 5, corridor: false, min_room_m: 2.5}
tasks: {train_per_building: 4, test_per_building: 2, seed: 0, max_geodesic: 4.0}
values: {xy_spacing: 0.25, ttc_spacing: 0.25, v_cells: 5, v_lo: -0.2, v_hi: 0.6, phi_cells: 12, window_margin: 1.0}
generate: {experts: [reachability, heuristic], keep_failures: true, replan_s: 1.5, episodes_per_shard: 2, episode_s: 30.0}
train: {heads: [wayptnav, e2e], image_size: 32, epochs: 1, batch_size: 8, augment_prob: 0.0, val_fraction: 0.25}
evaluate:
  agents: [wayptnav-reachability, e2e-reachability, expert-reachability]
  episode_s: 20.0
  sweep_hz: [1.0]
  plot_tasks: 2
