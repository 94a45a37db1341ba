"""Synthetic shards whose labels are simple functions of a bright bar's image column and goal."""

import numpy as np
import pytest

from pipelines.datasets import merge_stats, normalization_stats, write_shard

SIZE = 32
K = 5


def synthetic_columns(n: int, seed: int, first_episode: int = 0, controls: bool = True) -> dict:
    """n samples, episodes of 10: a vertical bar at column c, redder with c; labels from c, goal."""
    rng = np.random.default_rng(seed)
    col = rng.integers(2, SIZE - 2, n)
    u = (col - (SIZE - 1) / 2) / ((SIZE - 1) / 2)  # bar position in [-1, 1]
    image = np.full((n, SIZE, SIZE, 3), 30, np.uint8)
    for i, c in enumerate(col):
        image[i, :, c - 2 : c + 3] = (130 + 120 * u[i], 200, 90)
        image[i, :, :, 0] = image[i, :, :, 0] // 2 + int(60 + 60 * u[i])
    goal = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    cols = {
        "image": image,
        "speed": rng.uniform(0, 0.6, (n, 2)).astype(np.float32),
        "goal": goal,
        "waypoint": np.stack(
            [1.0 + 0.5 * u + 0.3 * goal[:, 0], 0.8 * u, 1.2 * u + 0.3 * goal[:, 1]], 1
        ).astype(np.float32),
        "state": rng.normal(size=(n, 4)).astype(np.float32),
        "episode": (first_episode + np.arange(n) // 10).astype(np.int64),
        "step": (np.arange(n) % 10).astype(np.int32),
    }
    if controls:
        k = np.arange(1, K + 1) / K
        v = 0.3 + 0.2 * u[:, None] * k
        w = 0.8 * u[:, None] + 0.2 * goal[:, 1:2] * k
        cols["controls"] = np.stack([v, w], 2).astype(np.float32)
    return cols


@pytest.fixture(scope="session")
def shards(tmp_path_factory):
    """Two shards of 100 samples (episodes 0-9 and 10-19) and their merged statistics."""
    root = tmp_path_factory.mktemp("shards")
    paths, parts = [], []
    for s in range(2):
        cols = synthetic_columns(100, seed=s, first_episode=10 * s)
        path = root / f"shard-{s:05d}.zarr"
        write_shard(path, cols, {"buildings": [f"b{s}"]})
        paths.append(str(path))
        parts.append(normalization_stats(cols))
    return paths, merge_stats(parts)


@pytest.fixture(scope="session")
def waypoint_only_shard(tmp_path_factory):
    """A shard without control labels (a wayptnav-only dataset)."""
    path = tmp_path_factory.mktemp("wponly") / "shard-00000.zarr"
    cols = synthetic_columns(60, seed=7, controls=False)
    write_shard(path, cols, {})
    return str(path), normalization_stats(cols)
