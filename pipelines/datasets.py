"""Zarr shards of expert samples: feature schema, writer, chunk-aware reader, stats, digests."""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass

import numba
import numpy as np
import zarr
from zarr.codecs import ZstdCodec

from pipelines.errors import ReachnavError
from pipelines.zarr_meta import consolidate

FORMAT_VERSION = 2  # 2: dimension_names, per-array attributes, consolidated metadata
ROW_CHUNK = 1024  # samples per chunk of the non-image arrays
IMAGE_BLOCK = 64  # images read at once when scanning a whole shard
CACHE_BYTES = 64 * 2**20  # decoded row chunks kept per reader (random access revisits them)


class DatasetError(ReachnavError, ValueError):
    """A shard or its columns do not match the feature schema."""


@dataclass(frozen=True)
class Feature:
    """One per-sample array: dtype, per-sample shape (ints or symbols H, W, K) and units.

    `units` describes the feature in words (the shard's `units` attribute maps names to it). The
    array itself carries zarr v3 `dimension_names` ("sample" then `dims`) and CF-style attributes:
    `long_name`, `units` (one UDUNITS string, where one unit fits the whole array), and, along the
    last axis, `components` and their `component_units`.
    """

    dtype: str
    shape: tuple
    units: str
    dims: tuple = ()
    long_name: str = ""
    cf_units: str | None = None
    components: tuple = ()
    component_units: tuple = ()

    @property
    def dimension_names(self) -> list[str]:
        """zarr v3 dimension names of the whole array (samples first)."""
        return ["sample", *self.dims]

    def array_attrs(self) -> dict:
        """The attributes of the feature's array."""
        attrs = {"long_name": self.long_name, "description": self.units}
        if self.cf_units is not None:
            attrs["units"] = self.cf_units
        if self.components:
            attrs["components"] = list(self.components)
        if self.component_units:
            attrs["component_units"] = list(self.component_units)
        return attrs


# Dimension names are per feature: xarray needs one size per name across a shard, and the
# "step" feature owns that name.
FEATURES: dict[str, Feature] = {
    "image": Feature(
        "uint8",
        ("H", "W", 3),
        "RGB pixel 0-255",
        ("height", "width", "channel"),
        "camera image (RGB, 0-255)",
        components=("red", "green", "blue"),
    ),
    "speed": Feature(
        "float32",
        (2,),
        "(v m/s, w rad/s)",
        ("speed_component",),
        "robot speed (forward, angular)",
        components=("v", "w"),
        component_units=("m/s", "rad/s"),
    ),
    "goal": Feature(
        "float32",
        (2,),
        "(x m, y m) robot frame",
        ("goal_component",),
        "goal position in the robot frame",
        "m",
        ("x", "y"),
    ),
    "waypoint": Feature(
        "float32",
        (3,),
        "(x m, y m, theta rad) robot frame",
        ("waypoint_component",),
        "expert waypoint in the robot frame",
        components=("x", "y", "theta"),
        component_units=("m", "m", "rad"),
    ),
    "controls": Feature(
        "float32",
        ("K", 2),
        "applied (v m/s, w rad/s) per step of DT",
        ("control_step", "control_component"),
        "expert controls applied per step of DT",
        components=("v", "w"),
        component_units=("m/s", "rad/s"),
    ),
    "state": Feature(
        "float32",
        (4,),
        "(x m, y m, v m/s, phi rad) world frame",
        ("state_component",),
        "robot state in the world frame",
        components=("x", "y", "v", "phi"),
        component_units=("m", "m", "m/s", "rad"),
    ),
    "episode": Feature("int64", (), "episode id", (), "episode id"),
    "step": Feature(
        "int32",
        (),
        "simulation step index in the episode",
        (),
        "simulation step index in the episode",
    ),
}
LABELS = ("waypoint", "controls")  # optional: a shard needs at least one
REQUIRED = tuple(n for n in FEATURES if n not in LABELS)
STAT_FEATURES = ("speed", "goal", "waypoint", "controls", "state")


def _check_columns(columns: dict[str, np.ndarray]) -> int:
    """Validate names, dtypes, shapes and equal lengths; return the sample count."""
    unknown = sorted(set(columns) - set(FEATURES))
    if unknown:
        raise DatasetError(f"unknown features {unknown}; expected a subset of {list(FEATURES)}")
    missing = [n for n in REQUIRED if n not in columns]
    if missing:
        raise DatasetError(f"missing features {missing}")
    if not any(n in columns for n in LABELS):
        raise DatasetError(f"a shard needs at least one label feature of {list(LABELS)}")
    symbols: dict[str, int] = {}
    n = None
    for name, arr in columns.items():
        feat = FEATURES[name]
        arr = np.asarray(arr)
        if arr.dtype != np.dtype(feat.dtype):
            raise DatasetError(f"feature '{name}': dtype {arr.dtype}, expected {feat.dtype}")
        expected = ("N",) + feat.shape
        if arr.ndim != len(expected):
            raise DatasetError(f"feature '{name}': shape {arr.shape}, expected {expected}")
        for size, want in zip(arr.shape[1:], feat.shape):
            if isinstance(want, str):
                if symbols.setdefault(want, size) != size:
                    raise DatasetError(
                        f"feature '{name}': {want}={size} but {want}={symbols[want]} elsewhere"
                    )
            elif size != want:
                raise DatasetError(f"feature '{name}': shape {arr.shape}, expected {expected}")
        if n is not None and arr.shape[0] != n:
            raise DatasetError(f"feature '{name}': {arr.shape[0]} samples, other features have {n}")
        n = arr.shape[0]
    if n == 0:
        raise DatasetError("a shard needs at least one sample")
    return n


def _hash_array(h, name: str, arr: np.ndarray) -> None:
    """Feed one array's name, dtype, shape and bytes to a running hash."""
    h.update(f"{name}|{arr.dtype.str}|{arr.shape}|".encode())
    h.update(np.ascontiguousarray(arr).tobytes())


def columns_digest(columns: dict[str, np.ndarray]) -> str:
    """sha256 over the arrays in name order (the same value shard_digest gives after writing)."""
    h = hashlib.sha256()
    for name in sorted(columns):
        _hash_array(h, name, np.asarray(columns[name]))
    return h.hexdigest()


def write_shard(path, columns: dict[str, np.ndarray], attrs: dict | None = None) -> dict:
    """Write one shard (a zarr group) and return its summary: samples, episode range, digest."""
    n = _check_columns(columns)
    group = zarr.open_group(str(path), mode="w")
    compressor = ZstdCodec(level=3)
    for name, arr in columns.items():
        arr = np.ascontiguousarray(arr)
        rows = 1 if name == "image" else min(ROW_CHUNK, n)
        feat = FEATURES[name]
        group.create_array(
            name,
            data=arr,
            chunks=(rows,) + arr.shape[1:],
            compressors=compressor,
            dimension_names=feat.dimension_names,
            attributes=feat.array_attrs(),
        )
    episodes = np.asarray(columns["episode"])
    summary = {
        "path": str(path),
        "samples": int(n),
        "episodes": [int(episodes.min()), int(episodes.max())],
        "n_episodes": int(np.unique(episodes).size),
        "features": sorted(columns),
        "digest": columns_digest(columns),
    }
    meta = dict(attrs or {})
    meta.update(
        format_version=FORMAT_VERSION,
        units={k: FEATURES[k].units for k in columns},
        samples=summary["samples"],
        episodes=summary["episodes"],
        digest=summary["digest"],
    )
    group.attrs.update(meta)
    consolidate(path)
    return summary


class ShardReader:
    """Random access to one shard's samples; reads only the chunks it needs (LRU of row chunks)."""

    def __init__(self, path, cache_bytes: int = CACHE_BYTES):
        self.path = str(path)
        try:
            self._group = zarr.open_group(self.path, mode="r")
        except Exception as exc:  # zarr raises several types for a missing/invalid group
            raise DatasetError(f"{self.path}: not a readable zarr shard ({exc})") from exc
        self.attrs = dict(self._group.attrs)
        self._arrays = {name: self._group[name] for name in self._group.array_keys()}
        self.features = sorted(self._arrays)
        lengths = {a.shape[0] for a in self._arrays.values()}
        if len(lengths) != 1 or "episode" not in self._arrays:
            raise DatasetError(f"{self.path}: arrays of unequal length or no 'episode' array")
        self._n = lengths.pop()
        self._cache: OrderedDict[tuple[str, int], np.ndarray] = OrderedDict()
        self._cache_bytes = cache_bytes
        self._cached = 0

    def __len__(self) -> int:
        return self._n

    def shape(self, name: str) -> tuple:
        """Per-sample shape of one feature."""
        return tuple(self._arrays[name].shape[1:])

    def _chunk(self, name: str, c: int) -> np.ndarray:
        """One decoded row chunk, through the LRU cache."""
        key = (name, c)
        hit = self._cache.get(key)
        if hit is not None:
            self._cache.move_to_end(key)
            return hit
        rows = self._arrays[name].chunks[0]
        hit = self._arrays[name][c * rows : (c + 1) * rows]
        self._cache[key] = hit
        self._cached += hit.nbytes
        while self._cached > self._cache_bytes and len(self._cache) > 1:
            self._cached -= self._cache.popitem(last=False)[1].nbytes
        return hit

    def take(self, name: str, indices) -> np.ndarray:
        """Samples of one feature at the given indices (any order), stacked."""
        idx = self._check(indices)
        arr = self._arrays[name]
        rows = arr.chunks[0]
        if rows == 1:  # one chunk per sample: let zarr fetch them together
            order = np.argsort(idx, kind="stable")
            out = np.empty((idx.size,) + arr.shape[1:], arr.dtype)
            out[order] = arr.oindex[idx[order]] if idx.size > 1 else arr[int(idx[0])][None]
            return out
        return np.stack([self._chunk(name, int(i) // rows)[int(i) % rows] for i in idx])

    def _check(self, indices) -> np.ndarray:
        """Indices as an int64 array, bounds-checked (negative indices count from the end)."""
        idx = np.atleast_1d(np.asarray(indices, np.int64))
        if idx.size and (idx.min() < -self._n or idx.max() >= self._n):
            raise IndexError(f"{self.path}: index out of range for {self._n} samples")
        return idx % self._n

    def read(self, name: str, i: int) -> np.ndarray:
        """One sample of one feature."""
        return self.take(name, [i])[0]

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        return {name: self.read(name, int(i)) for name in self.features}

    def sample(self, i: int, names) -> dict[str, np.ndarray]:
        """Only the named features of sample i."""
        return {name: self.read(name, int(i)) for name in names}

    def batch(self, indices, names) -> dict[str, np.ndarray]:
        """The named features at several indices, each stacked along a first axis."""
        return {name: self.take(name, indices) for name in names}

    def column(self, name: str) -> np.ndarray:
        """A whole non-image feature column."""
        if name not in self._arrays:
            raise DatasetError(f"{self.path}: no '{name}' array (has {self.features})")
        return self._arrays[name][:]

    def blocks(self, name: str, size: int = IMAGE_BLOCK):
        """Iterate a feature in blocks of samples (for whole-shard scans of images)."""
        arr = self._arrays[name]
        for start in range(0, self._n, size):
            yield arr[start : start + size]


def open_shard(path) -> ShardReader:
    """Open a shard for reading."""
    return ShardReader(path)


def _moments(arr: np.ndarray) -> dict:
    """count, sum and sum of squares per component (float64)."""
    a = np.asarray(arr, np.float64)
    return {"count": int(a.shape[0]), "sum": a.sum(0).tolist(), "sumsq": (a * a).sum(0).tolist()}


def _image_moments(block: np.ndarray) -> dict:
    """Exact integer per-channel pixel count, sum and sum of squares."""
    px = np.ascontiguousarray(block, np.uint8).reshape(-1, 3)
    total, squares = _pixel_sums(px)
    return {"count": int(px.shape[0]), "sum": total.tolist(), "sumsq": squares.tolist()}


@numba.njit(cache=True)
def _pixel_sums(px):
    """Per-channel sums and sums of squares of (N, 3) uint8 pixels, as int64."""
    total = np.zeros(3, np.int64)
    squares = np.zeros(3, np.int64)
    for i in range(px.shape[0]):
        for c in range(3):
            v = np.int64(px[i, c])
            total[c] += v
            squares[c] += v * v
    return total, squares


def _add(a: dict, b: dict) -> dict:
    """Sum two moment dicts."""
    return {
        "count": a["count"] + b["count"],
        "sum": (np.asarray(a["sum"]) + np.asarray(b["sum"])).tolist(),
        "sumsq": (np.asarray(a["sumsq"]) + np.asarray(b["sumsq"])).tolist(),
    }


def _finish(m: dict, scale: float = 1.0) -> dict:
    """Add mean and std (population, floored at 1e-6) to a moment dict, in value/scale units."""
    s = np.asarray(m["sum"], np.float64) / scale
    ss = np.asarray(m["sumsq"], np.float64) / scale**2
    mean = s / m["count"]
    var = np.maximum(ss / m["count"] - mean * mean, 0.0)
    return {**m, "mean": mean.tolist(), "std": np.maximum(np.sqrt(var), 1e-6).tolist()}


def normalization_stats(columns: dict[str, np.ndarray]) -> dict:
    """Per-component mean/std of the non-image features; per-channel image mean/std of pixel/255."""
    stats = {k: _finish(_moments(v)) for k, v in columns.items() if k in STAT_FEATURES}
    if "image" in columns:
        stats["image"] = _finish(_image_moments(columns["image"]), 255.0)
    return stats


def merge_stats(parts: list[dict]) -> dict:
    """Combine per-shard statistics through their counts, sums and sums of squares."""
    if not parts:
        raise DatasetError("merge_stats needs at least one statistics dict")
    names = set(parts[0])
    for p in parts[1:]:
        if set(p) != names:
            raise DatasetError(
                f"cannot merge statistics of features {sorted(names)} and {sorted(p)}"
            )
    out = {}
    for name in names:
        total = parts[0][name]
        for p in parts[1:]:
            total = _add(total, p[name])
        out[name] = _finish(total, 255.0 if name == "image" else 1.0)
    return out


def shard_stats(path) -> dict:
    """normalization_stats of a shard on disk, scanning images block by block."""
    reader = open_shard(path)
    stats = {k: _finish(_moments(reader.column(k))) for k in reader.features if k in STAT_FEATURES}
    if "image" in reader.features:
        total = None
        for block in reader.blocks("image"):
            m = _image_moments(block)
            total = m if total is None else _add(total, m)
        stats["image"] = _finish(total, 255.0)
    return stats


def shard_digest(path) -> str:
    """sha256 over a shard's array bytes (name order), equal to write_shard's summary digest."""
    reader = open_shard(path)
    h = hashlib.sha256()
    for name in reader.features:
        arr = reader._arrays[name]
        h.update(f"{name}|{arr.dtype.str}|{tuple(arr.shape)}|".encode())
        for block in reader.blocks(name, IMAGE_BLOCK if name == "image" else ROW_CHUNK):
            h.update(np.ascontiguousarray(block).tobytes())
    return h.hexdigest()
