"""`reachnav calibrate`: the disturbance bound measured from a trained network's errors.

The paper chose its bound (0.05 m/s in x, y, 0.15 rad/s in heading) "based on empirical results"
to stand for the network's prediction errors, and names measuring it as future work. Here each
replicate of `calibrate.arm`'s network drives `calibrate.tasks` training tasks, shared among
the training buildings and spread over each one's goals, in closed loop (the DAgger stage's
pass, pipelines/stages/dagger.py: the network always drives); at each of its replans the arm's
expert plans from the same state, and the per-step gap between the two plans' velocities is
kept. The bound of the `calibrated` value maps is the `calibrate.quantile` of the gaps pooled
over the replicates: |(vx, vy)| for the xy disc, |w| for the heading. Those value maps are
solved here once the measurement is done; the reachability-calibrated expert then generates and
trains like the others.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pipelines.config import Config
from pipelines.errors import ReachnavError
from pipelines.stages import common
from pipelines.stages.compute_values import compute_variant
from pipelines.stages.dagger import GAPS_FILE, Pass, drive_and_label
from pipelines.stages.plan import CALIBRATED, Plan, final_models, replicate_name

WAITING = "waits for `reachnav calibrate` (the bound is measured from a trained network)"


def run(session, force: bool = False):
    """The measurement of every replicate of the arm, then the calibrated value maps."""
    cfg: Config = session.config
    plan = common.plan_for(session)
    if not plan.calibration:
        yield "calibrate: no expert plans on calibrated value maps (reachability-calibrated)"
        return
    head, _, expert = cfg.calibrate.arm.partition("-")
    models = final_models(plan.train, plan.dagger)
    for r, art in plan.calibration.items():
        label = f"calibrate [{replicate_name(cfg.calibrate.arm, r)}]"
        pass_ = Pass(0, models[(head, expert, r)], art, 0.0)
        replicate = common.replicate_session(session, r)
        yield drive_and_label(
            replicate, plan, (head, expert, r), pass_, label, force, cfg.calibrate.tasks
        )
    bound = measured_bound(cfg, plan)
    yield (
        f"calibrate: the {cfg.calibrate.quantile:g} quantile of the velocity gaps over "
        f"{bound['steps']} steps: |(dx, dy)| <= {bound['xy']:.4f} m/s, |dphi| <= "
        f"{bound['phi']:.4f} rad/s (the paper: {cfg.robot.disturbance_xy:g}, "
        f"{cfg.robot.disturbance_phi:g})"
    )
    bounded = calibrated_config(cfg, plan)
    for split, values in (("train", plan.values), ("test", plan.test_values)):
        if CALIBRATED in values:
            yield compute_variant(session, bounded, CALIBRATED, split, values[CALIBRATED], force)


def pooled_gaps(plan: Plan) -> np.ndarray:
    """The per-step velocity gaps (vx, vy, w) of every replicate's measurement, in order."""
    parts = []
    for r, art in plan.calibration.items():
        manifest = common.require_intact(art, f"the measured errors of replicate {r}", WAITING)
        parts += [np.load(art.unit_path(name) / GAPS_FILE) for name in manifest["units"]]
    return np.concatenate(parts) if parts else np.zeros((0, 3), np.float32)


def measured_bound(cfg: Config, plan: Plan) -> dict:
    """The calibrated bound: the configured quantile of the pooled |(vx, vy)| and |w| gaps."""
    gaps = pooled_gaps(plan)
    if not len(gaps):
        raise ReachnavError(
            f"calibrate: {cfg.calibrate.arm}'s networks made no replans on their "
            f"{cfg.calibrate.tasks} training tasks: no errors to take a bound from"
        )
    q = cfg.calibrate.quantile
    return {
        "quantile": q,
        "steps": int(len(gaps)),
        "xy": float(np.quantile(np.hypot(gaps[:, 0], gaps[:, 1]), q)),
        "phi": float(np.quantile(np.abs(gaps[:, 2]), q)),
    }


def calibrated_config(cfg: Config, plan: Plan) -> Config:
    """The config whose robot has the measured bound; an error when it would leave the robot
    no control (a bound at or beyond the speed or turn-rate limit)."""
    bound = measured_bound(cfg, plan)
    robot = cfg.robot
    if bound["xy"] >= robot.v_max or bound["phi"] >= robot.w_max:
        raise ReachnavError(
            f"{cfg.source}: calibrate.quantile {bound['quantile']:g}: the measured bound "
            f"(|(dx, dy)| {bound['xy']:.3f} m/s, |dphi| {bound['phi']:.3f} rad/s) reaches the "
            f"robot's limits (v_max {robot.v_max:g}, w_max {robot.w_max:g}): the disturbance "
            "would overpower every control; choose a lower quantile"
        )
    robot = dataclasses.replace(robot, disturbance_xy=bound["xy"], disturbance_phi=bound["phi"])
    return dataclasses.replace(cfg, robot=robot)
