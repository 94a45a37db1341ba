"""Value maps and dataset shards open in xarray as it expects (dimension names, coordinates)."""

import warnings

import numpy as np
import pytest
import xarray as xr
import zarr

from pipelines.datasets import FEATURES, open_shard, write_shard
from pipelines.reachability import StateGrid, ValueFunction
from pipelines.reachability.maps import AXES, VALUE, coordinates, read_value_map, write_value_map

CAP = 100.0


def tiny_value_function():
    """6 x 4 x 9 x 8 nodes; v from -0.1 to 0.7 so that v = 0 is the second node (0.1 steps)."""
    grid = StateGrid((-0.3, 0.1, -0.1, -np.pi), (0.2, 0.4, 0.7, np.pi), (6, 4, 9, 8))
    rng = np.random.default_rng(0)
    values = rng.uniform(0, 20, grid.shape).astype(np.float32)
    values[0] = CAP  # a row of unreachable states
    stats = {"iterations": np.int64(7), "converged": np.True_, "residual": np.float32(0.25)}
    return ValueFunction(grid, values, CAP, stats)


def open_quietly(path) -> xr.Dataset:
    """xarray.open_zarr with defaults; any warning (e.g. no consolidated metadata) fails."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return xr.open_zarr(str(path))


def all_arrays(path):
    """(name, array) of every array under a zarr group."""
    group = zarr.open_group(str(path), mode="r")
    return list(group.arrays())


@pytest.fixture
def value_map(tmp_path):
    vf = tiny_value_function()
    path = tmp_path / "values.zarr"
    write_value_map(path, vf, "ttr", "area1", "dstb")
    return path, vf


def test_value_map_selects_by_coordinate_in_xarray(value_map):
    path, vf = value_map
    ds = open_quietly(path)
    assert ds[VALUE].dims == AXES and set(ds.coords) == set(AXES)
    assert ds[VALUE].attrs["units"] == "s" and ds[VALUE].attrs["unreachable_value"] == CAP
    assert ds["phi"].attrs["periodic"] is True and ds["phi"].attrs["units"] == "rad"
    assert [ds[a].attrs["units"] for a in AXES] == ["m", "m", "m/s", "rad"]
    assert ds.attrs["cap"] == CAP and ds.attrs["kind"] == "ttr"  # the group keeps its metadata
    # coordinates without float noise: the zero speed node is exactly 0.0 (lo + h is 1e-17 off)
    assert -0.1 + vf.grid.spacing[2] != 0.0
    assert ds["v"].values[1] == 0.0 and not np.signbit(ds["v"].values[1])
    np.testing.assert_array_equal(ds["v"].values, np.round(np.arange(-0.1, 0.75, 0.1), 9))
    np.testing.assert_array_equal(ds["x"].values, [-0.3, -0.2, -0.1, 0.0, 0.1, 0.2])
    for name, coord in coordinates(vf.grid).items():
        np.testing.assert_array_equal(ds[name].values, coord)
        np.testing.assert_allclose(coord, vf.grid.axes[AXES.index(name)], atol=1e-9)

    at_rest = ds[VALUE].sel(v=0.0, method=None)  # exact label lookup
    np.testing.assert_array_equal(at_rest.values, vf.values[:, :, 1, :])
    facing_down = ds[VALUE].sel(v=0.0, phi=-np.pi / 2, method="nearest")
    np.testing.assert_array_equal(facing_down.values, vf.values[:, :, 1, 2])
    one = ds[VALUE].sel(x=0.1, y=0.3, v=0.3, phi=float(ds["phi"].values[5]))
    assert float(one) == vf.values[4, 2, 4, 5]
    assert (ds[VALUE].sel(x=-0.3) == CAP).all()
    np.testing.assert_array_equal(ds[VALUE].values, vf.values)


def test_value_map_arrays_name_their_dimensions_and_keep_the_planner_chunks(value_map):
    path, vf = value_map
    arrays = dict(all_arrays(path))
    assert set(arrays) == {VALUE, *AXES}
    for name, arr in arrays.items():
        assert arr.metadata.dimension_names == (AXES if name == VALUE else (name,))
        assert "units" in arr.attrs
    nx, ny, _, nphi = vf.grid.shape
    assert arrays[VALUE].chunks == (nx, ny, 1, nphi) and arrays[VALUE].dtype == np.float32


def test_read_value_map_round_trips_exactly(value_map):
    path, vf = value_map
    back = read_value_map(path)
    assert back.grid == vf.grid  # lo, hi and shape exactly
    assert back.cap == vf.cap and back.values.dtype == np.float32
    np.testing.assert_array_equal(back.values, vf.values)
    assert back.stats == {"iterations": 7, "converged": True, "residual": 0.25}
    states = np.array([[0.0, 0.25, 0.0, 0.3], [-0.25, 0.12, 0.65, 3.0]])
    np.testing.assert_array_equal(back.interpolate(states), vf.interpolate(states))


def test_a_format_1_value_map_still_reads(tmp_path):
    """A bare array with the metadata in its attributes, as compute-values wrote it before."""
    vf = tiny_value_function()
    path = tmp_path / "values.zarr"
    arr = zarr.create_array(
        str(path),
        shape=vf.values.shape,
        dtype="float32",
        chunks=vf.values.shape[:2] + (1, vf.values.shape[3]),
    )
    arr[...] = vf.values
    arr.attrs.update(
        {
            "units": "s",
            "axes": list(AXES),
            "origin": list(vf.grid.lo),
            "spacing": [float(h) for h in vf.grid.spacing],
            "shape": list(vf.values.shape),
            "cap": CAP,
        }
    )
    back = read_value_map(path)
    np.testing.assert_array_equal(back.values, vf.values)
    np.testing.assert_allclose(back.grid.hi, vf.grid.hi, rtol=0, atol=1e-12)
    assert back.grid.shape == vf.grid.shape and back.cap == CAP
    write_value_map(path, vf, "ttc", "area1", "nodstb")  # rewriting replaces the old array
    assert isinstance(zarr.open(str(path), mode="r"), zarr.Group)
    assert read_value_map(path).grid == vf.grid


def shard_columns(n=12, h=5, w=4, k=3):
    rng = np.random.default_rng(1)
    return {
        "image": rng.integers(0, 256, (n, h, w, 3), dtype=np.uint8),
        "speed": rng.normal(size=(n, 2)).astype(np.float32),
        "goal": rng.normal(size=(n, 2)).astype(np.float32),
        "waypoint": rng.normal(size=(n, 3)).astype(np.float32),
        "controls": rng.normal(size=(n, k, 2)).astype(np.float32),
        "state": rng.normal(size=(n, 4)).astype(np.float32),
        "episode": (np.arange(n) // 4).astype(np.int64),
        "step": (np.arange(n) % 4).astype(np.int32),
    }


def test_shard_opens_in_xarray_with_named_dimensions_and_units(tmp_path):
    cols = shard_columns()
    path = tmp_path / "shard.zarr"
    write_shard(path, cols, {"buildings": ["area1"], "expert": "mpc"})
    ds = open_quietly(path)
    assert set(ds.data_vars) == set(cols) and not ds.coords  # "step" stays a feature
    assert ds["image"].dims == ("sample", "height", "width", "channel")
    assert ds["controls"].dims == ("sample", "control_step", "control_component")
    assert ds["goal"].dims == ("sample", "goal_component") and ds["step"].dims == ("sample",)
    assert ds.sizes["sample"] == 12 and ds.sizes["control_step"] == 3
    for name, arr in cols.items():
        np.testing.assert_array_equal(ds[name].values, arr)
        assert ds[name].dtype == arr.dtype
    np.testing.assert_array_equal(
        ds["waypoint"].isel(sample=[7, 2]).values, cols["waypoint"][[7, 2]]
    )
    assert ds["goal"].attrs["units"] == "m"
    assert ds["speed"].attrs["component_units"] == ["m/s", "rad/s"]
    assert ds["state"].attrs["components"] == ["x", "y", "v", "phi"]
    assert (
        ds.attrs["buildings"] == ["area1"] and ds.attrs["units"]["goal"] == FEATURES["goal"].units
    )
    for name, arr in all_arrays(path):
        assert arr.metadata.dimension_names == tuple(FEATURES[name].dimension_names)
        assert len(arr.metadata.dimension_names) == arr.ndim
    reader = open_shard(path)  # the training reader sees the same features and values
    assert reader.features == sorted(cols) and reader.shape("controls") == (3, 2)
    np.testing.assert_array_equal(reader.column("episode"), cols["episode"])
    batch = reader.batch([5, 0], ["image", "goal"])
    np.testing.assert_array_equal(batch["image"], cols["image"][[5, 0]])
