"""Whole stages on one workspace per worker count: compute-values, generate at 224 x 224, train
(a small WayPtNav network), evaluate (both experts and the network).

Each stage runs as a user runs it (a fresh `reachnav` process: process start and numba cache
loads included) with `--workers 1` (one process, its kernels on every core) and `--workers 2`
(two single-threaded workers), so the table shows which is faster on this machine. A first pass
of the stages, timed apart, fills numba's kernel cache (as the first run after a change to
the package's source does), so neither column pays the compile.
"""

import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

BUILDING = {"width_m": 12, "height_m": 10, "min_room_m": 3.5, "max_room_m": 7.0}
CONFIG = {  # the study's grids and experts on one training and one test building
    "camera": {"width": 224, "height": 224},
    "buildings": {
        "train": [{"procedural": {"seed": 1, **BUILDING}}],
        "test": [{"procedural": {"seed": 101, **BUILDING}}],
    },
    "tasks": {"train_per_building": 12, "starts_per_goal": 6, "test_per_building": 6},
    "values": {
        "ttc_spacing": 0.05,
        "ttc_resample": False,
        "v_cells": 7,
        "v_lo": -0.15,
        "v_hi": 0.75,
        "phi_cells": 16,
        "window_margin": 1.0,
    },
    "generate": {"experts": ["reachability"], "replan_s": 0.5, "episodes_per_shard": 3},
    # the network drives as the study's do (64 px); its skill does not matter here, its cost does
    "train": {"heads": ["wayptnav"], "image_size": 64, "epochs": 2, "batch_size": 16},
    "evaluate": {"agents": ["expert-reachability", "expert-heuristic", "wayptnav-reachability"]},
}
STAGES = ("compute-values", "generate", "train", "evaluate")


def stage(ws: Path, cfg: Path, name: str, workers: int) -> tuple[float, str]:
    """Run one stage in a fresh process; its wall time and output."""
    args = ["--config", str(cfg), "--workspace", str(ws), "--quiet", "--workers", str(workers)]
    start = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-m", "reachnav_cli.main", *args, name],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return time.perf_counter() - start, out


def episodes(ws: Path) -> int:
    """Episodes the evaluation drove (every agent, every task)."""
    return sum(
        json.loads(p.read_text())["episodes"] for p in ws.glob("evaluate/*/units/*/unit.json")
    )


def unit_seconds(ws: Path) -> str:
    """Seconds an episode inside the evaluation's units, the experts' and the network's apart."""
    by = {}
    for path in ws.glob("evaluate/*/units/*/unit.json"):
        unit = json.loads(path.read_text())
        kind = "expert" if unit["agent"].startswith("expert-") else "network"
        seconds, n = by.get(kind, (0.0, 0))
        by[kind] = (seconds + unit["seconds"], n + unit["episodes"])
    return "inside units " + ", ".join(f"{k} {s / n:.2f} s" for k, (s, n) in sorted(by.items()))


def main() -> None:
    """Print each stage's wall time with 1 and 2 workers, samples/s and seconds per episode."""
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "bench.yaml"
        cfg.write_text(yaml.safe_dump(CONFIG))
        start = time.perf_counter()
        for name in STAGES:
            stage(Path(tmp) / "warm", cfg, name, 1)
        warm = time.perf_counter() - start
        rows = {name: {} for name in STAGES}
        for workers in (1, 2):
            ws = Path(tmp) / f"ws{workers}"
            for name in STAGES:
                seconds, out = stage(ws, cfg, name, workers)
                note = ""
                if name == "generate":
                    samples = int(re.search(r"(\d+) samples", out).group(1))
                    note = f" ({samples / seconds:.1f} samples/s)"
                if name == "evaluate":
                    note = f" ({seconds / episodes(ws):.2f} s an episode; {unit_seconds(ws)})"
                rows[name][workers] = f"{seconds:.1f} s{note}"
        print(
            f"the study's grids, 1 training + 1 test building; a first pass of the stages "
            f"{warm:.1f} s (the kernels compiled, if the cache did not hold them); then stage "
            "wall times:"
        )
        print(f"{'stage':16s} {'--workers 1':60s} --workers 2")
        for name, by in rows.items():
            print(f"{name:16s} {by[1]:60s} {by[2]}")


if __name__ == "__main__":
    main()
