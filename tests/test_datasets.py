"""Shard writer/reader: schema checks, chunking, random access, statistics, digests."""

import hashlib
import shutil

import numpy as np
import pytest
import zarr

from pipelines.datasets import (
    FEATURES,
    DatasetError,
    merge_stats,
    normalization_stats,
    open_shard,
    shard_digest,
    shard_stats,
    write_shard,
)


def columns(n=50, h=8, w=6, k=4, seed=0, first_episode=3):
    """Random columns of the schema (episodes of 5 steps)."""
    rng = np.random.default_rng(seed)
    return {
        "image": rng.integers(0, 256, (n, h, w, 3), dtype=np.uint8),
        "speed": rng.normal(size=(n, 2)).astype(np.float32),
        "goal": rng.normal(size=(n, 2)).astype(np.float32),
        "waypoint": rng.normal(size=(n, 3)).astype(np.float32),
        "controls": rng.normal(size=(n, k, 2)).astype(np.float32),
        "state": rng.normal(size=(n, 4)).astype(np.float32),
        "episode": (first_episode + np.arange(n) // 5).astype(np.int64),
        "step": (np.arange(n) % 5).astype(np.int32),
    }


def test_features_match_the_layout():
    assert FEATURES["image"].dtype == "uint8" and FEATURES["image"].shape == ("H", "W", 3)
    assert FEATURES["controls"].shape == ("K", 2) and FEATURES["episode"].dtype == "int64"
    assert FEATURES["step"].dtype == "int32" and FEATURES["state"].shape == (4,)
    for feat in FEATURES.values():  # one dimension name per axis, "sample" first
        assert (
            len(feat.dimension_names) == 1 + len(feat.shape) and feat.dimension_names[0] == "sample"
        )
        if feat.component_units:
            assert len(feat.component_units) == len(feat.components) == feat.shape[-1]
    dims = [d for f in FEATURES.values() for d in f.dims]
    assert len(dims) == len(set(dims)) and not set(dims) & set(FEATURES)  # xarray needs this


def test_arrays_carry_dimension_names_units_and_consolidated_metadata(tmp_path):
    write_shard(tmp_path / "s.zarr", columns(), {})
    g = zarr.open_group(str(tmp_path / "s.zarr"), mode="r", use_consolidated=True)
    assert sorted(g.array_keys()) == sorted(FEATURES)
    for name, arr in g.arrays():
        assert arr.metadata.dimension_names == tuple(FEATURES[name].dimension_names)
        assert dict(arr.attrs) == FEATURES[name].array_attrs()
    assert g["image"].metadata.dimension_names == ("sample", "height", "width", "channel")
    assert g["goal"].attrs["units"] == "m" and "units" not in g["episode"].attrs
    assert g["controls"].attrs["component_units"] == ["m/s", "rad/s"]
    assert g.attrs["format_version"] == 2


def test_roundtrip_random_access_and_chunks(tmp_path):
    cols = columns()
    summary = write_shard(tmp_path / "s.zarr", cols, {"buildings": ["area1"]})
    assert (
        summary["samples"] == 50 and summary["episodes"] == [3, 12] and summary["n_episodes"] == 10
    )
    reader = open_shard(tmp_path / "s.zarr")
    assert len(reader) == 50 and reader.attrs["buildings"] == ["area1"]
    assert reader.attrs["units"]["goal"] == FEATURES["goal"].units
    for i in (17, 0, 49, -1, 23):
        sample = reader[i]
        for name, arr in cols.items():
            np.testing.assert_array_equal(sample[name], arr[i])
            assert sample[name].dtype == arr.dtype
    g = zarr.open_group(str(tmp_path / "s.zarr"), mode="r")
    assert g["image"].chunks == (1, 8, 6, 3) and g["controls"].chunks == (50, 4, 2)
    assert g["image"].compressors  # compressed
    with pytest.raises(IndexError):
        reader[50]
    np.testing.assert_array_equal(reader.take("image", [9, 2, 9]), cols["image"][[9, 2, 9]])


def test_reader_reads_only_the_needed_image_chunk(tmp_path):
    cols = columns()
    write_shard(tmp_path / "s.zarr", cols, {})
    chunk_files = sorted((tmp_path / "s.zarr" / "image" / "c").iterdir(), key=lambda p: int(p.name))
    assert len(chunk_files) == 50  # one chunk per image
    shutil.rmtree(
        chunk_files[7]
    )  # a missing chunk reads as the fill value; the others are unaffected
    reader = open_shard(tmp_path / "s.zarr")
    np.testing.assert_array_equal(reader[6]["image"], cols["image"][6])
    assert not reader[7]["image"].any()


def test_validation_names_the_feature(tmp_path):
    bad = columns() | {"goal": np.zeros((50, 2), np.float64)}
    with pytest.raises(DatasetError, match="'goal'.*float32"):
        write_shard(tmp_path / "a.zarr", bad, {})
    bad = columns() | {"waypoint": np.zeros((50, 2), np.float32)}
    with pytest.raises(DatasetError, match="'waypoint'.*expected"):
        write_shard(tmp_path / "b.zarr", bad, {})
    bad = columns() | {"step": np.zeros(49, np.int32)}
    with pytest.raises(DatasetError, match="'step'.*49 samples"):
        write_shard(tmp_path / "c.zarr", bad, {})
    bad = {k: v for k, v in columns().items() if k not in ("waypoint", "controls")}
    with pytest.raises(DatasetError, match="label"):
        write_shard(tmp_path / "d.zarr", bad, {})
    with pytest.raises(DatasetError, match="unknown"):
        write_shard(tmp_path / "e.zarr", columns() | {"depth": np.zeros(50, np.float32)}, {})
    with pytest.raises(DatasetError, match="missing.*speed"):
        write_shard(tmp_path / "f.zarr", {k: v for k, v in columns().items() if k != "speed"}, {})


def test_digest_is_sha256_of_the_array_bytes(tmp_path):
    cols = columns(n=20)
    summary = write_shard(tmp_path / "s.zarr", cols, {})
    h = hashlib.sha256()
    for name in sorted(cols):
        a = cols[name]
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode() + a.tobytes())
    assert shard_digest(tmp_path / "s.zarr") == summary["digest"] == h.hexdigest()
    changed = dict(cols, image=cols["image"].copy())
    changed["image"][3, 0, 0, 0] ^= 1
    write_shard(tmp_path / "t.zarr", changed, {})
    assert shard_digest(tmp_path / "t.zarr") != summary["digest"]


def test_stats_match_numpy_and_merge_exactly(tmp_path):
    a, b = columns(n=30, seed=1), columns(n=45, seed=2)
    both = {k: np.concatenate([a[k], b[k]]) for k in a}
    whole = normalization_stats(both)
    merged = merge_stats([normalization_stats(a), normalization_stats(b)])
    assert set(whole) == {"image", "speed", "goal", "waypoint", "controls", "state"}
    np.testing.assert_allclose(
        whole["controls"]["mean"], both["controls"].astype(np.float64).mean(0), rtol=1e-12
    )
    np.testing.assert_allclose(
        whole["goal"]["std"], both["goal"].astype(np.float64).std(0), rtol=1e-9
    )
    px = both["image"].reshape(-1, 3) / 255.0
    np.testing.assert_allclose(whole["image"]["mean"], px.mean(0), rtol=1e-12)
    np.testing.assert_allclose(whole["image"]["std"], px.std(0), rtol=1e-9)
    assert merged["image"]["sum"] == whole["image"]["sum"]  # integer pixel sums: exact
    for name in whole:
        assert merged[name]["count"] == whole[name]["count"]
        np.testing.assert_allclose(
            merged[name]["mean"], whole[name]["mean"], rtol=1e-12, atol=1e-15
        )
        np.testing.assert_allclose(merged[name]["std"], whole[name]["std"], rtol=1e-9)
    write_shard(tmp_path / "s.zarr", a, {})
    on_disk = shard_stats(tmp_path / "s.zarr")
    ref = normalization_stats(a)
    for name in ref:
        np.testing.assert_allclose(on_disk[name]["mean"], ref[name]["mean"], rtol=1e-12)
    with pytest.raises(DatasetError):
        merge_stats([ref, {"goal": ref["goal"]}])
