"""Procedural floor plans: layout invariants, door widths, clutter, connectivity, determinism."""

import numpy as np
import pytest
from scipy import ndimage

from pipelines.world.occupancy import MapError, OccupancyMap
from pipelines.world.procedural import ProceduralSpec, generate_floor_plan, procedural_map

RES = 0.05
SPECS = [ProceduralSpec(seed=s) for s in range(4)] + [
    ProceduralSpec(seed=7, corridor=False),
    ProceduralSpec(seed=8, width_m=8.0, height_m=14.0),
    ProceduralSpec(seed=9, clutter_density=0.3),
]


@pytest.fixture(scope="module")
def plans():
    return [(spec, *generate_floor_plan(spec)) for spec in SPECS]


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


def test_doors_are_between_06_and_12_m_wide(plans):
    for spec, _, rooms in plans:
        walls = rooms == -1
        # openings in the wall lines are the short gaps between wall cells; room spans are longer
        short = [n for axis_mask in (~walls, (~walls).T) for n in runs(axis_mask) if n * RES < 1.3]
        assert short, spec
        assert all(0.6 - 1e-9 <= n * RES <= 1.2 + 1e-9 for n in short), (spec, sorted(set(short)))


def test_furniture_keeps_clear_of_doors(plans):
    for spec, occ, rooms in plans:
        walls = rooms == -1
        closed = ndimage.binary_closing(walls, np.ones((1, 25)), border_value=1) | \
            ndimage.binary_closing(walls, np.ones((25, 1)), border_value=1)
        doorways = closed & ~walls
        furniture = occ & (rooms >= 0)
        near_doors = ndimage.binary_dilation(doorways, np.ones((13, 13)))
        assert doorways.any() and not (furniture & near_doors).any(), spec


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


@pytest.mark.parametrize("fields", [
    {"door_width_m": (0.3, 0.5)},
    {"door_width_m": (1.0, 0.8)},
    {"width_m": 2.0},
    {"clutter_density": 1.5},
    {"min_room_m": 1.0},
])
def test_bad_specs_are_errors(fields):
    with pytest.raises(MapError, match="procedural spec"):
        ProceduralSpec(seed=1, **fields)
