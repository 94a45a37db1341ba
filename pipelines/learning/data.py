"""A torch Dataset over zarr shards (random access via the chunks) and episode/building splits."""

from __future__ import annotations

import os

import numpy as np
import torch
from torch.utils.data import Dataset

from pipelines.datasets import DatasetError, open_shard

INPUTS = ("image", "goal", "speed")
TARGET = {"wayptnav": "waypoint", "e2e": "controls"}


def split_by_episode(episodes, val_fraction: float, seed: int) -> dict:
    """Assign whole episodes to train / validation at random; returns sorted id lists to record."""
    ids = np.unique(np.asarray(episodes, np.int64))
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction {val_fraction}: expected 0 < val_fraction < 1")
    if ids.size < 2:
        raise DatasetError(f"{ids.size} episode(s): a train/validation split needs at least 2")
    n_val = min(max(1, round(val_fraction * ids.size)), ids.size - 1)
    perm = np.random.default_rng(seed).permutation(ids)
    return {
        "by": "episode",
        "seed": int(seed),
        "val_fraction": float(val_fraction),
        "train_episodes": sorted(int(e) for e in perm[n_val:]),
        "val_episodes": sorted(int(e) for e in perm[:n_val]),
    }


def split_by_building(shard_buildings: dict[str, list[str]], val_buildings) -> dict:
    """Assign shards to train / validation by their buildings (a shard may not mix the two)."""
    val = set(val_buildings)
    train_shards, val_shards = [], []
    for path, names in shard_buildings.items():
        inside = set(names) & val
        if inside and inside != set(names):
            raise DatasetError(
                f"shard {path} mixes validation buildings {sorted(inside)} with others {names}"
            )
        (val_shards if inside else train_shards).append(str(path))
    if not train_shards or not val_shards:
        raise DatasetError(f"split by buildings {sorted(val)} leaves an empty side")
    return {
        "by": "building",
        "val_buildings": sorted(val),
        "train_shards": train_shards,
        "val_shards": val_shards,
    }


def shard_episodes(paths) -> np.ndarray:
    """All episode ids of some shards (reads only the episode columns)."""
    return np.concatenate([open_shard(p).column("episode") for p in paths])


class ShardDataset(Dataset):
    """Samples of some shards (optionally only some episodes) as dicts: image, goal, speed, target.

    Zarr handles are opened lazily per process, so the dataset works after a DataLoader fork.
    `__getitems__` reads a whole batch per shard at once (zarr fetches the chunks together);
    `load()` reads every sample into memory once, when the dataset fits.
    """

    def __init__(self, paths, head: str, episodes=None):
        if head not in TARGET:
            raise ValueError(f"head '{head}': expected one of {list(TARGET)}")
        self.paths = [str(p) for p in paths]
        self.head, self.target = head, TARGET[head]
        if not self.paths:
            raise DatasetError("no shards given")
        index, shapes = [], set()
        for s, path in enumerate(self.paths):
            reader = open_shard(path)
            if self.target not in reader.features:
                raise DatasetError(
                    f"shard {path} has no '{self.target}' array (has {reader.features}); "
                    f"head '{head}' needs it"
                )
            shapes.add((reader.shape("image"), reader.shape(self.target)))
            local = np.arange(len(reader))
            if episodes is not None:
                local = local[
                    np.isin(reader.column("episode"), np.asarray(list(episodes), np.int64))
                ]
            index.append(np.stack([np.full(local.size, s), local], 1))
        if len(shapes) > 1:
            raise DatasetError(
                f"shards disagree on (image, {self.target}) shapes: {sorted(shapes)}"
            )
        self.image_shape, self.target_shape = shapes.pop()
        self.index = np.concatenate(index).astype(np.int64)
        self._readers: dict = {}
        self._pid = None
        self._memory: dict | None = None

    @property
    def in_memory(self) -> bool:
        """Whether `load` has read every sample into memory."""
        return self._memory is not None

    def nbytes(self) -> int:
        """Bytes of the images this dataset holds (what `load` would keep in memory)."""
        return len(self) * int(np.prod(self.image_shape))

    def load(self) -> ShardDataset:
        """Read every sample into memory (rows in dataset order); returns self."""
        parts = []
        for s in range(len(self.paths)):
            local = self.index[self.index[:, 0] == s, 1]
            if local.size:
                parts.append(self._reader(s).batch(local, INPUTS + (self.target,)))
        self._memory = {k: np.concatenate([p[k] for p in parts]) for k in INPUTS + (self.target,)}
        return self

    def __len__(self) -> int:
        return len(self.index)

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_readers"], state["_pid"] = {}, None  # zarr handles never cross processes
        return state

    def _reader(self, s: int):
        """The shard reader of this process (reopened after a fork)."""
        if self._pid != os.getpid():
            self._readers, self._pid = {}, os.getpid()
        if s not in self._readers:
            self._readers[s] = open_shard(self.paths[s])
        return self._readers[s]

    def __getitem__(self, i: int) -> dict:
        return self.__getitems__([i])[0]

    def __getitems__(self, indices) -> list[dict]:
        if self._memory is not None:
            mem, idx = self._memory, np.asarray(indices, np.int64)
            return [
                {
                    **{k: torch.from_numpy(mem[k][i]) for k in INPUTS},
                    "target": torch.from_numpy(mem[self.target][i]),
                }
                for i in idx
            ]
        rows = self.index[np.asarray(indices, np.int64)]
        out: list = [None] * len(rows)
        for s in np.unique(rows[:, 0]):
            where = np.flatnonzero(rows[:, 0] == s)
            batch = self._reader(int(s)).batch(rows[where, 1], INPUTS + (self.target,))
            for j, w in enumerate(where):
                sample = {k: torch.from_numpy(batch[k][j]) for k in INPUTS}
                sample["target"] = torch.from_numpy(batch[self.target][j])
                out[w] = sample
        return out

    def targets(self) -> np.ndarray:
        """All target labels (N, ...) in dataset order, without reading images."""
        parts = []
        for s in range(len(self.paths)):
            local = self.index[self.index[:, 0] == s, 1]
            if local.size:
                parts.append(self._reader(s).column(self.target)[local])
        return np.concatenate(parts)
