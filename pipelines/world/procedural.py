"""Seeded floor plans: BSP rooms off a corridor, joined by doors, with furniture clutter."""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Real

import numpy as np
from scipy import ndimage

from pipelines.dynamics import ROBOT_RADIUS
from pipelines.world.occupancy import MapError, OccupancyMap

CORNER_MARGIN_M = 0.3  # doors and new walls keep this far from wall junctions
DOOR_KEEPOUT_M = 0.5  # furniture keeps this far from any door opening
CLUTTER_TRIES = 4  # placement attempts per furniture block


@dataclass(frozen=True)
class ProceduralSpec:
    """Parameters of a generated floor plan (metres); the same spec always gives the same plan.

    Door widths follow an office mixture, drawn per door: a share `narrow_door_fraction` uniform in
    `narrow_door_m` (tight old doors, store rooms), the rest uniform in `door_width_m`. The corridor
    width is drawn once per building, uniformly in `corridor_width_m` (a single number: that width).
    Ranges may be given as lists (YAML); they are stored as (low, high) tuples of floats.
    """

    seed: int = 0
    width_m: float = 12.0
    height_m: float = 10.0
    resolution: float = 0.05
    wall_thickness_m: float = 0.15
    min_room_m: float = 2.5
    max_room_m: float = 5.0
    door_width_m: tuple[float, float] = (0.8, 1.0)
    narrow_door_m: tuple[float, float] = (0.6, 0.75)
    narrow_door_fraction: float = 0.25
    corridor: bool = True
    corridor_width_m: tuple[float, float] = (1.2, 2.5)
    clutter_density: float = 0.08  # fraction of each room's floor covered by furniture
    furniture_m: tuple[float, float] = (0.4, 1.2)  # side lengths of furniture blocks
    robot_radius: float = ROBOT_RADIUS

    def __post_init__(self):
        for name in ("door_width_m", "narrow_door_m", "corridor_width_m", "furniture_m"):
            object.__setattr__(self, name, self._pair(name, getattr(self, name)))
        fraction = self.narrow_door_fraction
        if isinstance(fraction, bool) or not isinstance(fraction, Real):
            raise MapError(
                f"procedural spec (seed {self.seed}): narrow_door_fraction must be a "
                f"number in [0, 1], got {fraction!r}"
            )
        object.__setattr__(self, "narrow_door_fraction", float(fraction))
        for problem in self._problems():
            raise MapError(f"procedural spec (seed {self.seed}): {problem}")

    def _pair(self, name: str, value) -> tuple[float, float]:
        """A (low, high) range from a pair or, for corridor_width_m, one number (a fixed width)."""
        if name == "corridor_width_m" and isinstance(value, Real) and not isinstance(value, bool):
            value = (value, value)
        try:
            if isinstance(value, str):
                raise TypeError(name)
            lo, hi = (float(v) for v in value)
        except (TypeError, ValueError):
            raise MapError(
                f"procedural spec (seed {self.seed}): {name} must be a pair of numbers "
                f"(low, high), got {value!r}"
            ) from None
        return lo, hi

    def door_ranges(self) -> dict[str, tuple[float, float]]:
        """Door width ranges (m) the mixture draws from, by field (a share of 0 or 1 drops one)."""
        share = self.narrow_door_fraction
        used = {"door_width_m": share < 1, "narrow_door_m": share > 0}
        return {name: getattr(self, name) for name, drawn in used.items() if drawn}

    def _problems(self):
        body = 2 * self.robot_radius + 2 * self.resolution
        if self.resolution <= 0 or self.wall_thickness_m < self.resolution:
            yield "need resolution > 0 and wall_thickness_m >= resolution"
        if not 0.0 <= self.narrow_door_fraction <= 1.0:
            yield f"narrow_door_fraction {self.narrow_door_fraction} must lie in [0, 1]"
        ranges = self.door_ranges()
        for name in ("door_width_m", "narrow_door_m"):
            lo, hi = getattr(self, name)
            if not lo <= hi or (name in ranges and lo < body):
                yield (
                    f"{name} {getattr(self, name)} must be ordered and at least the robot's width "
                    f"plus two cells ({body:.2f} m)"
                )
        lo, hi = min(r[0] for r in ranges.values()), max(r[1] for r in ranges.values())
        if self.min_room_m < hi + 2 * CORNER_MARGIN_M or self.max_room_m < self.min_room_m:
            yield f"need max_room_m >= min_room_m >= widest door ({hi} m) + {2 * CORNER_MARGIN_M} m"
        if min(self.width_m, self.height_m) < self.min_room_m + 2 * self.wall_thickness_m:
            yield (
                f"a {self.width_m} x {self.height_m} m building cannot hold "
                f"one {self.min_room_m} m room"
            )
        if (
            not 0.0 <= self.clutter_density < 1.0
            or not 0 < self.furniture_m[0] <= self.furniture_m[1]
        ):
            yield "need 0 <= clutter_density < 1 and 0 < furniture_m[0] <= furniture_m[1]"
        c_lo, c_hi = self.corridor_width_m
        if self.corridor and not lo <= c_lo <= c_hi:
            yield (
                f"corridor_width_m {self.corridor_width_m} must be ordered and at least the "
                f"narrowest door ({lo} m)"
            )


@dataclass(frozen=True)
class _Cells:
    """The spec in grid cells."""

    t: int  # wall thickness
    room: int  # minimum room side
    max_room: int
    door: tuple[int, int]
    narrow_door: tuple[int, int]
    narrow_fraction: float
    corner: int
    corridor: tuple[int, int]
    furniture: tuple[int, int]


def generate_floor_plan(spec: ProceduralSpec) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy bool[iy, ix] and room labels int[iy, ix] (-1 in walls) of the plan for `spec`.

    Labels cover room floors including furniture and doorways, so furniture is occupied with a
    label >= 0 and structural walls are exactly the cells labelled -1. The corridor is a room.
    """
    rng = np.random.default_rng(spec.seed)
    transpose = spec.height_m > spec.width_m  # generate with x as the long axis
    nx, ny = (round(spec.height_m / spec.resolution), round(spec.width_m / spec.resolution))
    if not transpose:
        nx, ny = ny, nx
    cells = _to_cells(spec)
    rooms, doors, furnished = _layout(rng, nx, ny, cells, spec.corridor)
    labels = _label_rooms((ny, nx), rooms, doors)
    walls = labels == -1
    labels = _label_doorways(labels)
    occupied = _add_clutter(rng, walls, labels, furnished, doors, cells, spec)
    if transpose:
        occupied, labels = occupied.T.copy(), labels.T.copy()
    _check_connected(occupied, labels, spec)
    return occupied, labels


def procedural_map(
    spec: ProceduralSpec, name: str | None = None
) -> tuple[OccupancyMap, np.ndarray]:
    """The plan for `spec` as an OccupancyMap with origin (0, 0), and its room labels."""
    occupied, labels = generate_floor_plan(spec)
    omap = OccupancyMap(
        occupied,
        spec.resolution,
        (0.0, 0.0),
        spec.robot_radius,
        name=name or f"procedural-{spec.seed}",
    )
    return omap, labels


def _to_cells(spec: ProceduralSpec) -> _Cells:
    def n(metres):
        return max(1, round(metres / spec.resolution))

    def pair(metres):
        return n(metres[0]), n(metres[1])

    return _Cells(
        n(spec.wall_thickness_m),
        n(spec.min_room_m),
        n(spec.max_room_m),
        pair(spec.door_width_m),
        pair(spec.narrow_door_m),
        spec.narrow_door_fraction,
        n(CORNER_MARGIN_M),
        pair(spec.corridor_width_m),
        pair(spec.furniture_m),
    )


# Rectangles are (x0, y0, x1, y1) half-open cell ranges; rooms and doors are the free rectangles.


def _layout(rng, nx: int, ny: int, c: _Cells, corridor: bool) -> tuple[list, list, list]:
    """Room rectangles (corridor first when there is one), door rectangles, rooms to furnish."""
    interior = (c.t, c.t, nx - c.t, ny - c.t)
    doors: list = []
    band = None
    if corridor:
        width = int(rng.integers(c.corridor[0], c.corridor[1] + 1))  # one draw per building
        band = _corridor_rows(rng, interior, c, width)
    if band is None:
        rooms = _split(rng, interior, c, doors)
        return rooms, doors, rooms
    r0, r1 = band
    x0, y0, x1, y1 = interior
    sides = [(x0, y0, x1, r0 - c.t), (x0, r1 + c.t, x1, y1)]
    leaves = []
    for side in sides:
        if side[3] - side[1] >= c.room:
            leaves += _split(rng, side, c, doors)
    hall = (x0, r0, x1, r1)
    for room in leaves:
        # Only rooms on the corridor get a door to it; the rooms behind them are reached through
        # the partition doors (a door from them would tunnel through the room in between and could
        # merge with its door into one wide opening).
        if room[3] == r0 - c.t or room[1] == r1 + c.t:
            doors.append(_corridor_door(rng, room, hall, c))
    return [hall] + leaves, doors, leaves


def _corridor_rows(rng, interior, c: _Cells, width: int):
    """Rows [r0, r1) of a corridor `width` cells wide along x leaving rooms on both sides (or one).

    None if there is no space for it.
    """
    _, y0, _, y1 = interior
    lo, hi = y0 + c.room + c.t, y1 - c.room - c.t - width
    if lo <= hi:
        r0 = int(rng.integers(lo, hi + 1))
    elif y1 - y0 >= width + c.t + c.room:
        r0 = y0  # against the outer wall, rooms on one side
    else:
        return None
    return r0, r0 + width


def _split(rng, rect, c: _Cells, doors: list) -> list:
    """Recursive BSP of `rect` into rooms; appends a door in every partition wall."""
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    if max(w, h) <= c.max_room and rng.random() < 0.5:
        return [rect]
    for axis in (0, 1) if w >= h else (1, 0):
        cut = _cut_position(rng, rect, axis, c, doors)
        if cut is None:
            continue
        if axis == 0:
            a, b = (x0, y0, cut, y1), (cut + c.t, y0, x1, y1)
            doors.append(_door_in_wall(rng, (cut, y0, cut + c.t, y1), 1, c))
        else:
            a, b = (x0, y0, x1, cut), (x0, cut + c.t, x1, y1)
            doors.append(_door_in_wall(rng, (x0, cut, x1, cut + c.t), 0, c))
        return _split(rng, a, c, doors) + _split(rng, b, c, doors)
    return [rect]


def _cut_position(rng, rect, axis: int, c: _Cells, doors: list):
    """A random wall start along `axis` leaving two rooms, touching no door; None if none fits."""
    lo_a, hi_a = rect[axis], rect[axis + 2]
    lo_b, hi_b = rect[1 - axis], rect[3 - axis]
    cand = np.arange(lo_a + c.room, hi_a - c.room - c.t + 1)
    ok = np.ones(cand.shape, bool)
    for d in doors:
        # The new wall, extended into the walls it meets, must stay clear of their doors.
        if d[3 - axis] > lo_b - c.t and d[1 - axis] < hi_b + c.t:
            ok &= (cand + c.t + c.corner <= d[axis]) | (cand - c.corner >= d[axis + 2])
    if not ok.any():
        return None
    return int(rng.choice(cand[ok]))


def _door_in_wall(rng, wall, along: int, c: _Cells) -> tuple:
    """A door rectangle through `wall` (a rectangle), placed along axis `along` away from corners.

    Its width is drawn from the office mixture: narrow with probability c.narrow_fraction.
    """
    lo, hi = c.narrow_door if rng.random() < c.narrow_fraction else c.door
    width = int(rng.integers(lo, hi + 1))
    lo, hi = wall[along] + c.corner, wall[along + 2] - c.corner - width
    start = int(rng.integers(lo, max(lo, hi) + 1))
    door = list(wall)
    door[along], door[along + 2] = start, start + width
    return tuple(door)


def _corridor_door(rng, room, hall, c: _Cells) -> tuple:
    """A door from `room` through the wall it shares with the corridor."""
    x0, y0, x1, y1 = room
    wall = (x0, y1, x1, hall[1]) if y1 < hall[1] else (x0, hall[3], x1, y0)
    return _door_in_wall(rng, wall, 0, c)


def _label_rooms(shape, rooms: list, doors: list) -> np.ndarray:
    """Labels: room index inside rooms, -2 in doorways, -1 elsewhere (walls)."""
    labels = np.full(shape, -1, np.int32)
    for i, (x0, y0, x1, y1) in enumerate(rooms):
        labels[y0:y1, x0:x1] = i
    for x0, y0, x1, y1 in doors:
        labels[y0:y1, x0:x1] = -2
    return labels


def _label_doorways(labels: np.ndarray) -> np.ndarray:
    """Give doorway cells the label of the nearest room cell; walls stay -1."""
    doorway = labels == -2
    _, (iy, ix) = ndimage.distance_transform_edt(labels < 0, return_indices=True)
    out = labels.copy()
    out[doorway] = labels[iy[doorway], ix[doorway]]
    return out


def _add_clutter(rng, walls, labels, rooms, doors, c: _Cells, spec: ProceduralSpec):
    """Walls plus furniture blocks, room by room, dropping blocks that would split a room."""
    keepout = np.zeros(walls.shape, bool)
    k = round(DOOR_KEEPOUT_M / spec.resolution)
    for x0, y0, x1, y1 in doors:
        keepout[max(0, y0 - k) : y1 + k, max(0, x0 - k) : x1 + k] = True
    mean_area = np.mean(c.furniture) ** 2
    occ = walls.copy()
    for room in rooms:
        area = (room[2] - room[0]) * (room[3] - room[1])
        count = rng.poisson(spec.clutter_density * area / mean_area)
        blocks = [_clear_block(rng, room, keepout, c) for _ in range(count)]
        _place(occ, [b for b in blocks if b is not None], room, labels, spec)
    return occ


def _clear_block(rng, room, keepout, c: _Cells):
    """A furniture block in `room` clear of the door keep-outs, or None after a few tries."""
    for _ in range(CLUTTER_TRIES):
        block = _furniture_block(rng, room, c)
        if block is not None and not keepout[block[1] : block[3], block[0] : block[2]].any():
            return block
    return None


def _furniture_block(rng, room, c: _Cells):
    """A random block inside `room`: flush against one of its walls or free-standing."""
    x0, y0, x1, y1 = room
    sx, sy = rng.integers(c.furniture[0], c.furniture[1] + 1, size=2)
    if sx >= x1 - x0 or sy >= y1 - y0:
        return None
    bx, by = int(rng.integers(x0, x1 - sx + 1)), int(rng.integers(y0, y1 - sy + 1))
    side = int(rng.integers(0, 6))  # 0-3: against a wall, 4-5: free-standing
    bx = (x0, x1 - sx, bx, bx, bx, bx)[side]
    by = (by, by, y0, y1 - sy, by, by)[side]
    return bx, by, bx + int(sx), by + int(sy)


def _place(occ, blocks, room, labels, spec: ProceduralSpec) -> None:
    """Add blocks to `occ` in place: all at once when the room stays joined, else one by one."""
    if _room_joined(_with(occ, blocks), room, labels, spec):
        occ[:] = _with(occ, blocks)
        return
    for block in blocks:
        trial = _with(occ, [block])
        if _room_joined(trial, room, labels, spec):
            occ[:] = trial


def _with(occ, blocks) -> np.ndarray:
    """A copy of `occ` with the blocks occupied."""
    out = occ.copy()
    for x0, y0, x1, y1 in blocks:
        out[y0:y1, x0:x1] = True
    return out


def _room_joined(occ, room, labels, spec: ProceduralSpec) -> bool:
    """True when the room's free cells (doorways included) form one component.

    Doorways stay clear of furniture, so this keeps every door of the room reachable from every
    other, and the rest of the plan is untouched. Only a window around the room is needed: any
    obstacle within the robot radius of a room cell lies inside it.
    """
    m = int(np.ceil(spec.robot_radius / spec.resolution)) + 2
    x0, y0, x1, y1 = room
    win = np.s_[max(0, y0 - m) : y1 + m, max(0, x0 - m) : x1 + m]
    face = (ndimage.distance_transform_edt(~occ[win]) - 0.5) * spec.resolution  # as OccupancyMap
    free = face > spec.robot_radius
    mine = free & (labels[win] == labels[y0, x0])
    return ndimage.label(mine)[1] == 1


def _check_connected(occupied: np.ndarray, labels: np.ndarray, spec: ProceduralSpec) -> None:
    """Raise if the final map's free space is split or misses a room (a generator bug)."""
    omap = OccupancyMap(occupied, spec.resolution, robot_radius=spec.robot_radius)
    _, count = ndimage.label(omap.free)
    missing = set(range(labels.max() + 1)) - set(np.unique(labels[omap.free]).tolist())
    if count != 1 or missing:
        raise MapError(
            f"procedural seed {spec.seed}: free space has {count} components, "
            f"rooms without free space {sorted(missing)}"
        )
