"""4D car x' = v cos(phi) + dx, y' = v sin(phi) + dy, v' = a, phi' = w + dphi: limits and bounds."""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from pipelines.config import RobotConfig

DT = 0.05  # simulation step (s)
ROBOT_RADIUS = RobotConfig.radius  # obstacles are dilated by this (m)


@dataclass(frozen=True)
class CarLimits:
    """Control and state bounds: v in [0, v_max], |w| <= w_max, |a| <= a_max."""

    v_max: float = RobotConfig.v_max
    w_max: float = RobotConfig.w_max
    a_max: float = RobotConfig.a_max


@dataclass(frozen=True)
class Disturbance:
    """Worst-case disturbance: |(dx, dy)| <= xy (m/s, a disc) and |dphi| <= phi (rad/s)."""

    xy: float = RobotConfig.disturbance_xy
    phi: float = RobotConfig.disturbance_phi

    @classmethod
    def none(cls) -> Disturbance:
        """No disturbance (the NoDstb baseline)."""
        return cls(0.0, 0.0)

    @property
    def is_none(self) -> bool:
        """True when both bounds are zero."""
        return self.xy == 0.0 and self.phi == 0.0


@dataclass(frozen=True, eq=False)
class Plan:
    """What a planner hands `rollout`: u = u_ref[k] + gains[k] @ (x_ref[k] - (x, y, phi)) per step,
    and the waypoint it aims at (robot frame) if any."""

    u_ref: np.ndarray
    x_ref: np.ndarray
    gains: np.ndarray
    waypoint: np.ndarray | None = None

    @classmethod
    def open_loop(cls, u_ref, waypoint=None) -> Plan:
        """A plan without feedback: x_ref (K, 0) and gains (K, 2, 0)."""
        u_ref = np.asarray(u_ref, float).reshape(-1, 2)
        k = u_ref.shape[0]
        return cls(u_ref, np.zeros((k, 0)), np.zeros((k, 2, 0)), waypoint)


def to_robot_frame(states: np.ndarray, point: np.ndarray) -> np.ndarray:
    """A world point (x, y) in the robot frame (x forward, y left) of each state (N x 4): N x 2."""
    d = np.asarray(point, float) - states[:, :2]
    c, s = np.cos(states[:, 3]), np.sin(states[:, 3])
    return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])


@numba.njit(cache=True)
def step(state, v_cmd, w_cmd, dt, v_max, w_max, a_max):
    """One Euler step of the car under speed and turn-rate commands, saturated at the limits.

    The commanded speed is reached with acceleration clipped to a_max; the turn rate is clipped
    to w_max. Returns the new (x, y, v, phi) and the applied (v, w).
    """
    x, y, v, phi = state[0], state[1], state[2], state[3]
    target = min(max(v_cmd, 0.0), v_max)
    dv = min(max(target - v, -a_max * dt), a_max * dt)
    v_new = v + dv
    w = min(max(w_cmd, -w_max), w_max)
    out = np.empty(4)
    out[0] = x + v_new * np.cos(phi) * dt
    out[1] = y + v_new * np.sin(phi) * dt
    out[2] = v_new
    out[3] = wrap_angle(phi + w * dt)
    return out, v_new, w


@numba.njit(cache=True)
def wrap_angle(a):
    """Wrap an angle (or an array of them) to [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@numba.njit(cache=True, inline="always")
def wrap_scalar(a):
    """wrap_angle of one angle, bit for bit, for hot loops: a float's % is a call to fmod, and
    within two turns of the range one addition or subtraction of 2 pi gives the same result
    (exact there, by Sterbenz's lemma, or rounded as % rounds)."""
    turn = 2.0 * np.pi
    x = a + np.pi
    if 0.0 <= x < turn:
        return x - np.pi
    if turn <= x < 2.0 * turn:
        return (x - turn) - np.pi
    if -turn <= x < 0.0:
        return (x + turn) - np.pi
    return x % turn - np.pi


@numba.njit(cache=True)
def rollout(state0, u_ref, x_ref, gains, n_steps, dt, v_max, w_max, a_max):
    """Drive the car n_steps from state0 under u = u_ref[k] + gains[k] @ (x_ref[k] - (x, y, phi)).

    u_ref is (K, 2) commands (v, w) per step; x_ref (K, 3) and gains (K, 2, 3) give LQR feedback
    (pass K x 0 shaped arrays, i.e. x_ref.shape[1] == 0, for open loop). Steps past K repeat the
    last entry. Returns states (n_steps + 1, 4) and the applied controls (n_steps, 2).
    """
    states = np.empty((n_steps + 1, 4))
    applied = np.empty((n_steps, 2))
    states[0] = state0
    closed_loop = x_ref.shape[1] == 3
    for k in range(n_steps):
        j = min(k, u_ref.shape[0] - 1)
        v_cmd, w_cmd = u_ref[j, 0], u_ref[j, 1]
        if closed_loop:
            s = states[k]
            e0 = x_ref[j, 0] - s[0]
            e1 = x_ref[j, 1] - s[1]
            e2 = wrap_angle(x_ref[j, 2] - s[3])
            v_cmd += gains[j, 0, 0] * e0 + gains[j, 0, 1] * e1 + gains[j, 0, 2] * e2
            w_cmd += gains[j, 1, 0] * e0 + gains[j, 1, 1] * e1 + gains[j, 1, 2] * e2
        nxt, v, w = step(states[k], v_cmd, w_cmd, dt, v_max, w_max, a_max)
        states[k + 1] = nxt
        applied[k, 0] = v
        applied[k, 1] = w
    return states, applied
