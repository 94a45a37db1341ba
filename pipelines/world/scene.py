"""3D scenes for the camera: an occupancy map extruded to a coloured floor, walls and furniture."""

from __future__ import annotations

import numpy as np
import trimesh
from matplotlib.colors import hsv_to_rgb
from scipy import ndimage

from pipelines.world.occupancy import MapError, OccupancyMap

WALL_HEIGHT_M = 2.5
FURNITURE_HEIGHT_M = (0.5, 1.0)
FURNITURE_MAX_AREA_M2 = 2.0
FLOOR_TILE_M = 1.0
TILE_CONTRAST = (
    0.07  # floor tiles alternate +-7 % brightness: a texture cue for distance and motion
)

# HSV ranges (hue is always uniform): floors mid-dark and muted, walls light and pale, furniture
# saturated. Value ranges keep every wall brighter than every floor even after the camera's
# shading (0.69-0.97).
FLOOR_SV = ((0.25, 0.55), (0.30, 0.55))
WALL_SV = ((0.05, 0.25), (0.85, 0.97))
FURNITURE_SV = ((0.50, 0.85), (0.35, 0.80))


def grid_rectangles(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cover the cells with `keys >= 0` by rectangles of equal key:
    (R x 4 [iy0, iy1, ix0, ix1), R keys).

    Horizontal runs of equal key in each row are merged with identical runs in the rows above.
    """
    keys = np.asarray(keys)
    ny, nx = keys.shape
    padded = np.full((ny, nx + 2), -1, dtype=np.int64)
    padded[:, 1:-1] = keys
    change = padded[:, 1:] != padded[:, :-1]  # change[:, j]: cell j differs from cell j - 1
    rows, starts = np.nonzero(change[:, :-1] & (keys >= 0))
    _, ends = np.nonzero(change[:, 1:] & (keys >= 0))
    ends = ends + 1
    run_keys = keys[rows, starts].astype(np.int64)
    if rows.size == 0:
        return np.zeros((0, 4), np.int64), run_keys
    order = np.lexsort((rows, ends, starts, run_keys))
    rows, starts, ends, run_keys = rows[order], starts[order], ends[order], run_keys[order]
    new = np.ones(rows.size, bool)
    new[1:] = (
        (run_keys[1:] != run_keys[:-1])
        | (starts[1:] != starts[:-1])
        | (ends[1:] != ends[:-1])
        | (rows[1:] != rows[:-1] + 1)
    )
    first = np.flatnonzero(new)
    last = np.append(first[1:] - 1, rows.size - 1)
    rects = np.column_stack([rows[first], rows[last] + 1, starts[first], ends[first]])
    return rects.astype(np.int64), run_keys[first]


def _unit_box() -> tuple[np.ndarray, np.ndarray]:
    """Unit cube [0, 1]^3 vertices and outward faces, without the (never seen) bottom."""
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    faces = box.faces[box.face_normals[:, 2] > -0.5]
    return box.vertices + 0.5, faces


def boxes_mesh(lo: np.ndarray, hi: np.ndarray, colors: np.ndarray) -> trimesh.Trimesh:
    """A mesh of axis-aligned boxes (corners lo, hi: R x 3), face colours per box (R x 3 uint8)."""
    unit_v, unit_f = _unit_box()
    verts = lo[:, None, :] + unit_v[None] * (hi - lo)[:, None, :]
    faces = unit_f[None] + len(unit_v) * np.arange(len(lo))[:, None, None]
    face_colors = np.repeat(_rgba(colors), len(unit_f), axis=0)
    return trimesh.Trimesh(
        verts.reshape(-1, 3), faces.reshape(-1, 3), face_colors=face_colors, process=False
    )


def quads_mesh(lo: np.ndarray, hi: np.ndarray, colors: np.ndarray) -> trimesh.Trimesh:
    """Floor quads facing up at z = 0 from corners lo, hi (R x 2), one colour each (R x 3 uint8)."""
    x0, y0, x1, y1 = lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1]
    z = np.zeros_like(x0)
    verts = np.stack(
        [np.column_stack(c) for c in ((x0, y0, z), (x1, y0, z), (x1, y1, z), (x0, y1, z))], axis=1
    )
    faces = np.array([[0, 1, 2], [0, 2, 3]])[None] + 4 * np.arange(len(lo))[:, None, None]
    face_colors = np.repeat(_rgba(colors), 2, axis=0)
    return trimesh.Trimesh(
        verts.reshape(-1, 3), faces.reshape(-1, 3), face_colors=face_colors, process=False
    )


def _rgba(colors: np.ndarray) -> np.ndarray:
    return np.column_stack([colors, np.full(len(colors), 255)]).astype(np.uint8)


def random_colors(rng: np.random.Generator, n: int, sv: tuple) -> np.ndarray:
    """n uint8 RGB colours with uniform hue and saturation/value drawn from the given ranges."""
    (s0, s1), (v0, v1) = sv
    hsv = np.column_stack([rng.uniform(0, 1, n), rng.uniform(s0, s1, n), rng.uniform(v0, v1, n)])
    return np.round(hsv_to_rgb(hsv) * 255).astype(np.uint8).reshape(n, 3)


def region_labels(map: OccupancyMap, rooms: np.ndarray | None) -> np.ndarray:
    """Room label (>= 0) per cell: given room or free connected region; walls take the nearest."""
    if rooms is None:
        labels, _ = ndimage.label(~map.blocked)
        labels = labels - 1
    else:
        labels = np.asarray(rooms)
        if labels.shape != map.shape:
            raise MapError(
                f"{map.name}: rooms grid has shape {labels.shape}, expected the map's {map.shape}"
            )
        labels = labels.astype(np.int64)
    if not (labels >= 0).any():
        return np.zeros(map.shape, np.int64)
    idx = ndimage.distance_transform_edt(labels < 0, return_distances=False, return_indices=True)
    return labels[idx[0], idx[1]]


def furniture_components(
    map: OccupancyMap, max_area_m2: float, rooms: np.ndarray | None = None
) -> np.ndarray:
    """Component id (>= 0) of furniture cells, -1 elsewhere.

    With room labels, furniture is the blocked cells inside a room (label >= 0; walls are -1);
    without, it is the small blocked blobs (at most `max_area_m2`) clear of the map border.
    """
    candidates = map.blocked if rooms is None else map.blocked & (np.asarray(rooms) >= 0)
    comps, n = ndimage.label(candidates, structure=np.ones((3, 3)))
    if n == 0:
        return np.full(map.shape, -1, np.int64)
    keep = np.ones(n + 1, bool)
    if rooms is None:
        keep = np.bincount(comps.ravel(), minlength=n + 1) * map.resolution**2 <= max_area_m2
        keep[np.unique(np.concatenate([comps[0], comps[-1], comps[:, 0], comps[:, -1]]))] = False
    keep[0] = False
    ids = np.full(n + 1, -1, np.int64)
    ids[keep] = np.arange(keep.sum())
    return ids[comps]


def _tile_parity(map: OccupancyMap, tile_m: float) -> np.ndarray:
    """0/1 checkerboard of world-aligned floor tiles at the cell centres."""
    if tile_m <= 0:
        return np.zeros(map.shape, np.int64)
    xs, ys = map.cell_centers()
    return (
        np.floor(xs / tile_m).astype(np.int64)[None, :]
        + np.floor(ys / tile_m).astype(np.int64)[:, None]
    ) % 2


def _world_xy(map: OccupancyMap, rects: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World (x, y) lower and upper corners of cell rectangles."""
    origin = np.asarray(map.origin, float)
    lo = origin + map.resolution * rects[:, [2, 0]]
    hi = origin + map.resolution * rects[:, [3, 1]]
    return lo, hi


def floor_mesh(map, labels, colors, tile_m) -> trimesh.Trimesh:
    """Floor quads over the whole grid, coloured per room with alternating tile tones."""
    parity = _tile_parity(map, tile_m)
    rects, keys = grid_rectangles(labels * 2 + parity)
    tone = np.where(keys % 2 == 1, 1.0 - TILE_CONTRAST, 1.0 + TILE_CONTRAST)
    rgb = np.clip(colors[keys // 2] * tone[:, None], 0, 255).round().astype(np.uint8)
    lo, hi = _world_xy(map, rects)
    return quads_mesh(lo, hi, rgb)


def block_mesh(map, keys, colors, heights) -> trimesh.Trimesh | None:
    """Boxes over cells with keys >= 0, coloured and raised per key; None if there are none."""
    rects, rect_keys = grid_rectangles(keys)
    if len(rects) == 0:
        return None
    lo, hi = _world_xy(map, rects)
    lo3 = np.column_stack([lo, np.zeros(len(lo))])
    hi3 = np.column_stack([hi, heights[rect_keys]])
    return boxes_mesh(lo3, hi3, colors[rect_keys])


def extrude(
    map: OccupancyMap,
    rooms: np.ndarray | None = None,
    seed: int = 0,
    wall_height_m: float = WALL_HEIGHT_M,
    furniture_max_area_m2: float = FURNITURE_MAX_AREA_M2,
    tile_m: float = FLOOR_TILE_M,
) -> trimesh.Scene:
    """A camera scene from an occupancy map: geometries 'floor', 'walls' and (if any) 'furniture'.

    World x, y in metres from the map's origin and resolution, z up. Blocked cells (occupied or
    unknown) become walls, except furniture, which is lower: blocked cells with a room label >= 0
    when `rooms` is given (walls are -1), else small blobs away from the border.
    Colours per room (floor, walls) and per furniture piece are drawn from `seed`; they are listed
    in `scene.metadata['colors']` (uint8 RGB, floors before the tile tones), rooms in the order of
    `scene.metadata['room_labels']`.
    """
    rng = np.random.default_rng(seed)
    labels = region_labels(map, rooms)
    room_labels, labels = np.unique(labels, return_inverse=True)
    labels = labels.reshape(map.shape)
    n_rooms = int(labels.max()) + 1
    floor_colors = random_colors(rng, n_rooms, FLOOR_SV)
    wall_colors = random_colors(rng, n_rooms, WALL_SV)
    furniture = furniture_components(map, furniture_max_area_m2, rooms)
    n_furniture = int(furniture.max()) + 1
    furniture_colors = random_colors(rng, n_furniture, FURNITURE_SV)
    furniture_heights = rng.uniform(*FURNITURE_HEIGHT_M, n_furniture)

    scene = trimesh.Scene()
    scene.add_geometry(
        floor_mesh(map, labels, floor_colors, tile_m), geom_name="floor", node_name="floor"
    )
    walls = np.where(map.blocked & (furniture < 0), labels, -1)
    wall_mesh = block_mesh(map, walls, wall_colors, np.full(n_rooms, wall_height_m))
    if wall_mesh is not None:
        scene.add_geometry(wall_mesh, geom_name="walls", node_name="walls")
    furniture_mesh = block_mesh(map, furniture, furniture_colors, furniture_heights)
    if furniture_mesh is not None:
        scene.add_geometry(furniture_mesh, geom_name="furniture", node_name="furniture")
    scene.metadata["colors"] = {
        "floor": floor_colors,
        "wall": wall_colors,
        "furniture": furniture_colors,
    }
    scene.metadata["room_labels"] = room_labels
    scene.metadata["furniture_heights_m"] = furniture_heights
    scene.metadata["wall_height_m"] = wall_height_m
    return scene


def triangle_count(scene: trimesh.Scene) -> int:
    """Number of triangles over all geometries of a scene."""
    return int(sum(len(g.faces) for g in scene.geometry.values()))
