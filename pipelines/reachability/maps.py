"""Value maps on disk: a zarr v3 group that plain zarr, xarray and dask read by their conventions.

Layout of `values.zarr` (format 2)::

    values.zarr/            group; attrs: kind, building, variant, units, axes, axis_units, origin,
                            spacing, upper, shape, phi_periodic, cap, unreachable_value, solver,
                            format, format_version; consolidated metadata (xarray's default)
      value  (x, y, v, phi) float32, seconds; chunks: the whole x-y plane and every phi per v
      x (x), y (y), v (v), phi (phi)   float64 node coordinates, lo + i * h rounded to 9 decimals

The arrays carry zarr v3 `dimension_names`, so `xarray.open_zarr(path)` gives a Dataset with the
four coordinates as indexes: `ds.value.sel(v=0.0, phi=...)`. The cap (the solver's time limit) marks
the states whose target set, the goal for TTR and the obstacles for TTC, is not reached within it:
`value.attrs["unreachable_value"]`. It is not a CF `_FillValue`/`missing_value`, since xarray would
turn it into NaN and the planners need the number. Format 1 (a bare array with the group's
attributes) still reads.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import zarr

from pipelines.zarr_meta import consolidate

FORMAT = "reachnav.value-map"
FORMAT_VERSION = 2
VALUE = "value"
AXES = ("x", "y", "v", "phi")
AXIS_UNITS = ("m", "m", "m/s", "rad")
DECIMALS = 9  # coordinates are rounded to this many decimals, so nodes at 0 or 0.1 read exactly

_COORD_ATTRS = {
    "x": {"long_name": "x position in the world frame", "axis": "X"},
    "y": {"long_name": "y position in the world frame", "axis": "Y"},
    "v": {"long_name": "forward speed"},
    "phi": {
        "long_name": "heading in the world frame (counterclockwise from +x)",
        "periodic": True,
        "period": float(2 * np.pi),
    },
}
_VALUE_ATTRS = {
    "ttr": (
        "time to reach the goal",
        "the goal is not reached within this many seconds from the state (unreachable)",
    ),
    "ttc": (
        "time to collision under the worst-case disturbance",
        "no collision within this many seconds from the state (the obstacles are unreachable)",
    ),
}


def coordinates(grid) -> dict[str, np.ndarray]:
    """Node coordinates per axis, lo + i * h rounded to DECIMALS (no -0.0, no float noise)."""
    spacing = grid.spacing
    return {
        name: np.round(grid.lo[d] + spacing[d] * np.arange(grid.shape[d]), DECIMALS) + 0.0
        for d, name in enumerate(AXES)
    }


def write_value_map(path: Path, vf, kind: str, building: str, variant: str) -> None:
    """A self-describing zarr group: the value array, its coordinates, units, cap, solver stats."""
    shape = tuple(vf.values.shape)
    cap = float(vf.cap)
    group = zarr.open_group(
        str(path),
        mode="w",
        attributes={
            "kind": kind,
            "building": building,
            "variant": variant,
            "units": "s",
            "axes": list(AXES),
            "axis_units": list(AXIS_UNITS),
            "origin": [float(a) for a in vf.grid.lo],
            "spacing": [float(h) for h in vf.grid.spacing],
            "upper": [float(b) for b in vf.grid.hi],
            "shape": list(shape),
            "phi_periodic": True,
            "cap": cap,
            "unreachable_value": cap,
            "solver": plain_stats(vf.stats, timings=False),
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
        },
    )
    long_name, meaning = _VALUE_ATTRS.get(kind, ("time", "the target set is not reached"))
    value = group.create_array(
        VALUE,
        shape=shape,
        dtype="float32",
        chunks=shape[:2] + (1, shape[3]),
        dimension_names=list(AXES),
        attributes={
            "units": "s",
            "long_name": long_name,
            "unreachable_value": cap,
            "comment": f"values equal to unreachable_value (the solver's cap): {meaning}",
        },
    )
    value[...] = np.asarray(vf.values, np.float32)
    for (name, coord), units in zip(coordinates(vf.grid).items(), AXIS_UNITS):
        group.create_array(
            name,
            data=coord,
            dimension_names=[name],
            attributes={"units": units, **_COORD_ATTRS[name]},
        )
    consolidate(path)


def read_value_map(path: Path):
    """A ValueFunction back from its zarr group (or a format-1 bare array); stats from `solver`."""
    from pipelines.reachability import StateGrid, ValueFunction

    node = zarr.open(str(path), mode="r")
    arr = node if isinstance(node, zarr.Array) else node[VALUE]
    a = node.attrs
    lo = np.array(a["origin"], float)
    shape = tuple(int(n) for n in a["shape"])
    if "upper" in a:
        hi = np.array(a["upper"], float)
    else:  # format 1 kept no upper corner: rebuild it from the spacing
        hi = lo + np.array(a["spacing"]) * (np.array(shape) - 1)
        hi[3] = np.pi
    return ValueFunction(
        StateGrid(lo, hi, shape), np.asarray(arr[...]), float(a["cap"]), dict(a.get("solver", {}))
    )


TIMINGS = ("seconds", "nodes_per_second")  # differ between runs that agree: kept out of the map


def plain_stats(stats: dict, timings: bool = True) -> dict:
    """Solver statistics as JSON-safe numbers (without the wall-clock ones unless timings)."""
    return {
        k: (
            bool(v)
            if isinstance(v, (bool, np.bool_))
            else float(v)
            if isinstance(v, (np.floating, float))
            else int(v)
            if isinstance(v, (np.integer, int))
            else v
        )
        for k, v in stats.items()
        if timings or k not in TIMINGS
    }
