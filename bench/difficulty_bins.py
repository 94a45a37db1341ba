"""Difficulty bins of the study's test tasks under other floor plans, the reachability expert only.

    python bench/difficulty_bins.py [TASKS_PER_BUILDING] [VARIANT ...]

For each plan variant, the study's two test buildings (seeds 101, 102) are drawn with the
variant's plan, TASKS_PER_BUILDING (30) tasks each are sampled by the paper's rules and solved
as configs/study.yaml does, and the reachability expert drives them at 4 Hz. Prints the share of
tasks in each bin (by the expert's minimum distance to the dilated obstacles), and how many tasks
start and end in different rooms (these cross a door) with their bins.
"""

import collections
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

from pipelines.world.procedural import ProceduralSpec, procedural_map

ROOT = Path(__file__).resolve().parents[1]
BINS = ("hard", "medium", "easy")
# plan changes against the study's test buildings
VARIANTS = {
    "study": {},
    "small-rooms": {"width_m": 12, "height_m": 10, "min_room_m": 4.0, "max_room_m": 9.0,
                    "clutter_density": 0.03},
    "one-room": {"width_m": 12, "height_m": 10},
    "narrow-doors": {"door_width_m": [0.8, 1.0], "narrow_door_fraction": 0.2},
}  # fmt: skip


def config(tasks: int, change: dict) -> dict:
    """The study's config, its test buildings changed, the expert as the only agent."""
    cfg = yaml.safe_load((ROOT / "configs" / "study.yaml").read_text())
    cfg["buildings"]["train"] = [{"procedural": {"seed": 1, "width_m": 6, "height_m": 5}}]
    for b in cfg["buildings"]["test"]:
        b["procedural"].update(change)
    cfg["tasks"] = {"train_per_building": 1, "test_per_building": tasks, "seed": 0}
    cfg["generate"]["experts"] = ["reachability"]
    cfg["train"]["heads"] = ["wayptnav"]
    cfg["evaluate"] = {"agents": ["expert-reachability"], "plot_tasks": 0, "train_tasks": 0}
    return cfg


def crossing(cfg: dict, tasks: list[dict]) -> set[str]:
    """Ids of the tasks whose start and goal lie in different rooms of their procedural building."""
    labels = {}
    for b in cfg["buildings"]["test"]:
        spec = ProceduralSpec(**b["procedural"])
        omap, labels[f"procedural-{spec.seed}"] = procedural_map(spec)
    xs, ys = omap.cell_centers()

    def room(building, xy):
        return labels[building][np.abs(ys - xy[1]).argmin(), np.abs(xs - xy[0]).argmin()]

    return {
        t["task_id"]
        for t in tasks
        if room(t["building"], t["start"]) != room(t["building"], t["goal"])
    }


def run(name: str, tasks: int) -> None:
    """Solve and drive one variant's tasks; print its bins."""
    cfg = config(tasks, VARIANTS[name])
    with tempfile.TemporaryDirectory() as tmp:
        ws, path = Path(tmp) / "ws", Path(tmp) / f"{name}.yaml"
        path.write_text(yaml.safe_dump(cfg))
        base = [sys.executable, "-m", "reachnav_cli.main", "--config", str(path)]
        base += ["--workspace", str(ws), "--quiet"]
        subprocess.run([*base, "compute-values"], check=True, capture_output=True)
        subprocess.run([*base, "--workers", "1", "evaluate"], check=True, capture_output=True)
        doc = json.loads(next(ws.glob("evaluate/*/metrics.json")).read_text())
        listed = [
            t for p in ws.glob("compute-values/*/tasks.json") for t in json.loads(p.read_text())
        ]
    test = [t for t in listed if t["split"] == "test"]
    bins = collections.Counter(doc["difficulty"].values())
    doors = crossing(cfg, test)
    through = collections.Counter(b for k, b in doc["difficulty"].items() if k in doors)
    n = sum(bins.values())
    shares = " / ".join(f"{b} {bins[b]} ({100 * bins[b] / n:.0f}%)" for b in BINS)
    split = " / ".join(str(through[b]) for b in BINS)
    print(f"{name:13s} {n} tasks: {shares}; {len(doors)} cross a door ({split} of them)")


def main(tasks: int = 30, *names: str) -> None:
    """Run the named variants (all by default)."""
    for name in names or VARIANTS:
        run(name, tasks)


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]), *sys.argv[2:])
