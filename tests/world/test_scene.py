"""Extruding occupancy maps: rectangle cover, geometry heights and placement, colours per room."""

import numpy as np
import pytest

from pipelines.world.occupancy import MapError, OccupancyMap
from pipelines.world.scene import extrude, furniture_components, grid_rectangles, triangle_count

RES = 0.1


def two_rooms():
    """12 x 8 m: outer walls, a wall at x = 6 m with a door, a 0.5 x 0.5 m table in room 0."""
    g = np.zeros((80, 120), bool)
    g[:2] = g[-2:] = g[:, :2] = g[:, -2:] = True
    g[:, 60:62] = True
    g[35:45, 60:62] = False  # door
    g[20:25, 20:25] = True  # table
    rooms = np.zeros(g.shape, int)
    rooms[:, 61:] = 1
    rooms[g] = -1
    rooms[20:25, 20:25] = 0  # furniture keeps its room's label; walls are -1
    return OccupancyMap(g, RES, origin=(1.0, -2.0)), rooms


def rasterise(rects, keys, shape):
    out = np.full(shape, -1)
    count = np.zeros(shape, int)
    for (y0, y1, x0, x1), k in zip(rects, keys):
        out[y0:y1, x0:x1] = k
        count[y0:y1, x0:x1] += 1
    return out, count


def test_rectangles_cover_each_cell_once_with_its_key():
    rng = np.random.default_rng(3)
    keys = rng.integers(-1, 3, size=(30, 40))
    keys[5:20, 10:30] = 2  # a big block to merge
    rects, rect_keys = grid_rectangles(keys)
    out, count = rasterise(rects, rect_keys, keys.shape)
    np.testing.assert_array_equal(out, keys)
    assert count.max() == 1
    assert ((rects[:, 1] - rects[:, 0]) * (rects[:, 3] - rects[:, 2])).sum() == (keys >= 0).sum()


def test_rectangles_of_a_walled_room_are_few():
    g = np.zeros((50, 70), bool)
    g[:2] = g[-2:] = g[:, :2] = g[:, -2:] = True
    rects, _ = grid_rectangles(np.where(g, 0, -1))
    assert len(rects) == 4  # top and bottom strips, left and right strips between them
    assert len(grid_rectangles(np.full((5, 5), -1))[0]) == 0


def test_extrude_places_walls_floor_and_furniture_in_world_metres():
    occupancy, rooms = two_rooms()
    scene = extrude(occupancy, rooms, seed=0)
    assert set(scene.geometry) == {"floor", "walls", "furniture"}
    x0, x1, y0, y1 = occupancy.extent
    floor = scene.geometry["floor"]
    np.testing.assert_allclose(floor.bounds, [[x0, y0, 0.0], [x1, y1, 0.0]])
    np.testing.assert_allclose(floor.area, (x1 - x0) * (y1 - y0))
    assert np.all(floor.face_normals[:, 2] > 0.99)
    walls = scene.geometry["walls"]
    np.testing.assert_allclose(walls.bounds, [[x0, y0, 0.0], [x1, y1, 2.5]])
    table = scene.geometry["furniture"]
    np.testing.assert_allclose(table.bounds[:, :2], [[x0 + 2.0, y0 + 2.0], [x0 + 2.5, y0 + 2.5]])
    assert 0.5 <= table.bounds[1, 2] <= 1.0
    # Outward faces: the box normals point away from the table centre.
    centre = table.bounds.mean(axis=0)
    assert np.all(np.einsum("ij,ij->i", table.triangles_center - centre, table.face_normals) > 0)


def test_triangle_count_stays_small_on_a_big_map():
    g = np.zeros((600, 800), bool)
    g[:3] = g[-3:] = g[:, :3] = g[:, -3:] = True
    g[300:303, :700] = True
    g[:, 400:403] = True
    scene = extrude(OccupancyMap(g, 0.05), seed=0, tile_m=0.0)
    assert triangle_count(scene) < 200


def test_floor_colour_per_room_and_deterministic_seeding():
    occupancy, rooms = two_rooms()
    a = extrude(occupancy, rooms, seed=5)
    b = extrude(occupancy, rooms, seed=5)
    c = extrude(occupancy, rooms, seed=6)
    colors = a.metadata["colors"]
    assert colors["floor"].shape == (2, 3) and not np.array_equal(
        colors["floor"][0], colors["floor"][1]
    )
    np.testing.assert_array_equal(a.metadata["room_labels"], [0, 1])
    for name in a.geometry:
        np.testing.assert_array_equal(
            a.geometry[name].visual.face_colors, b.geometry[name].visual.face_colors
        )
    assert not np.array_equal(colors["floor"], c.metadata["colors"]["floor"])
    # Floors are darker than walls, so the split is visible whatever the hues.
    assert colors["floor"].max(axis=1).max() < colors["wall"].max(axis=1).min()


def test_floor_faces_take_their_room_colour_and_tile_tones():
    occupancy, rooms = two_rooms()
    scene = extrude(occupancy, rooms, seed=2, tile_m=1.0)
    floor = scene.geometry["floor"]
    base = scene.metadata["colors"]["floor"].astype(float)
    centres = floor.triangles_center[:, :2]
    room = (centres[:, 0] > 1.0 + 6.1).astype(int)  # the dividing wall's far face
    clear = np.abs(centres[:, 0] - 7.1) > 0.3
    rgb = floor.visual.face_colors[:, :3].astype(float)
    ratio = rgb[clear] / base[room[clear]]
    assert np.all(np.abs(ratio - 1.0) < 0.1)
    assert np.unique(rgb[clear & (room == 0)], axis=0).shape[0] == 2  # two tile tones


def test_without_rooms_each_free_region_gets_a_floor_colour():
    g = np.zeros((40, 60), bool)
    g[:2] = g[-2:] = g[:, :2] = g[:, -2:] = True
    g[:, 29:31] = True  # two closed rooms
    scene = extrude(OccupancyMap(g, RES), seed=0)
    assert scene.metadata["colors"]["floor"].shape == (2, 3)


def test_furniture_is_small_blobs_away_from_the_border():
    g = np.zeros((40, 40), bool)
    g[0] = True  # border wall
    g[10:13, 10:13] = True  # 0.09 m^2 at 0.1 m cells
    g[20:40, 30:32] = True  # touches the border
    comps = furniture_components(OccupancyMap(g, RES), max_area_m2=1.0)
    assert (comps[10:13, 10:13] == 0).all()
    assert (comps[g & ~np.pad(np.ones((3, 3), bool), ((10, 27), (10, 27)))] == -1).all()


def test_with_rooms_furniture_against_a_wall_is_furniture():
    occupancy, rooms = two_rooms()
    g = occupancy.occupied.copy()
    g[2:6, 30:40] = True  # a sideboard flush against the bottom wall, labelled room 0
    rooms[2:6, 30:40] = 0
    m = OccupancyMap(g, RES, origin=occupancy.origin)
    with_rooms = furniture_components(m, 2.0, rooms)
    assert with_rooms.max() == 1 and (with_rooms[2:6, 30:40] >= 0).all()
    assert (with_rooms[rooms == -1] == -1).all()
    assert (
        furniture_components(m, 2.0)[2:6, 30:40] == -1
    ).all()  # without labels it joins the wall


def test_rooms_of_the_wrong_shape_are_refused():
    occupancy, rooms = two_rooms()
    with pytest.raises(MapError, match="rooms grid"):
        extrude(occupancy, rooms[:-1])
