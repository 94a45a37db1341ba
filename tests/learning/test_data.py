"""Shard dataset: lazy zarr access across DataLoader workers, episode and building splits."""

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from pipelines.datasets import DatasetError, open_shard
from pipelines.learning.data import (
    ShardDataset,
    shard_episodes,
    split_by_building,
    split_by_episode,
)


def test_split_by_episode_is_disjoint_seeded_and_complete():
    eps = np.repeat(np.arange(20), 7)
    s = split_by_episode(eps, 0.2, seed=5)
    assert len(s["val_episodes"]) == 4 and len(s["train_episodes"]) == 16
    assert set(s["val_episodes"]).isdisjoint(s["train_episodes"])
    assert set(s["val_episodes"]) | set(s["train_episodes"]) == set(range(20))
    assert s == split_by_episode(eps, 0.2, seed=5) and s != split_by_episode(eps, 0.2, seed=6)
    with pytest.raises(DatasetError):
        split_by_episode([3, 3, 3], 0.2, seed=0)


def test_split_by_building():
    s = split_by_building({"a.zarr": ["b1"], "b.zarr": ["b2"], "c.zarr": ["b1"]}, ["b2"])
    assert s["train_shards"] == ["a.zarr", "c.zarr"] and s["val_shards"] == ["b.zarr"]
    with pytest.raises(DatasetError, match="mixes"):
        split_by_building({"a.zarr": ["b1", "b2"], "b.zarr": ["b3"]}, ["b2"])


def test_dataset_filters_episodes_and_returns_the_stored_samples(shards):
    paths, _ = shards
    assert set(shard_episodes(paths)) == set(range(20))
    ds = ShardDataset(paths, "wayptnav", episodes=[1, 12])
    assert len(ds) == 20
    ref = [open_shard(p) for p in paths]
    first = ds[0]
    np.testing.assert_array_equal(first["image"].numpy(), ref[0][10]["image"])
    last = ds[19]
    np.testing.assert_array_equal(last["target"].numpy(), ref[1][29]["waypoint"])
    np.testing.assert_array_equal(ds.targets()[19], ref[1][29]["waypoint"])
    assert ShardDataset(paths, "e2e")[5]["target"].shape == (5, 2)


def test_dataloader_workers_after_fork_match_single_process(shards):
    paths, _ = shards
    ds = ShardDataset(paths, "e2e")
    ds[0]  # opens zarr in the parent: the workers must reopen theirs
    order = list(range(0, 200, 7))
    single = [b for b in DataLoader(ds, batch_size=8, sampler=order, num_workers=0)]
    multi = [b for b in DataLoader(ds, batch_size=8, sampler=order, num_workers=2)]
    for a, b in zip(single, multi, strict=True):
        for k in a:
            assert torch.equal(a[k], b[k])
    assert single[0]["image"].dtype == torch.uint8 and single[0]["image"].shape == (8, 32, 32, 3)


def test_wrong_kind_of_dataset_is_named(waypoint_only_shard):
    path, _ = waypoint_only_shard
    with pytest.raises(DatasetError, match="no 'controls'.*e2e"):
        ShardDataset([path], "e2e")
