"""Expert episodes as training samples: one per replan, in the schema of datasets.FEATURES."""

from __future__ import annotations

import numpy as np

from pipelines.datasets import FEATURES, normalization_stats, write_shard
from pipelines.dynamics import to_robot_frame


def episode_samples(result, renderer, k: int, episode_id: int, rows=None) -> dict:
    """One sample per replan (or per replan of `rows`, indices in order): image, speeds, goal
    and waypoint in the robot frame, the k controls applied after it, the state; `renderer`
    draws the camera view at each replan's pose."""
    replans = result.replans
    states = np.array([r["state"] for r in replans], dtype=np.float64).reshape(-1, 4)
    prev_w = [0.0] + [
        float(r["controls"][-1, 1]) if len(r["controls"]) else 0.0 for r in replans[:-1]
    ]
    rows = np.arange(len(replans)) if rows is None else np.asarray(rows, np.int64)
    states, prev_w, replans = states[rows], np.asarray(prev_w)[rows], [replans[i] for i in rows]
    spec = renderer.spec
    return {
        "image": np.stack([renderer.render(s[0], s[1], s[3]) for s in states]).astype(np.uint8)
        if len(states)
        else np.zeros((0, spec.height, spec.width, 3), np.uint8),
        "speed": np.column_stack([states[:, 2], prev_w]).astype(np.float32),
        "goal": to_robot_frame(states, np.asarray(result.task.goal, float)).astype(np.float32),
        "waypoint": np.array([_waypoint(r) for r in replans], np.float32).reshape(-1, 3),
        "controls": np.stack([_pad(r["controls"], k) for r in replans]).astype(np.float32)
        if replans
        else np.zeros((0, k, 2), np.float32),
        "state": states.astype(np.float32),
        "episode": np.full(len(replans), episode_id, np.int64),
        "step": np.array([r["step"] for r in replans], np.int32),
    }


def write_samples(path, rows: list[dict], attrs: dict) -> dict:
    """Episodes' samples (episode_samples' columns) as one shard: its summary and statistics."""
    columns = {k: np.concatenate([r[k] for r in rows]) for k in rows[0]}
    info = write_shard(path, columns, attrs)
    return {
        "samples": int(len(columns["step"])),
        "shard": info,
        "stats": normalization_stats(columns),
    }


def feature_table(height: int, width: int, k: int) -> dict:
    """Each feature's dtype, per-sample shape (H, W, K resolved) and units, for a manifest."""
    sizes = {"H": height, "W": width, "K": k}
    return {
        name: {
            "dtype": f.dtype,
            "shape": [sizes.get(d, d) for d in f.shape],
            "units": f.units,
        }
        for name, f in FEATURES.items()
    }


def _waypoint(replan: dict) -> np.ndarray:
    """The waypoint the expert chose at a replan (zeros when it chose to stop)."""
    w = replan["waypoint"]
    return np.zeros(3) if w is None else np.asarray(w, float)


def _pad(controls: np.ndarray, k: int) -> np.ndarray:
    """Controls over exactly k steps: a replan cut short by the episode end repeats its last row."""
    controls = np.asarray(controls, float).reshape(-1, 2)
    if len(controls) == 0:
        return np.zeros((k, 2))
    return np.concatenate([controls, np.repeat(controls[-1:], k - len(controls), 0)])[:k]
