"""StateGrid geometry and ValueFunction lookups."""

import numpy as np
import pytest

from pipelines.reachability import StateGrid, ValueFunction


def test_axes_spacing_and_nodes():
    g = StateGrid((0, 1, 0, -np.pi), (2, 2, 0.6, np.pi), (5, 3, 4, 8))
    assert np.allclose(g.spacing, [0.5, 0.5, 0.2, np.pi / 4])
    assert np.allclose(g.axes[0], [0, 0.5, 1, 1.5, 2]) and np.allclose(g.axes[2][-1], 0.6)
    assert np.isclose(g.axes[3][-1], np.pi - np.pi / 4)  # periodic: end excluded
    assert g.n_nodes == 5 * 3 * 4 * 8
    xs, ys = g.xy_nodes()
    assert xs.shape == (5, 3) and xs[4, 0] == 2 and ys[0, 2] == 2


def test_bad_grids_raise():
    with pytest.raises(ValueError, match="2 pi"):
        StateGrid((0, 0, 0, 0), (1, 1, 1, 3), (3, 3, 3, 8))
    with pytest.raises(ValueError, match="nodes"):
        StateGrid((0, 0, 0, -np.pi), (1, 1, 1, np.pi), (1, 3, 3, 8))


def test_interpolate_linear_field_periodic_and_outside():
    g = StateGrid((0, 0, 0, -np.pi), (2, 1, 0.6, np.pi), (5, 3, 4, 8))
    X, Y, V, P = np.meshgrid(*g.axes, indexing="ij")
    vf = ValueFunction(g, (1 + 2 * X + 3 * Y + 5 * V + np.cos(P)).astype(np.float32), cap=100.0)
    pts = np.array([[0.3, 0.7, 0.25, 0.0], [1.1, 0.2, 0.5, -np.pi / 4]])
    want = 1 + 2 * pts[:, 0] + 3 * pts[:, 1] + 5 * pts[:, 2] + np.cos(pts[:, 3])
    assert np.allclose(vf.interpolate(pts), want, atol=1e-5)  # headings exactly on nodes
    # phi halfway between the last node (3 pi / 4) and the first (-pi): the two wrap around
    mid = vf.interpolate([[1.0, 0.5, 0.2, 7 * np.pi / 8]])[0]
    assert np.isclose(
        mid, 1 + 2 + 1.5 + 1 + 0.5 * (np.cos(3 * np.pi / 4) + np.cos(-np.pi)), atol=1e-5
    )
    below, above = vf.interpolate([[1.0, 0.5, 0.2, -np.pi - 0.1], [1.0, 0.5, 0.2, np.pi - 0.1]])
    assert np.isclose(below, above)  # headings wrap below -pi too
    assert vf.interpolate([[2.5, 0.5, 0.2, 0.0], [1.0, 0.5, 0.7, 0.0]]).tolist() == [100.0, 100.0]
