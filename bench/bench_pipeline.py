"""Throughput on a procedural building at 224 x 224: compute-values units, generate samples/s."""

import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

CONFIG = {
    "camera": {"width": 224, "height": 224},
    "buildings": {
        "train": [{"procedural": {"seed": 7, "width_m": 12, "height_m": 10}}],
        "test": [{"procedural": {"seed": 8, "width_m": 8, "height_m": 6}}],
    },
    "tasks": {"train_per_building": 16, "test_per_building": 1},
    "generate": {"experts": ["reachability"], "episodes_per_shard": 4},
    "evaluate": {"agents": ["expert-reachability"]},
}


def stage(ws: Path, cfg: Path, name: str) -> tuple[float, str]:
    """Run one stage in a fresh process; its wall time and output."""
    start = time.perf_counter()
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "reachnav_cli.main",
            "--config",
            str(cfg),
            "--workspace",
            str(ws),
            "--quiet",
            "--workers",
            "2",
            name,
        ],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return time.perf_counter() - start, out


def main() -> None:
    """Print seconds per value unit and generated samples per second (value maps precomputed)."""
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / "bench.yaml"
        cfg.write_text(yaml.safe_dump(CONFIG))
        ws = Path(tmp) / "ws"
        seconds, out = stage(ws, cfg, "compute-values")
        print(
            f"compute-values (paper grids: 0.1 m, 9 speeds, 30 headings): {seconds:.1f} s; "
            f"{out.strip()}"
        )
        seconds, out = stage(ws, cfg, "generate")
        samples = int(re.search(r"(\d+) samples", out).group(1))
        print(
            f"generate at 224 x 224, 2 workers: {samples} samples in {seconds:.1f} s "
            f"= {samples / seconds:.1f} samples/s (process start and numba cache load included)"
        )
        print(out.strip())
        units = [json.loads(p.read_text()) for p in ws.glob("generate/*/units/*/unit.json")]
        busy = sum(u["seconds"] for u in units)
        print(
            "generate inside the units: "
            f"{sum(u['samples'] for u in units) / busy * 2:.1f} samples/s "
            "on 2 workers (sum of samples / sum of unit seconds x 2: no process start)"
        )


if __name__ == "__main__":
    main()
