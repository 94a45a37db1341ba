"""Where a trained WayPtNav network errs: at the expert's own states or at the states it drives to.

    python bench/imitation_gap.py CONFIG WORKSPACE [TASKS]

On a finished workspace (`reachnav run`), drives TASKS training and TASKS test tasks twice, once
under the expert and once under the network (wayptnav-reachability), and at every replan compares
the network's waypoint with the expert's choice from the same state. A network that matches the
expert on the expert's states but not on its own has a distribution-shift problem (compounding
errors); one that is off on both has a learning problem.
"""

import sys
from pathlib import Path

import numpy as np

from pipelines.config import load_config
from pipelines.planning.factory import replan_steps
from pipelines.stages import common
from pipelines.stages.common import load_model
from pipelines.stages.evaluate import drive, make_agent, training_sample
from pipelines.stages.plan import make_plan
from pipelines.store import MODEL_FILE, Store


def errors(agent, expert, state, goal, w: float) -> tuple[float, float]:
    """Distance (m) and heading difference (rad) of the network's waypoint, given the previous
    turn rate w, from the expert's choice."""
    agent._w = w
    mine = agent.predict(state, goal)
    best, _ = expert.choose(state, goal)
    if best is None:
        return np.nan, np.nan
    dtheta = (mine[2] - best[2] + np.pi) % (2 * np.pi) - np.pi
    return float(np.hypot(*(mine[:2] - best[:2]))), abs(float(dtheta))


def compared(cfg, building, task, driver, agent, expert, steps: int) -> tuple[str, list]:
    """One episode under `driver`; the network's errors against the expert at every replan."""
    found, w = [], [0.0]
    goal = np.asarray(task["goal"], float)

    def compare(step, state, plan):
        found.append(errors(agent, expert, state, goal, w[0]))
        w[0] = float(plan.u_ref[min(steps, len(plan.u_ref)) - 1, 1])  # what the next query sees
        agent._w = w[0]

    return drive(cfg, driver, building, task, steps, on_replan=compare).outcome, found


def summary(label: str, rows: list) -> str:
    """Median and mean position and heading errors of a set of replans."""
    e = np.array([r for r in rows if np.isfinite(r[0])]).reshape(-1, 2)
    return (
        f"{label:26s} {len(e):5d} replans  waypoint off by {np.median(e[:, 0]):.2f} m median "
        f"({e[:, 0].mean():.2f} mean), heading {np.degrees(np.median(e[:, 1])):.0f} deg median "
        f"({np.degrees(e[:, 1].mean()):.0f} mean)"
    )


def main(config: str, workspace: str, n: int = 20) -> None:
    """Print the network's errors at expert states and at its own, on training and test tasks."""
    cfg = load_config(config)
    plan = make_plan(cfg, Store(Path(workspace)), common.fingerprints(cfg))
    model = str(plan.train[("wayptnav", "reachability", 0)].path / MODEL_FILE)
    load_model(model, "wayptnav")
    buildings = {b.name: b for _, b in common.buildings_of(cfg)}
    splits = {"training": plan.values["dstb"], "test": plan.test_values["dstb"]}
    for name, values in splits.items():
        tasks = values.manifest()["tasks"]
        chosen = training_sample(tasks, n) if name == "training" else tasks[:n]
        at_expert, at_network, outcomes = [], [], []
        for task in chosen:
            building = buildings[task["building"]]
            steps = replan_steps(1.0 / cfg.evaluate.replan_hz)
            agent = make_agent(cfg, "wayptnav-reachability", building, task, model, None, steps)
            expert = common.make_expert(cfg, "reachability", building, task, values.path)
            at_expert += compared(cfg, building, task, expert, agent, expert, steps)[1]
            outcome, found = compared(cfg, building, task, agent, agent, expert, steps)
            at_network += found
            outcomes.append(outcome)
        print(f"{len(chosen)} {name} tasks, network outcomes: ", end="")
        print({o: outcomes.count(o) for o in sorted(set(outcomes))})
        print("  " + summary("at the expert's states", at_expert))
        print("  " + summary("at the network's states", at_network))


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *(int(a) for a in sys.argv[3:4]))
