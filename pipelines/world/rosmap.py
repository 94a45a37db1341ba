"""ROS map_server maps (YAML + PGM/PNG image) as OccupancyMaps."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from pipelines.dynamics import ROBOT_RADIUS
from pipelines.world.occupancy import MapError, OccupancyMap

REQUIRED = ("image", "resolution", "origin")
DEFAULTS = {"negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196, "mode": "trinary"}
MODES = ("trinary", "scale", "raw")
IMAGE_FORMATS = ("PPM", "PNG")  # Pillow names PGM files PPM
PAD = 1  # cells of unknown space added around the image: beyond the map nothing was observed


def load_rosmap(
    yaml_path, robot_radius: float = ROBOT_RADIUS, name: str | None = None
) -> OccupancyMap:
    """Load a map_server map: occupied and unknown grids, flipped so that row iy grows with y.

    The grid gets a ring of `PAD` unknown cells around the image (origin shifted by -PAD cells),
    so free space never touches the grid's edge.
    """
    yaml_path = Path(yaml_path)
    meta = read_metadata(yaml_path)
    pixels = read_image(meta["image"])
    occupied, unknown = classify(pixels, meta)
    if not (~occupied & ~unknown).any():
        raise MapError(f"{yaml_path}: the image {meta['image'].name} has no free pixels")
    occupied = np.pad(np.flipud(occupied), PAD, constant_values=False)
    unknown = np.pad(np.flipud(unknown), PAD, constant_values=True)
    res = meta["resolution"]
    origin = (meta["origin"][0] - PAD * res, meta["origin"][1] - PAD * res)
    try:
        return OccupancyMap(
            occupied, res, origin, robot_radius, unknown, name=str(name or yaml_path.stem)
        )
    except MapError as err:
        raise MapError(f"{yaml_path}: {err}") from None


def read_metadata(yaml_path: Path) -> dict:
    """The map YAML with defaults filled in, checked, and the image path resolved beside it."""
    if not yaml_path.is_file():
        raise MapError(f"{yaml_path}: map YAML not found")
    try:
        meta = yaml.safe_load(yaml_path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise MapError(f"{yaml_path}: not a readable YAML file ({err})") from None
    if not isinstance(meta, dict):
        raise MapError(f"{yaml_path}: expected a YAML mapping with keys {', '.join(REQUIRED)}")
    missing = [k for k in REQUIRED if k not in meta]
    if missing:
        raise MapError(f"{yaml_path}: missing required key(s) {', '.join(missing)}")
    meta = {**DEFAULTS, **meta}
    try:
        _check(meta)
    except (TypeError, ValueError, OverflowError) as err:
        raise MapError(f"{yaml_path}: {err}") from None
    if not isinstance(meta["image"], str) or not meta["image"]:
        raise MapError(f"{yaml_path}: image must be a file name, got {meta['image']!r}")
    meta["image"] = (yaml_path.parent / meta["image"]).resolve()
    return meta


def _check(meta: dict) -> None:
    """Normalise and validate the fields; raise ValueError naming the bad one."""
    meta["resolution"] = float(meta["resolution"])
    if not 0 < meta["resolution"] < math.inf:
        raise ValueError(f"resolution must be a finite number > 0, got {meta['resolution']}")
    origin = meta["origin"]
    if not isinstance(origin, (list, tuple)) or len(origin) != 3:
        raise ValueError(f"origin must be [x, y, yaw], got {origin!r}")
    meta["origin"] = [float(v) for v in origin]
    if not all(math.isfinite(v) for v in meta["origin"]):
        raise ValueError(f"origin must be finite numbers [x, y, yaw], got {origin!r}")
    if meta["origin"][2] != 0.0:
        raise ValueError(f"origin yaw {meta['origin'][2]} is not supported (only 0)")
    if meta["mode"] not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {meta['mode']!r}")
    meta["negate"] = int(meta["negate"])
    meta["occupied_thresh"], meta["free_thresh"] = (
        float(meta["occupied_thresh"]),
        float(meta["free_thresh"]),
    )
    if not 0.0 <= meta["free_thresh"] <= meta["occupied_thresh"] <= 1.0:
        raise ValueError("need 0 <= free_thresh <= occupied_thresh <= 1")


def read_image(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Grey levels 0..255 (float, row 0 at the top) and alpha (or None) of a PGM or PNG image."""
    if not path.is_file():
        raise MapError(f"{path}: map image not found")
    try:
        with Image.open(path) as img:
            if img.format not in IMAGE_FORMATS:
                raise MapError(f"{path}: expected a PGM or PNG image, got {img.format}")
            return _grey_alpha(img)
    except (UnidentifiedImageError, OSError, SyntaxError) as err:
        raise MapError(f"{path}: expected a PGM or PNG image ({err})") from None


def _grey_alpha(img: Image.Image) -> tuple[np.ndarray, np.ndarray | None]:
    """Mean of the colour channels, scaled to 0..255, and the alpha channel if any."""
    if img.mode in ("I", "I;16", "I;16B", "F"):  # 16-bit PGM / PNG
        a = np.asarray(img, np.float64)
        top = 65535.0 if a.max() > 255 else 255.0
        return a * 255.0 / top, None
    alpha = None
    if img.mode in ("LA", "RGBA", "PA", "P"):
        img = img.convert("RGBA" if img.mode != "LA" else "LA")
        alpha = np.asarray(img)[..., -1].astype(np.float64)
        grey = np.asarray(img)[..., :-1].astype(np.float64).mean(axis=-1)
        return grey, alpha
    a = np.asarray(img.convert("RGB") if img.mode not in ("L", "RGB") else img, np.float64)
    return (a.mean(axis=-1) if a.ndim == 3 else a), None


def classify(
    pixels: tuple[np.ndarray, np.ndarray | None], meta: dict
) -> tuple[np.ndarray, np.ndarray]:
    """Occupied and unknown masks (image orientation) by map_server's rules for the map's mode."""
    grey, alpha = pixels
    if meta["negate"]:
        grey = 255.0 - grey
    if meta["mode"] == "raw":  # pixel values are occupancy percentages, above 100 unknown
        unknown = grey > 100.0
        occupied = ~unknown & (grey / 100.0 >= meta["free_thresh"])
        return occupied, unknown
    p = (255.0 - grey) / 255.0
    occupied = p > meta["occupied_thresh"]
    free = p < meta["free_thresh"]
    between = ~occupied & ~free
    if meta["mode"] == "trinary":
        return occupied, between
    # scale: in-between values are partial occupancy (not traversable) unless transparent
    transparent = np.zeros(p.shape, bool) if alpha is None else alpha == 0.0
    return occupied | (between & ~transparent), between & transparent
