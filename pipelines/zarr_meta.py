"""Consolidated zarr metadata, where xarray looks first, without zarr's v3-spec warning."""

from __future__ import annotations

import warnings

import zarr
from zarr.errors import ZarrUserWarning


def consolidate(path) -> None:
    """Consolidate a group's metadata into its zarr.json, where xarray looks for it first.

    zarr warns that consolidated metadata is not in the zarr v3 spec yet; readers that do not
    know it ignore it and read the arrays' own zarr.json files.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore",
            category=ZarrUserWarning,
            message="Consolidated metadata is currently not part",
        )
        zarr.consolidate_metadata(str(path))
