"""Procedural floor plans: layout invariants, door widths, clutter, connectivity, determinism."""

import numpy as np
import pytest
from scipy import ndimage

from pipelines.world.buildings import load_building, procedural_spec
from pipelines.world.occupancy import MapError, OccupancyMap
from pipelines.world.procedural import (
    DOOR_KEEPOUT_M,
    ProceduralSpec,
    generate_floor_plan,
    procedural_map,
)

RES = 0.05
T = 3  # default wall thickness in cells
CORNER = 6  # CORNER_MARGIN_M in cells: walls run at least this far on from a door's end
OFFICE_SEEDS = range(20)  # 12 x 10 m buildings with the default office mixture
SPECS = [ProceduralSpec(seed=s) for s in range(4)] + [
    ProceduralSpec(seed=7, corridor=False),
    ProceduralSpec(seed=8, width_m=8.0, height_m=14.0),
    ProceduralSpec(seed=9, clutter_density=0.3),
]


@pytest.fixture(scope="module")
def plans():
    return [(spec, *generate_floor_plan(spec)) for spec in SPECS]


@pytest.fixture(scope="module")
def office_plans():
    return [
        generate_floor_plan(ProceduralSpec(seed=s, width_m=12.0, height_m=10.0))
        for s in OFFICE_SEEDS
    ]


def door_openings(rooms: np.ndarray, span: int = 45) -> list[tuple[tuple[slice, slice], int]]:
    """(slices, axis) of every opening through a wall line: its cells and the axis it spans.

    Gaps of fewer than `span` cells between wall cells along one axis are closed; a closed gap is
    a door when the wall goes on for CORNER cells past both its ends (corridors and rooms between
    walls do not, and rooms are wider than `span`). Openings of any width up to `span` show up,
    so two doors run together would be measured as one wide opening.
    """
    walls = np.pad(rooms == -1, CORNER, constant_values=True)
    out = []
    for axis in (0, 1):
        size = [1, 1]
        size[axis] = span
        closed = ndimage.binary_closing(walls, np.ones(size), border_value=1)
        labels, _ = ndimage.label(closed & ~walls)
        for box in ndimage.find_objects(labels):
            a = box[axis]
            before, after = list(box), list(box)
            before[axis], after[axis] = (
                slice(a.start - CORNER, a.start),
                slice(a.stop, a.stop + CORNER),
            )
            if walls[tuple(before)].all() and walls[tuple(after)].all():
                unpadded = tuple(slice(b.start - CORNER, b.stop - CORNER) for b in box)
                out.append((unpadded, axis))
    return out


def door_widths_m(rooms: np.ndarray) -> list[float]:
    return [(box[axis].stop - box[axis].start) * RES for box, axis in door_openings(rooms)]


def corridor_width_m(rooms: np.ndarray) -> float:
    """Width of the corridor (room 0) of a plan wider than tall: its rows running wall to wall."""
    return int((rooms[T:-T, T:-T] == 0).all(axis=1).sum()) * RES


def in_range(width: float, lo_hi) -> bool:
    return lo_hi[0] - 1e-9 <= width <= lo_hi[1] + 1e-9


def runs(mask: np.ndarray) -> list[int]:
    """Lengths of the runs of True along each row of `mask` bounded by False on both sides."""
    out = []
    for row in mask:
        edges = np.flatnonzero(np.diff(np.concatenate([[0], row.astype(int), [0]])))
        for start, stop in zip(edges[::2], edges[1::2]):
            if start > 0 and stop < row.size:
                out.append(int(stop - start))
    return out


def test_same_seed_same_plan_other_seed_other_plan():
    a = generate_floor_plan(ProceduralSpec(seed=11))
    b = generate_floor_plan(ProceduralSpec(seed=11))
    c = generate_floor_plan(ProceduralSpec(seed=12))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_shape_and_outer_walls(plans):
    for spec, occ, rooms in plans:
        assert occ.shape == rooms.shape == (round(spec.height_m / RES), round(spec.width_m / RES))
        assert occ.dtype == bool and rooms.dtype.kind == "i"
        t = round(spec.wall_thickness_m / RES)
        border = np.ones(occ.shape, bool)
        border[t:-t, t:-t] = False
        assert occ[border].all() and (rooms[border] == -1).all()
        assert occ[t:-t, t:-t].mean() < 0.5


def test_labels_mark_walls_rooms_and_furniture(plans):
    for _, occ, rooms in plans:
        assert occ[rooms == -1].all()  # structural walls are occupied
        labels = np.unique(rooms[rooms >= 0])
        assert labels.tolist() == list(range(rooms.max() + 1)) and labels.size >= 3


def test_every_room_is_reachable_from_every_other(plans):
    for spec, occ, rooms in plans:
        free = OccupancyMap(occ, RES, robot_radius=0.18).free
        _, count = ndimage.label(free)
        assert count == 1, spec
        assert set(np.unique(rooms[free])) == set(range(rooms.max() + 1)), spec


def test_doors_fall_in_the_office_ranges(plans):
    for spec, _, rooms in plans:
        widths = door_widths_m(rooms)
        assert len(widths) >= rooms.max(), spec  # a tree of rooms needs one door fewer than rooms
        assert all(in_range(w, (0.6, 0.75)) or in_range(w, (0.8, 1.0)) for w in widths), (
            spec,
            sorted(widths),
        )


def test_furniture_keeps_clear_of_doors(plans):
    k = round(DOOR_KEEPOUT_M / RES)
    for spec, occ, rooms in plans:
        doorways = np.zeros(rooms.shape, bool)
        for box, _ in door_openings(rooms):
            doorways[box] = True
        assert doorways.any() and not (doorways & (rooms == -1)).any(), spec
        furniture = occ & (rooms >= 0)
        near_doors = ndimage.binary_dilation(doorways, np.ones((2 * k + 1, 2 * k + 1)))
        assert not (furniture & near_doors).any(), spec


def test_clutter_density_controls_furniture():
    def furniture(density):
        occ, rooms = generate_floor_plan(ProceduralSpec(seed=3, clutter_density=density))
        return (occ & (rooms >= 0)).sum() / (rooms >= 0).sum()

    assert furniture(0.0) == 0.0
    assert 0.0 < furniture(0.08) < furniture(0.3) < 0.4


def test_corridor_spans_the_long_side():
    occ, rooms = generate_floor_plan(ProceduralSpec(seed=5, corridor=True))
    t = 3
    spans = [np.ptp(np.flatnonzero((rooms == k).any(axis=0))) + 1 for k in range(rooms.max() + 1)]
    assert max(spans) == occ.shape[1] - 2 * t  # one room (the corridor) runs wall to wall along x


def test_procedural_map_wraps_the_plan():
    spec = ProceduralSpec(seed=2, width_m=9.0, height_m=7.0)
    omap, rooms = procedural_map(spec)
    assert omap.name == "procedural-2" and omap.extent == (0.0, 9.0, 0.0, 7.0)
    assert rooms.shape == omap.shape


@pytest.mark.parametrize(
    "fields",
    [
        {"door_width_m": (0.3, 0.5)},
        {"door_width_m": (1.0, 0.8)},
        {"width_m": 2.0},
        {"clutter_density": 1.5},
        {"min_room_m": 1.0},
    ],
)
def test_bad_specs_are_errors(fields):
    with pytest.raises(MapError, match="procedural spec"):
        ProceduralSpec(seed=1, **fields)


def test_default_spec_is_the_office_mixture():
    spec = ProceduralSpec()
    assert spec.door_width_m == (0.8, 1.0) and spec.narrow_door_m == (0.6, 0.75)
    assert spec.narrow_door_fraction == 0.25 and spec.corridor_width_m == (1.2, 2.5)


def test_door_widths_follow_the_office_mixture(office_plans):
    widths = np.array([w for _, rooms in office_plans for w in door_widths_m(rooms)])
    narrow = (widths >= 0.6 - 1e-9) & (widths <= 0.75 + 1e-9)
    normal = (widths >= 0.8 - 1e-9) & (widths <= 1.0 + 1e-9)
    assert widths.size >= 150 and (narrow | normal).all(), sorted(set(widths.round(2)))
    assert 0.15 <= narrow.mean() <= 0.35, narrow.mean()  # 0.25 configured
    # both ranges are spread over, not piled at one end
    assert widths[narrow].min() <= 0.65 and widths[narrow].max() >= 0.7
    assert widths[normal].min() <= 0.85 and widths[normal].max() >= 0.95


@pytest.mark.parametrize("share, lo, hi", [(0.0, 0.8, 1.0), (1.0, 0.6, 0.75)])
def test_narrow_door_fraction_zero_or_one_uses_one_range(share, lo, hi):
    for seed in range(3):
        _, rooms = generate_floor_plan(ProceduralSpec(seed=seed, narrow_door_fraction=share))
        widths = door_widths_m(rooms)
        assert widths and all(in_range(w, (lo, hi)) for w in widths), (seed, sorted(widths))


def test_door_widths_follow_their_configured_ranges():
    spec = ProceduralSpec(
        seed=4, door_width_m=(1.1, 1.1), narrow_door_m=(0.7, 0.7), narrow_door_fraction=0.5
    )
    widths = door_widths_m(generate_floor_plan(spec)[1])
    assert set(np.round(widths, 6)) == {0.7, 1.1}


def test_corridor_width_is_drawn_per_building_in_its_range(office_plans):
    widths = np.array([corridor_width_m(rooms) for _, rooms in office_plans])
    assert ((widths >= 1.2 - 1e-9) & (widths <= 2.5 + 1e-9)).all(), widths
    assert widths.max() - widths.min() >= 0.6 and np.unique(widths).size >= 8, widths


def test_a_single_corridor_width_is_a_fixed_width():
    spec = ProceduralSpec(seed=0, corridor_width_m=1.5)
    assert spec.corridor_width_m == (1.5, 1.5)
    for seed in range(3):
        rooms = generate_floor_plan(ProceduralSpec(seed=seed, corridor_width_m=1.5))[1]
        assert corridor_width_m(rooms) == pytest.approx(1.5)


def test_office_plans_stay_connected(office_plans):
    for occ, rooms in office_plans:
        free = OccupancyMap(occ, RES, robot_radius=0.18).free
        assert ndimage.label(free)[1] == 1
        assert set(np.unique(rooms[free])) == set(range(rooms.max() + 1))


def test_same_spec_same_plan_with_the_mixture():
    spec = ProceduralSpec(seed=6, width_m=10.0, height_m=8.0, narrow_door_fraction=0.5)
    a, b = generate_floor_plan(spec), generate_floor_plan(ProceduralSpec(**vars(spec)))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    other = generate_floor_plan(
        ProceduralSpec(seed=6, width_m=10.0, height_m=8.0, narrow_door_fraction=0.0)
    )
    assert not np.array_equal(a[1], other[1])


def test_config_entry_sets_the_fields():
    entry = {
        "procedural": {
            "seed": 3,
            "width_m": 12,
            "height_m": 10,
            "narrow_door_fraction": 0.3,
            "door_width_m": [0.85, 1.0],
            "narrow_door_m": [0.65, 0.7],
            "corridor_width_m": [1.4, 2.0],
        }
    }
    spec = procedural_spec(entry)
    assert spec == ProceduralSpec(
        seed=3,
        width_m=12.0,
        height_m=10.0,
        narrow_door_fraction=0.3,
        door_width_m=(0.85, 1.0),
        narrow_door_m=(0.65, 0.7),
        corridor_width_m=(1.4, 2.0),
    )
    assert isinstance(spec.door_width_m, tuple) and isinstance(spec.corridor_width_m, tuple)
    building = load_building(entry, ".")
    assert np.array_equal(building.map.occupied, generate_floor_plan(spec)[0])
    assert procedural_spec({"procedural": {"corridor_width_m": 2}}).corridor_width_m == (2.0, 2.0)


def test_an_unused_narrow_range_need_not_fit_the_robot():
    spec = ProceduralSpec(seed=1, narrow_door_fraction=0.0, narrow_door_m=(0.3, 0.4))
    assert all(in_range(w, (0.8, 1.0)) for w in door_widths_m(generate_floor_plan(spec)[1]))


@pytest.mark.parametrize(
    "fields, field",
    [
        ({"narrow_door_fraction": 1.5}, "narrow_door_fraction"),
        ({"narrow_door_fraction": -0.1}, "narrow_door_fraction"),
        ({"narrow_door_fraction": "many"}, "narrow_door_fraction"),
        ({"narrow_door_m": (0.3, 0.5)}, "narrow_door_m"),
        ({"narrow_door_m": (0.75, 0.6)}, "narrow_door_m"),
        ({"narrow_door_m": 0.7}, "narrow_door_m"),
        ({"robot_radius": 0.3}, "narrow_door_m"),  # 0.6 m doors no longer fit a 0.6 m robot
        ({"door_width_m": (0.8,)}, "door_width_m"),
        ({"corridor_width_m": (0.5, 2.0)}, "corridor_width_m"),
        ({"corridor_width_m": (2.0, 1.5)}, "corridor_width_m"),
        ({"corridor_width_m": "wide"}, "corridor_width_m"),
        ({"furniture_m": "12"}, "furniture_m"),
        ({"narrow_door_m": (0.6, 2.5)}, "widest door"),
    ],
)
def test_bad_mixture_values_name_the_field(fields, field):
    with pytest.raises(MapError, match=f"procedural spec.*{field}"):
        ProceduralSpec(seed=1, **fields)
    with pytest.raises(MapError, match=f"building entry.*: procedural spec.*{field}"):
        procedural_spec({"procedural": {"seed": 1, **fields}})
