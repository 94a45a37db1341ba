"""wrap_scalar, the hot loops' angle wrap, against wrap_angle's % bit for bit."""

import numba
import numpy as np

from pipelines.dynamics import wrap_angle, wrap_scalar


@numba.njit
def _wrapped(angles):
    return np.array([wrap_scalar(a) for a in angles])


def test_wrap_scalar_is_wrap_angle_bit_for_bit():
    rng = np.random.default_rng(0)
    edges = [-np.pi, np.pi, 0.0, -0.0, 3 * np.pi, -3 * np.pi, 2 * np.pi, -2 * np.pi, 1e-300]
    edges += [np.nextafter(e, d) for e in (np.pi, -np.pi, 3 * np.pi) for d in (-10, 10)]
    angles = np.concatenate([edges, rng.uniform(-7, 7, 100_000), rng.uniform(-50, 50, 10_000)])
    assert np.array_equal(_wrapped(angles), wrap_angle(angles))
    assert np.all(np.abs(_wrapped(angles)) <= np.pi)  # pi itself where a + pi rounds
