"""OccupancyMap against hand-computed distances on small maps."""

import numpy as np
import pytest
from scipy import ndimage

from pipelines.world.occupancy import MapError, OccupancyMap

RES = 0.05


def wall_map(robot_radius=0.18):
    """A 3 x 3 m map with a 1-cell wall at x in [1.5, 1.55) from y = 0 to y = 2 (a gap above)."""
    occ = np.zeros((60, 62), bool)
    occ[:40, 30] = True
    return OccupancyMap(occ, RES, robot_radius=robot_radius)


def around_disc(a, b, c, r):
    """Shortest path from a to b around a disc (centre c, radius r) that blocks the segment."""
    a, b, c = (np.asarray(p, float) for p in (a, b, c))
    da, db = np.linalg.norm(a - c), np.linalg.norm(b - c)
    between = np.arccos(np.dot(a - c, b - c) / (da * db))
    arc = 2 * np.pi - between - np.arccos(r / da) - np.arccos(r / db)
    return np.sqrt(da**2 - r**2) + np.sqrt(db**2 - r**2) + r * arc


def test_cells_centres_and_extent():
    m = OccupancyMap(np.zeros((4, 6), bool), 0.5, origin=(1.0, -2.0), robot_radius=0.1)
    xs, ys = m.cell_centers()
    assert np.allclose(xs, [1.25, 1.75, 2.25, 2.75, 3.25, 3.75])
    assert np.allclose(ys, [-1.75, -1.25, -0.75, -0.25])
    assert m.extent == (1.0, 4.0, -2.0, 0.0)
    iy, ix = m.to_cell(np.array([[1.3, -0.1], [0.9, 0.0]]))
    assert iy.tolist() == [3, 4] and ix.tolist() == [0, -1]
    assert m.inside(np.array([[1.3, -0.1], [0.9, 0.0]])).tolist() == [True, False]


def test_signed_distance_next_to_a_straight_wall():
    occ = np.zeros((80, 80), bool)
    occ[:, 10] = True  # wall face towards +x at x = 0.55; the grid edges are walls too
    m = OccupancyMap(occ, RES, robot_radius=0.18)
    xs, _ = m.cell_centers()
    for ix in (14, 16, 20, 30):  # nearer this wall than any grid edge
        expected = (xs[ix] - 0.55) - 0.18
        assert abs(m.signed_distance[40, ix] - expected) <= RES / 2 + 1e-9
    assert m.signed_distance[40, 10] < -0.18  # inside the wall
    assert not m.free[:, 7:15].any() and m.free[10:70, 15:70].all()  # 0.725 - 0.55 < 0.18
    point = np.array([[1.0, 1.0]])
    assert abs(m.distance_to_obstacles(point)[0] - (1.0 - 0.55 - 0.18)) <= RES / 2 + 1e-9


def test_unknown_cells_are_obstacles():
    occ = np.zeros((20, 20), bool)
    unknown = np.zeros((20, 20), bool)
    unknown[:, :5] = True
    m = OccupancyMap(occ, RES, robot_radius=0.1, unknown=unknown)
    assert not m.free[:, :7].any() and m.free[3:17, 8:17].all()  # grid edges are walls
    assert m.signed_distance[0, 2] < 0


def test_geodesic_in_open_space_is_euclidean():
    m = OccupancyMap(np.zeros((60, 60), bool), RES, robot_radius=0.18)
    goal = (1.525, 1.525)
    points = np.array([[2.525, 1.525], [1.525, 0.625], [1.525 + 0.6, 1.525 + 0.6], goal])
    expected = np.hypot(points[:, 0] - goal[0], points[:, 1] - goal[1])
    assert np.allclose(m.geodesic_at(goal, points), expected, atol=0.02)


def test_geodesic_around_a_thin_wall_end_is_two_segments():
    m = wall_map(robot_radius=0.0)
    start, goal = (2.025, 1.0), (1.025, 1.0)
    # around the wall's top corners (1.5, 2.0) and (1.55, 2.0)
    expected = np.hypot(1.5 - 1.025, 1.0) + 0.05 + np.hypot(2.025 - 1.55, 1.0)
    got = m.geodesic_at(goal, np.array([start]))[0]
    assert expected - 0.03 <= got <= expected + 0.07


def test_geodesic_around_a_dilated_wall_end_hugs_the_disc():
    m = wall_map(robot_radius=0.18)
    start, goal = (2.025, 1.0), (1.025, 1.0)
    # the dilated wall ends in a disc of radius 0.18 about the last wall cell (half a cell wide)
    expected = around_disc(goal, start, (1.525, 1.975), 0.18 + RES / 2)
    assert 2.67 < expected < 2.69
    got = m.geodesic_at(goal, np.array([start]))[0]
    # fast marching on the masked grid reads up to 5% long around a corner (a known weakness)
    assert expected - 0.03 <= got <= 1.05 * expected


def test_geodesic_is_infinite_where_cut_off():
    occ = np.zeros((40, 40), bool)
    occ[:, 20] = True
    m = OccupancyMap(occ, RES, robot_radius=0.18)
    dist = m.geodesic_distance((0.5, 1.0))
    assert np.isinf(dist[:, 21:]).all()
    assert np.isfinite(dist[m.free & (np.arange(40) < 20)[None, :]]).all()
    assert np.isinf(dist[~m.free]).all()


def test_goal_must_be_free():
    m = wall_map()
    with pytest.raises(MapError, match="not in free space"):
        m.geodesic_distance((1.525, 1.0))


def test_map_without_free_space_is_an_error():
    with pytest.raises(MapError, match="no free space"):
        OccupancyMap(np.ones((5, 5), bool), RES)
    narrow = np.ones((20, 20), bool)
    narrow[:, 9:12] = False  # 15 cm corridor: narrower than the robot
    with pytest.raises(MapError, match="no free space"):
        OccupancyMap(narrow, RES, robot_radius=0.18)


def test_free_space_of_a_doorway_is_one_component():
    occ = np.zeros((40, 40), bool)
    occ[:, 20] = True
    occ[15:27, 20] = False  # 0.6 m door
    m = OccupancyMap(occ, RES, robot_radius=0.18)
    assert ndimage.label(m.free)[1] == 1
    assert m.free[19:23, 20].all() and not m.free[15:19, 20].any()  # 0.6 - 2 * 0.18 = 0.24 m


def test_the_grid_edge_counts_as_a_wall():
    m = OccupancyMap(np.zeros((20, 20), bool), RES, robot_radius=0.18)
    xs, _ = m.cell_centers()
    assert abs(m.signed_distance[10, 0] - (xs[0] - 0.0 - 0.18)) < 1e-9
    assert not m.free[10, 0] and m.free[10, 10]
