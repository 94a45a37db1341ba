"""The reachability expert on the three ROS maps of tests/data/maps, with the study's value maps.

    python bench/expert_on_ros_maps.py [TASKS_PER_MAP] [WORKSPACE]

Samples TASKS_PER_MAP (20) tasks per map by the paper's rules, solves their value maps as
configs/study.yaml does, drives the reachability expert at 4 Hz and prints its success among the
tasks whose TTR at the start is below the cap (and how many are not).
"""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
MAPS = ("depot", "tb3_sandbox", "warehouse")


def config(tasks: int) -> dict:
    """The study's config with the ROS maps as test buildings and the expert as the only agent."""
    cfg = yaml.safe_load((ROOT / "configs" / "study.yaml").read_text())
    cfg["buildings"]["train"] = [{"procedural": {"seed": 1, "width_m": 6, "height_m": 5}}]
    cfg["buildings"]["test"] = [
        {"rosmap": str(ROOT / "tests" / "data" / "maps" / f"{name}.yaml")} for name in MAPS
    ]
    cfg["tasks"] = {"train_per_building": 1, "test_per_building": tasks, "seed": 0}
    cfg["generate"]["experts"] = ["reachability"]
    cfg["train"]["heads"] = ["wayptnav"]
    cfg["evaluate"] = {"agents": ["expert-reachability"], "plot_tasks": 0, "train_tasks": 0}
    return cfg


def main(tasks: int = 20, workspace: str | None = None) -> None:
    """Run compute-values and evaluate, then print the expert's rate per map."""
    with tempfile.TemporaryDirectory() as tmp:
        ws = Path(workspace or Path(tmp) / "ws")
        cfg = Path(tmp) / "ros.yaml"
        cfg.write_text(yaml.safe_dump(config(tasks)))
        base = [sys.executable, "-m", "reachnav_cli.main", "--config", str(cfg)]
        base += ["--workspace", str(ws), "--quiet"]
        subprocess.run([*base, "compute-values"], check=True)
        subprocess.run([*base, "--workers", "1", "evaluate"], check=True, capture_output=True)
        doc = json.loads(next(ws.glob("evaluate/*/metrics.json")).read_text())
        reachable = {
            t["task_id"]
            for p in ws.glob("compute-values/*/manifest.json")
            for t in json.loads(p.read_text())["tasks"]
            if t["reachable"]
        }
        episodes = doc["episodes"]["expert-reachability"]
        for name in MAPS:
            mine = [e for e in episodes if e["building"] == name and e["task_id"] in reachable]
            ok = sum(e["outcome"] == "success" for e in mine)
            print(f"{name:12s} expert-reachability reached {ok} of {len(mine)} reachable goals")
        left = len([e for e in episodes if e["task_id"] not in reachable])
        print(f"tasks the value maps call unreachable (not counted): {left}")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]), *sys.argv[2:3])
