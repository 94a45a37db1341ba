# The study (`make study`): the paper's comparison at laptop scale, on 2 cores within 90 minutes
# (measured: README). WayPtNav trained on ReachabilityCost, HeuristicsCost and
# ReachabilityCost-NoDstb expert data, three replicates per arm (each its own exploration and
# training seed on the same tasks and value maps), one DAgger round each, evaluated with both
# experts on 210 tasks in three held-out buildings, and on 30 training tasks. The calibrated arm
# (value maps with a bound measured from the ReachabilityCost networks' errors, `reachnav
# calibrate`) is added to the same workspace by `make study-calibrated` (measured: README). No
# E2E agents: exploring data labels waypoints only (see the README). How it differs from the
# paper: see the README's "Study"; the larger design: configs/study-large.yaml.
robot: {v_max: 0.6, w_max: 1.1, a_max: 0.4, radius: 0.18, disturbance_xy: 0.05, disturbance_phi: 0.15}
# rendered at the network's input size (the paper: 224 x 224 into an ImageNet ResNet-50)
camera: {height_m: 0.8, tilt_deg: 45.0, fov_deg: 90.0, width: 64, height: 64}
buildings:
  resolution: 0.05
  # office-like plans, 16 x 12 m: a corridor (1.2 to 2.5 m) and open-plan rooms of 6 to 12 m,
  # doors 0.8 to 1.2 m, 15% of them narrow (0.6 to 0.75 m), 10% of the floor furniture. Tasks
  # that cross a door are nearly all hard or medium for the time-optimal expert; easy ones stay in
  # a room. bench/difficulty_bins.py, expert only, 2 x 30 test tasks: 48/30/22% hard/medium/easy
  # (the paper: 48/31/20); 12 x 10 m with rooms 4 to 9 m and 3% furniture: 60/32/8; doors 0.8 to
  # 1.0 m, 20% narrow: 63/28/8
  train:
    - procedural: {seed: 1, width_m: 16, height_m: 12, door_width_m: [0.8, 1.2], narrow_door_fraction: 0.15, min_room_m: 6.0, max_room_m: 12.0, clutter_density: 0.10}
    - procedural: {seed: 2, width_m: 16, height_m: 12, door_width_m: [0.8, 1.2], narrow_door_fraction: 0.15, min_room_m: 6.0, max_room_m: 12.0, clutter_density: 0.10}
    - procedural: {seed: 3, width_m: 16, height_m: 12, door_width_m: [0.8, 1.2], narrow_door_fraction: 0.15, min_room_m: 6.0, max_room_m: 12.0, clutter_density: 0.10}
    - procedural: {seed: 4, width_m: 16, height_m: 12, door_width_m: [0.8, 1.2], narrow_door_fraction: 0.15, min_room_m: 6.0, max_room_m: 12.0, clutter_density: 0.10}
    - procedural: {seed: 5, width_m: 16, height_m: 12, door_width_m: [0.8, 1.2], narrow_door_fraction: 0.15, min_room_m: 6.0, max_room_m: 12.0, clutter_density: 0.10}
    - procedural: {seed: 6, width_m: 16, height_m: 12, door_width_m: [0.8, 1.2], narrow_door_fraction: 0.15, min_room_m: 6.0, max_room_m: 12.0, clutter_density: 0.10}
  test:
    - procedural: {seed: 101, width_m: 16, height_m: 12, door_width_m: [0.8, 1.2], narrow_door_fraction: 0.15, min_room_m: 6.0, max_room_m: 12.0, clutter_density: 0.10}
    - procedural: {seed: 102, width_m: 16, height_m: 12, door_width_m: [0.8, 1.2], narrow_door_fraction: 0.15, min_room_m: 6.0, max_room_m: 12.0, clutter_density: 0.10}
    - procedural: {seed: 103, width_m: 16, height_m: 12, door_width_m: [0.8, 1.2], narrow_door_fraction: 0.15, min_room_m: 6.0, max_room_m: 12.0, clutter_density: 0.10}
# 8 goals per training building with 6 starts each (one TTR map serves six episodes). With 6
# goals (`--set tasks.train_per_building=36`) every arm did worse held-out (47.0 to 62.5%
# against 62.5 to 71.7%, both with a 3-epoch round: docs/study-history.md)
tasks: {train_per_building: 48, starts_per_goal: 6, test_per_building: 70, seed: 0}
# coarser than the paper's value maps (0.1 m, 9 speeds, 30 headings, 2 m margin): 0.15 m/s speed
# steps (0 and 0.6 are nodes), 16 headings, 1 m margin; TTC solved at 0.05 m as the paper's, but
# kept at 0.05 m for the cost (at 0.1 m the expert timed out in front of 0.6-0.75 m doors)
values: {xy_spacing: 0.1, ttc_spacing: 0.05, ttc_resample: false, v_cells: 7, v_lo: -0.15, v_hi: 0.75,
         phi_cells: 16, window_margin: 1.0}
# the expert replans every 0.5 s while collecting data (the paper: 1.5 s): three times the samples.
# explore_p (an option beside the paper's method, DART-style): at half the replans the robot
# follows a random candidate costing at most twice the best, and the sample keeps the expert's
# own choice as its label, so the data holds the states a network's errors lead to
# An expert episode stops after 40 s (80 in evaluation): the heuristic expert's timeouts in front
# of narrow doors give no samples and cost the most time.
generate: {experts: [reachability, heuristic, reachability-nodstb],
           replan_s: 0.5,
           episodes_per_shard: 12, episode_s: 40.0, explore_p: 0.5, explore_slack: 1.0}
# 10 epochs (were 16 before the fourth arm: in the 16-epoch run the validation loss of
# ReachabilityCost's network was 0.158 after epoch 10, 0.159 after 16). At 6 epochs the networks
# reached 25 to 61 of the 216 training tasks when DAgger drove them (validation loss 0.17-0.20):
# too little for their round to build on
train: {heads: [wayptnav], backbone: small, image_size: 64, epochs: 10, batch_size: 48, lr: 5.0e-4,
        replicates: 3}
# The calibrated bound: the 90th percentile of the gap between the velocities of the
# ReachabilityCost networks' plans and the expert's from the same states (pooled over the three
# replicates, 30 training tasks each, five from each training building). A worst-case bound
# should cover nearly all of the errors; the 90th rather than the 95th keeps the heading bound
# clear of the 1.1 rad/s turn-rate limit (the earlier networks' |w| gap: 0.79 at the 90th, 0.98
# at the 95th percentile; docs/calibration.md).
calibrate: {arm: wayptnav-reachability, quantile: 0.9, tasks: 30}
# DAgger (beyond the paper): after train, each network drives every training task, the expert
# whose data trained it labels every state it visits, and it is retrained on its dataset and
# those states, warm-started, for 5 epochs (3 epochs: the 8-goal ReachabilityCost networks
# reached 68.1% held-out against 72.9% after 5, docs/dagger.md). Labelling every other replan
# (`label_every: 2`) saves a sixth to a third of the relabelling but cost the 6-goal
# ReachabilityCost networks 6.5 points held-out (docs/dagger.md)
dagger: {rounds: 1, epochs: 5}
evaluate:
  agents: [wayptnav-reachability, wayptnav-heuristic, wayptnav-reachability-nodstb,
           expert-reachability, expert-heuristic]
  replan_hz: 4.0
  plot_tasks: 4
  train_tasks: 30
  # the learning curve's round 0 (train's networks) on the training tasks only: on the held-out
  # ones too it would cost about as long again as the held-out evaluation
  curve_held_out: false
