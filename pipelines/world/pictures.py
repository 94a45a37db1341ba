"""Pictures of buildings: the occupancy map, camera views from a few poses, both in one overview."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from pipelines.world.occupancy import OccupancyMap

FREE_RGB = (255, 255, 255)
OBSTACLE_RGB = (0, 0, 0)
DILATION_RGB = (
    170,
    170,
    170,
)  # cells the robot centre may not reach although they are not obstacles
UNKNOWN_RGB = (120, 150, 200)
STRIP_GAP_PX = 4
MIN_CLEARANCE_M = 0.3
LOOK_AHEAD_M = 3.0
N_HEADINGS = 16


def occupancy_picture(map: OccupancyMap) -> np.ndarray:
    """uint8 RGB (ny, nx, 3), y up: free white, obstacles black, dilation grey, unknown blue."""
    image = np.empty(map.shape + (3,), np.uint8)
    image[:] = DILATION_RGB
    image[map.free] = FREE_RGB
    image[map.occupied] = OBSTACLE_RGB
    if map.unknown is not None:
        image[map.unknown & ~map.occupied] = UNKNOWN_RGB
    return image[::-1].copy()


def camera_strip(renderer, poses: np.ndarray, gap_px: int = STRIP_GAP_PX) -> np.ndarray:
    """The renderer's views from poses (N x 3: x, y, phi) side by side, separated by white gaps."""
    poses = np.atleast_2d(np.asarray(poses, float))
    views = [renderer.render(*pose) for pose in poses]
    views = [v[0] if isinstance(v, tuple) else v for v in views]
    h = views[0].shape[0]
    gap = np.full((h, gap_px, 3), 255, np.uint8)
    parts = [p for view in views for p in (view, gap)][:-1]
    return np.concatenate(parts, axis=1)


def save_png(path, image: np.ndarray) -> Path:
    """Write a uint8 image (H x W or H x W x 3) as PNG, creating the folder; returns the path."""
    path = Path(path)
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim not in (2, 3):
        raise ValueError(
            f"{path}: expected a uint8 H x W (x 3) image, got {image.dtype} {image.shape}"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(path, format="PNG")
    return path


def default_poses(map: OccupancyMap, n: int = 4, seed: int = 0) -> np.ndarray:
    """n poses (x, y, phi) at free cells with clearance, each facing its most open direction."""
    clearance = map.signed_distance
    threshold = min(MIN_CLEARANCE_M, 0.5 * float(clearance.max()))
    iy, ix = np.nonzero(clearance >= threshold)
    rng = np.random.default_rng(seed)
    pick = rng.choice(iy.size, size=min(n, iy.size), replace=False)
    xs, ys = map.cell_centers()
    xy = np.column_stack([xs[ix[pick]], ys[iy[pick]]])
    headings = rng.uniform(-np.pi, np.pi) + np.arange(N_HEADINGS) * 2 * np.pi / N_HEADINGS
    phi = headings[np.argmax(_open_distance(map, xy, headings), axis=1)]
    return np.column_stack([xy, (phi + np.pi) % (2 * np.pi) - np.pi])


def _open_distance(map: OccupancyMap, xy: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """Free distance (m, up to LOOK_AHEAD_M) along each heading from each point: (N, headings)."""
    steps = np.arange(1, int(LOOK_AHEAD_M / map.resolution) + 1) * map.resolution
    direction = np.stack([np.cos(headings), np.sin(headings)], axis=-1)
    points = xy[:, None, None, :] + steps[None, None, :, None] * direction[None, :, None, :]
    free = map.is_free(points)
    blocked_at = np.where(free.all(axis=-1), steps.size, np.argmin(free, axis=-1))
    return blocked_at * map.resolution


LEGEND = {
    "free": FREE_RGB,
    "obstacle": OBSTACLE_RGB,
    "too close for the robot's centre": DILATION_RGB,
    "unknown": UNKNOWN_RGB,
}


def _legend_patches(map: OccupancyMap) -> list:
    """A legend entry per colour of occupancy_picture (unknown only where the map has it)."""
    from matplotlib.patches import Patch

    shown = [k for k in LEGEND if k != "unknown" or (map.unknown is not None and map.unknown.any())]
    return [Patch(facecolor=np.array(LEGEND[k]) / 255, edgecolor="0.5", label=k) for k in shown]


def building_overview(building_map: OccupancyMap, renderer, poses: np.ndarray, out_png) -> Path:
    """One PNG: the occupancy map with the poses as arrows, above the camera views from them."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    poses = np.atleast_2d(np.asarray(poses, float))
    strip = camera_strip(renderer, poses)
    x0, x1, y0, y1 = building_map.extent
    fig = Figure(figsize=(max(6.0, 2.0 * len(poses)), 9.0), dpi=100)
    FigureCanvasAgg(fig)
    top, bottom = fig.subplots(2, 1, gridspec_kw={"height_ratios": [3, 1]})
    top.imshow(occupancy_picture(building_map), extent=(x0, x1, y0, y1), interpolation="nearest")
    arrow = 0.05 * max(x1 - x0, y1 - y0)
    for k, (x, y, phi) in enumerate(poses):
        top.annotate(
            "",
            (x + arrow * np.cos(phi), y + arrow * np.sin(phi)),
            (x, y),
            arrowprops={"arrowstyle": "->", "color": "tab:red", "lw": 2},
        )
        top.text(x, y, str(k), color="tab:red", fontsize=10, ha="right", va="top")
    top.set(title=building_map.name, xlabel="x (m)", ylabel="y (m)")
    top.legend(
        handles=_legend_patches(building_map),
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=8,
        frameon=False,
    )
    bottom.imshow(strip)
    bottom.set_axis_off()
    bottom.set_title("camera views " + "  ".join(str(k) for k in range(len(poses))))
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, format="png")
    return out_png
