"""Time-varying LQR for tracking a reference with the unicycle (x, y, phi), controls (v, w)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def lqr_gains(x_ref, u_ref, dt, q, r):
    """Gains (K, 2, 3) so that u = u_ref[k] + gains[k] @ (x_ref[k] - (x, y, phi)).

    The dynamics x' = x + v cos(phi) dt, y' = y + v sin(phi) dt, phi' = phi + w dt are
    linearised about (x_ref[k], u_ref[k]); Q = q I (terminal cost Q too), R = r I. The Riccati
    recursion gives du = -G e for e = actual - ref, so the returned gain is G for e = ref - actual.
    """
    n = x_ref.shape[0]
    gains = np.empty((n, 2, 3))
    p = np.eye(3) * q
    a = np.eye(3)
    b = np.zeros((3, 2))
    for k in range(n - 1, -1, -1):
        phi, v = x_ref[k, 2], u_ref[k, 0]
        a[0, 2] = -v * np.sin(phi) * dt
        a[1, 2] = v * np.cos(phi) * dt
        b[0, 0] = np.cos(phi) * dt
        b[1, 0] = np.sin(phi) * dt
        b[2, 1] = dt
        bp = b.T @ p
        s = bp @ b
        s[0, 0] += r
        s[1, 1] += r
        g = np.linalg.solve(s, bp @ a)
        gains[k] = g
        p = q * np.eye(3) + a.T @ p @ (a - b @ g)
        p = 0.5 * (p + p.T)
    return gains


def tracking_gains(
    x_ref: np.ndarray, u_ref: np.ndarray, dt: float, q: float = 1.0, r: float = 1.0
) -> np.ndarray:
    """LQR gains for a reference x_ref (K, 3: x, y, phi) driven by u_ref (K, 2: v, w)."""
    x_ref = np.ascontiguousarray(x_ref, dtype=np.float64)
    u_ref = np.ascontiguousarray(u_ref, dtype=np.float64)
    if x_ref.ndim != 2 or x_ref.shape[1] != 3 or u_ref.shape != (len(x_ref), 2):
        raise ValueError(
            f"tracking_gains: need x_ref (K, 3) and u_ref (K, 2), got {x_ref.shape}, {u_ref.shape}"
        )
    return lqr_gains(x_ref, u_ref, float(dt), float(q), float(r))
