"""Buildings from 3D meshes (OBJ, PLY, GLB): occupancy from the geometry in a height band."""

from __future__ import annotations

from pathlib import Path

import numba
import numpy as np
import trimesh
from scipy import ndimage

from pipelines.dynamics import ROBOT_RADIUS
from pipelines.world.occupancy import MapError, OccupancyMap

PAD = 2  # cells of unknown space around the mesh's extent
SOLID_HOLE_M2 = 1.0  # enclosed pockets up to this area are the insides of solid objects
UP_AXES = ("z", "y")
Y_UP_SUFFIXES = (".glb", ".gltf")  # glTF defines +y as up; OBJ and PLY files are read z-up


def default_up_axis(path) -> str:
    """The up axis a mesh file has unless its entry says otherwise: y for glTF, else z."""
    return "y" if Path(path).suffix.lower() in Y_UP_SUFFIXES else "z"


def load_mesh_building(
    path,
    resolution: float = 0.05,
    band=(0.10, 1.10),
    up_axis: str | None = None,
    floor_z: float | None = None,
    robot_radius: float = ROBOT_RADIUS,
    name: str | None = None,
) -> tuple[OccupancyMap, trimesh.Scene]:
    """Occupancy of a mesh building and the scene moved to z-up with the floor at z = 0.

    `up_axis` defaults to the format's (default_up_axis); a default that makes the building
    taller than its footprint is wide reads as a side view and is an error naming up_axis.
    The floor is the mesh's lowest point unless `floor_z` (z-up frame) is given. Cells touched by
    surfaces between floor + band[0] and floor + band[1] are occupied; cells outside the footprint
    (everything the mesh covers seen from above, holes filled) are unknown.
    """
    path = Path(path)
    scene = _load_scene(path)
    given, up_axis = up_axis is not None, up_axis or default_up_axis(path)
    if up_axis not in UP_AXES:
        raise MapError(f"{path}: up_axis must be one of {UP_AXES}, got {up_axis!r}")
    if not band[0] < band[1]:
        raise MapError(f"{path}: height band {band} must be (low, high) with low < high")
    if up_axis == "y":
        scene.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    triangles = _triangles(scene, path)
    if not given:
        _check_not_a_side_view(triangles, path, up_axis)
    floor = float(triangles[..., 2].min()) if floor_z is None else float(floor_z)
    scene.apply_translation([0.0, 0.0, -floor])
    triangles[..., 2] -= floor
    occupied, unknown, origin = rasterise(triangles, resolution, band)
    if not occupied.any():
        raise MapError(
            f"{path}: no geometry between {band[0]} and {band[1]} m above the floor "
            f"(z = {floor:.3f}, up axis {up_axis})"
        )
    try:
        omap = OccupancyMap(
            occupied, resolution, origin, robot_radius, unknown, name=str(name or path.stem)
        )
    except MapError as err:
        raise MapError(f"{path}: {err}") from None
    return omap, scene


def _check_not_a_side_view(triangles: np.ndarray, path: Path, up_axis: str) -> None:
    """MapError when the height exceeds the footprint's shorter side: the up axis is wrong."""
    size = np.ptp(triangles.reshape(-1, 3), axis=0)
    if size[2] > min(size[0], size[1]):
        other = "z" if up_axis == "y" else "y"
        raise MapError(
            f"{path}: read {up_axis}-up (the default for {path.suffix} files) the mesh is "
            f"{size[2]:.2f} m tall on a {size[0]:.2f} x {size[1]:.2f} m footprint, a side view; "
            f"set up_axis: {other} in its building entry (or up_axis: {up_axis} to keep it)"
        )


def _load_scene(path: Path) -> trimesh.Scene:
    """The file as a trimesh Scene; MapError when missing or unreadable."""
    if not path.is_file():
        raise MapError(f"{path}: mesh file not found")
    try:
        return trimesh.load(path, force="scene")
    except Exception as err:  # noqa: BLE001 -- trimesh raises many types for bad files
        raise MapError(
            f"{path}: not a readable OBJ, PLY or GLB mesh ({type(err).__name__}: {err})"
        ) from None


def _triangles(scene: trimesh.Scene, path: Path) -> np.ndarray:
    """All faces of the scene in world coordinates (N x 3 x 3)."""
    meshes = [g for g in scene.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces)]
    if not meshes:
        raise MapError(f"{path}: the file holds no triangle faces")
    return np.concatenate([m.triangles for m in meshes]).astype(np.float64)


def rasterise(
    triangles: np.ndarray, resolution: float, band
) -> tuple[np.ndarray, np.ndarray, tuple]:
    """Occupied and unknown grids and the grid origin for z-up triangles with the floor at 0."""
    xy = triangles[..., :2].reshape(-1, 2) / resolution
    # snap to the global lattice of cells, so float noise in vertices cannot move the grid
    lo_cell = np.floor(xy.min(axis=0) + 1e-6).astype(int) - PAD
    nx, ny = np.ceil(xy.max(axis=0) - 1e-6).astype(int) + PAD - lo_cell
    lo_xy = lo_cell * resolution
    occupied = np.zeros((ny, nx), bool)
    cover = np.zeros((ny, nx), bool)
    _mark_triangles(
        triangles, float(band[0]), float(band[1]), lo_xy[0], lo_xy[1], resolution, occupied
    )
    _mark_triangles(triangles, -np.inf, np.inf, lo_xy[0], lo_xy[1], resolution, cover)
    occupied = _fill_solids(occupied, resolution)
    footprint = ndimage.binary_fill_holes(cover | occupied)
    return occupied, ~footprint, (float(lo_xy[0]), float(lo_xy[1]))


def _fill_solids(occupied: np.ndarray, resolution: float) -> np.ndarray:
    """Occupancy with small enclosed pockets (the inside of walls and furniture) filled."""
    holes = ndimage.binary_fill_holes(occupied) & ~occupied
    labels, count = ndimage.label(holes)
    if count == 0:
        return occupied
    areas = ndimage.sum(holes, labels, np.arange(1, count + 1)) * resolution**2
    small = np.concatenate([[False], areas <= SOLID_HOLE_M2])
    return occupied | small[labels]


@numba.njit(cache=True)
def _clip_slab(tri, lo, hi, out):
    """Clip a triangle to lo <= z <= hi (Sutherland-Hodgman); vertices into out, returns count."""
    buf = np.empty((8, 3))
    out[:3] = tri
    n = 3
    for side in range(2):
        m = 0
        for i in range(n):
            j = (i + 1) % n
            da = out[i, 2] - lo if side == 0 else hi - out[i, 2]
            db = out[j, 2] - lo if side == 0 else hi - out[j, 2]
            if da >= 0.0:
                for k in range(3):
                    buf[m, k] = out[i, k]
                m += 1
            if (da >= 0.0) != (db >= 0.0):
                f = da / (da - db)
                for k in range(3):
                    buf[m, k] = out[i, k] + (out[j, k] - out[i, k]) * f
                m += 1
        out[:m] = buf[:m]
        n = m
        if n == 0:
            break
    return n


@numba.njit(cache=True)
def _overlaps_box(poly, n, cx, cy, h):
    """True when the convex polygon's xy projection meets the square of half-side h at (cx, cy)."""
    for i in range(n):
        nx = -(poly[(i + 1) % n, 1] - poly[i, 1])
        ny = poly[(i + 1) % n, 0] - poly[i, 0]
        if nx * nx + ny * ny < 1e-24:
            continue
        pmin, pmax = np.inf, -np.inf
        for j in range(n):
            d = poly[j, 0] * nx + poly[j, 1] * ny
            pmin, pmax = min(pmin, d), max(pmax, d)
        c = cx * nx + cy * ny
        r = h * (abs(nx) + abs(ny)) * (1.0 + 1e-9)
        if pmin > c + r or pmax < c - r:
            return False
    return True


@numba.njit(cache=True)
def _mark_triangles(triangles, lo, hi, x0, y0, res, grid):
    """Mark the cells whose square meets the xy footprint of each triangle's part in [lo, hi]."""
    ny, nx = grid.shape
    poly = np.empty((8, 3))
    for t in range(triangles.shape[0]):
        n = _clip_slab(triangles[t], lo, hi, poly)
        if n == 0:
            continue
        ix0, ix1, iy0, iy1 = nx, -1, ny, -1
        for j in range(n):
            ix = int(np.floor((poly[j, 0] - x0) / res))
            iy = int(np.floor((poly[j, 1] - y0) / res))
            ix0, ix1, iy0, iy1 = min(ix0, ix), max(ix1, ix), min(iy0, iy), max(iy1, iy)
        for iy in range(max(iy0, 0), min(iy1, ny - 1) + 1):
            for ix in range(max(ix0, 0), min(ix1, nx - 1) + 1):
                if not grid[iy, ix]:
                    cx, cy = x0 + (ix + 0.5) * res, y0 + (iy + 0.5) * res
                    if _overlaps_box(poly, n, cx, cy, 0.5 * res):
                        grid[iy, ix] = True
