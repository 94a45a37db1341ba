"""The waypoint grids: the paper's image-plane grid and the box grid, and snapping."""

import numpy as np
import pytest

from pipelines.planning.waypoints import WaypointGrid
from pipelines.world.camera_model import CameraSpec


def test_default_grid_has_the_papers_21483_candidates_all_in_view():
    grid = WaypointGrid.default()
    assert grid.points.shape == (33 * 31 * 21, 3) == (21483, 3)
    assert CameraSpec().sees(grid.points[:, :2]).all()
    assert len(np.unique(grid.points[:, 2])) == 21
    assert np.isclose(grid.points[:, 2].min(), -np.pi / 2) and np.isclose(
        grid.points[:, 2].max(), np.pi / 2
    )


def test_default_grid_is_uniform_in_pixels_and_reaches_2_5_m():
    cam = CameraSpec()
    xy = np.unique(WaypointGrid.default().points[:, :2], axis=0)
    uv = cam.floor_to_pixel(xy)
    us, vs = np.unique(np.round(uv[:, 0], 6)), np.unique(np.round(uv[:, 1], 6))
    assert len(us) == 33 and len(vs) == 31
    assert np.allclose(np.diff(us), cam.width / 33) and np.allclose(np.diff(vs), np.diff(vs)[0])
    # the farthest row sits half a bin below the row that sees 2.5 m straight ahead
    assert 2.3 < xy[:, 0].max() < 2.5 and xy[:, 0].min() > 0


def test_box_grid_keeps_only_what_the_camera_sees():
    grid = WaypointGrid.box(x_range=(0.1, 2.0), y_range=(-2.0, 2.0), n_x=5, n_y=9, n_theta=3)
    xy = grid.points[:, :2]
    assert CameraSpec().sees(xy).all()
    assert 0 < len(grid) < 5 * 9 * 3
    pos = {tuple(np.round(p, 6)) for p in xy}
    assert (0.1, 0.0) in pos and (2.0, 0.0) in pos  # straight ahead is always in view
    assert (0.1, 2.0) not in pos and (0.1, -2.0) not in pos  # 87 deg off the axis: out of view


def test_nearest_weighs_heading_and_respects_the_mask():
    pts = np.array([[1.0, 0.0, 0.0], [1.1, 0.0, 1.0], [2.0, 0.0, 1.0]])
    grid = WaypointGrid(pts)
    # 0.1 m farther but 1 rad closer in heading: with 0.5 m/rad the second wins
    assert np.allclose(grid.nearest([1.0, 0.0, 1.0]), pts[1])
    assert np.allclose(grid.nearest([1.0, 0.0, 1.0], heading_weight=0.01), pts[0])
    assert np.allclose(grid.nearest([1.0, 0.0, 1.0], mask=np.array([True, False, True])), pts[0])
    # headings wrap: -pi + 0.1 is 0.2 rad from pi - 0.1
    wrap = WaypointGrid(np.array([[1.0, 0.0, np.pi - 0.1], [1.0, 0.0, 0.0]]))
    assert np.allclose(wrap.nearest([1.0, 0.0, -np.pi + 0.1]), [1.0, 0.0, np.pi - 0.1])
    with pytest.raises(ValueError, match="mask"):
        grid.nearest([1, 0, 0], mask=np.zeros(3, bool))
