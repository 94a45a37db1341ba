"""Building pictures: map colours and orientation, camera strips, PNG files, default poses."""

import numpy as np
import pytest
from PIL import Image

from pipelines.world.camera import Renderer
from pipelines.world.camera_model import CameraSpec
from pipelines.world.occupancy import OccupancyMap
from pipelines.world.pictures import (
    DILATION_RGB,
    UNKNOWN_RGB,
    building_overview,
    camera_strip,
    default_poses,
    occupancy_picture,
    save_png,
)
from pipelines.world.scene import extrude

SPEC = CameraSpec(width=32, height=24)


def room():
    g = np.zeros((40, 60), bool)
    g[:2] = g[-2:] = g[:, :2] = g[:, -2:] = True
    g[5:8, 30:33] = True
    unknown = np.zeros_like(g)
    unknown[0, :10] = True
    g[0, :10] = False
    return OccupancyMap(g, 0.1, origin=(2.0, 3.0), unknown=unknown, robot_radius=0.2)


def test_occupancy_picture_colours_and_y_up():
    m = room()
    image = occupancy_picture(m)
    assert image.shape == (40, 60, 3) and image.dtype == np.uint8
    ny = m.shape[0]
    # Row iy of the grid is row ny - 1 - iy of the picture (y up).
    assert (image[ny - 1 - 6, 31] == 0).all()  # obstacle at iy = 6
    assert (image[ny - 1 - 20, 30] == 255).all()  # free middle
    assert (
        tuple(image[ny - 1 - 9, 31]) == DILATION_RGB
    )  # 0.1 m from the block, inside the 0.2 m radius
    assert tuple(image[ny - 1, 5]) == UNKNOWN_RGB


@pytest.fixture(scope="module")
def renderer():
    with Renderer(extrude(room(), seed=0), SPEC) as r:
        yield r


def test_camera_strip_puts_views_side_by_side(renderer):
    poses = np.array([[4.0, 5.0, 0.0], [5.0, 5.0, 1.0], [6.0, 5.5, 3.0]])
    strip = camera_strip(renderer, poses, gap_px=2)
    assert strip.shape == (24, 3 * 32 + 2 * 2, 3)
    np.testing.assert_array_equal(strip[:, 34:66], renderer.render(*poses[1]))
    assert (strip[:, 32:34] == 255).all()


def test_save_png_round_trips(tmp_path):
    image = np.random.default_rng(0).integers(0, 256, (7, 9, 3), dtype=np.uint8)
    path = save_png(tmp_path / "sub" / "a.png", image)
    np.testing.assert_array_equal(np.asarray(Image.open(path)), image)
    with pytest.raises(ValueError, match="uint8"):
        save_png(tmp_path / "b.png", image.astype(float))


def test_default_poses_are_free_with_clearance_and_seeded():
    m = room()
    poses = default_poses(m, n=5, seed=1)
    assert poses.shape == (5, 3)
    assert np.all(m.distance_to_obstacles(poses[:, :2]) >= 0.25)
    assert np.all((poses[:, 2] >= -np.pi) & (poses[:, 2] < np.pi))
    np.testing.assert_array_equal(poses, default_poses(m, n=5, seed=1))
    assert not np.array_equal(poses, default_poses(m, n=5, seed=2))


def test_default_poses_face_the_open_direction():
    g = np.zeros((20, 100), bool)  # a 10 m corridor along x
    g[:2] = g[-2:] = g[:, :2] = g[:, -2:] = True
    m = OccupancyMap(g, 0.1, robot_radius=0.2)
    poses = default_poses(m, n=6, seed=0)
    assert np.all(np.abs(np.sin(poses[:, 2])) < np.sin(np.radians(25)))


def test_building_overview_writes_a_png(tmp_path, renderer):
    m = room()
    out = building_overview(m, renderer, default_poses(m, 3, seed=0), tmp_path / "overview.png")
    with Image.open(out) as image:
        assert image.format == "PNG" and image.size[0] > 300


def test_the_overview_legend_names_every_colour_the_map_shows():
    from pipelines.world.pictures import LEGEND, _legend_patches

    m = room()
    labels = [p.get_label() for p in _legend_patches(m)]
    assert labels == [k for k in LEGEND if k != "unknown" or m.unknown.any()]
    for patch in _legend_patches(m):
        colour = tuple(round(255 * c) for c in patch.get_facecolor()[:3])
        assert colour == LEGEND[patch.get_label()]
