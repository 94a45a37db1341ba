"""Bench the MPC expert: one replan on one core with the full candidate grid on paper-size maps.

Prints the replan time (target <= 8 ms, the maps aligned or not) and how much scoring candidates
on a time-subsampled horizon (cost stride) changes the chosen waypoint against scoring every step.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import numba
import numpy as np
from scipy import ndimage

from pipelines.interpolation import quadrilinear
from pipelines.planning import Expert, HeuristicCost, ReachabilityCost
from pipelines.planning.splines import build_candidates
from pipelines.world.occupancy import OccupancyMap

SHAPE = (120, 100, 9, 30)  # x, y at 0.1 m, v at 0.1 m/s over [-0.1, 0.7], 30 headings
GRID = SimpleNamespace(
    lo=np.array([0.0, 0.0, -0.1, -np.pi]),
    spacing=np.array([0.1, 0.1, 0.1, 2 * np.pi / 30]),
    shape=SHAPE,
)


def smooth_random(rng, scale: float, offset: float) -> np.ndarray:
    """Random values, Gaussian-smoothed over about a metre, rescaled to [offset, offset + scale]."""
    a = ndimage.gaussian_filter(rng.standard_normal(SHAPE), (8, 8, 2, 4), mode="wrap")
    return (offset + scale * (a - a.min()) / (a.max() - a.min())).astype(np.float32)


def structured_maps(rng, goal=(9.0, 5.0)):
    """TTR ~ distance / v_max plus a heading term, TTC from random round obstacles (clearance)."""
    x = np.arange(SHAPE[0]) * 0.1
    y = np.arange(SHAPE[1]) * 0.1
    phi = -np.pi + np.arange(SHAPE[3]) * 2 * np.pi / 30
    xx, yy = np.meshgrid(x, y, indexing="ij")
    bearing = np.arctan2(goal[1] - yy, goal[0] - xx)
    ttr = (np.hypot(xx - goal[0], yy - goal[1]) / 0.6)[:, :, None, None] + 2.0 * (
        1 - np.cos(phi[None, None, None, :] - bearing[:, :, None, None])
    )
    ttr = np.broadcast_to(ttr, SHAPE)
    centres = rng.uniform([0, 0], [12, 10], size=(12, 2))
    clear = (
        np.min(np.hypot(xx[..., None] - centres[:, 0], yy[..., None] - centres[:, 1]), axis=2) - 0.5
    )
    ttc = np.clip(clear / 0.1, 0, 100)[:, :, None, None] * np.ones(SHAPE)
    return ttr.astype(np.float32), ttc.astype(np.float32)


def building(rng, res=0.05) -> OccupancyMap:
    """A 12 m x 10 m room with a border wall and a dozen random box obstacles."""
    ny, nx = int(10 / res), int(12 / res)
    occ = np.zeros((ny, nx), bool)
    occ[[0, -1], :] = occ[:, [0, -1]] = True
    for x0, y0 in rng.uniform([1, 1], [11, 9], size=(12, 2)):
        if np.hypot(x0 - 6, y0 - 5) > 1.5 and np.hypot(x0 - 9, y0 - 5) > 1.0:
            occ[int(y0 / res) : int((y0 + 0.6) / res), int(x0 / res) : int((x0 + 0.4) / res)] = True
    return OccupancyMap(occ, res)


@numba.njit(cache=True)
def reference_costs(states, pose, ttr, ttr_lo, ttr_step, ttc, ttc_lo, ttc_step, alpha, cap):
    """The cost the expert scored candidates with before its kernel: two generic quadrilinear
    lookups (ValueFunction's) per state at the state moved to the world frame."""
    m, n = states.shape[0], states.shape[1]
    c, s = np.cos(pose[2]), np.sin(pose[2])
    out = np.empty(m)
    for i in range(m):
        acc = 0.0
        for k in range(n):
            xr, yr = states[i, k, 0], states[i, k, 1]
            x, y = pose[0] + c * xr - s * yr, pose[1] + s * xr + c * yr
            v, phi = states[i, k, 2], pose[2] + states[i, k, 3]
            acc += quadrilinear(ttr, ttr_lo, ttr_step, x, y, v, phi, cap)
            acc += alpha * (cap - quadrilinear(ttc, ttc_lo, ttc_step, x, y, v, phi, cap))
        out[i] = acc / n
    return out


def reference_args(cost) -> list:
    """The value arrays, origins and spacings reference_costs reads."""
    args = []
    for vf in (cost.ttr, cost.ttc):
        args += [vf.values, np.asarray(vf.grid.lo, float), np.asarray(vf.grid.spacing, float)]
    return args


def scoring_times(cost, expert, repeats=20) -> tuple[float, float]:
    """Min ms to score the 12,353 candidates from rest: the expert's kernel, the reference."""
    states, pose = expert.candidates(0.0).states, np.array([6.0, 5.0, 0.3])
    args = reference_args(cost)
    out = []
    for f in (
        lambda: cost.evaluate(states, pose),
        lambda: reference_costs(states, pose, *args, cost.alpha, cost.ttc_max),
    ):
        f()
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            f()
            times.append(time.perf_counter() - t0)
        out.append(1e3 * min(times))
    return out[0], out[1]


def same_choices(cost, expert, rng, n_states=40) -> tuple[int, float]:
    """How often the expert's scoring picks the reference's waypoint from random states, and
    the largest cost difference (relative to the cost)."""
    args = reference_args(cost)
    same, worst = 0, 0.0
    for _ in range(n_states):
        v0 = rng.uniform(0, 0.6)
        pose = np.array([rng.uniform(1, 11), rng.uniform(1, 9), rng.uniform(-np.pi, np.pi)])
        states = expert.candidates(v0).states
        ours = cost.evaluate(states, pose)
        ref = reference_costs(states, pose, *args, cost.alpha, cost.ttc_max)
        same += int(np.argmin(ours) == np.argmin(ref))
        worst = max(worst, float(np.max(np.abs(ours - ref) / np.maximum(np.abs(ref), 1.0))))
    return same, worst


def time_replan(expert, state, goal, repeats=30) -> tuple[float, float]:
    """(min, median) wall time of expert.plan in ms."""
    expert.plan(state, goal)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        expert.plan(state, goal)
        times.append(time.perf_counter() - t0)
    return 1e3 * min(times), 1e3 * float(np.median(times))


def stride_study(cost, rng, strides=(2, 4, 6), n_states=40):
    """For random states: how often a stride-s choice matches the every-step one, and its regret."""
    expert = Expert(cost)
    full = {}
    rows = {s: [0, []] for s in strides}
    for _ in range(n_states):
        state = np.array(
            [
                rng.uniform(3, 9),
                rng.uniform(2.5, 7.5),
                rng.uniform(0, 0.6),
                rng.uniform(-np.pi, np.pi),
            ]
        )
        v_bin = expert.library.speed_bin(state[2]) * expert.library.speed_step
        if v_bin not in full:
            full[v_bin] = build_candidates(v_bin, expert.grid.points, expert.limits, 6.0, 120, 1)
        pose = state[[0, 1, 3]]
        exact = cost.evaluate(full[v_bin].states, pose)
        best = exact.min()
        spread = np.percentile(exact, 90) - best
        for s in strides:
            sub = (
                build_candidates(v_bin, expert.grid.points, expert.limits, 6.0, 120, s)
                if s != 1
                else full[v_bin]
            )
            pick = int(np.argmin(cost.evaluate(sub.states, pose)))
            rows[s][0] += int(exact[pick] == best)
            rows[s][1].append((exact[pick] - best) / max(spread, 1e-9))
    for s in strides:
        same, regret = rows[s]
        print(
            f"  stride {s}: same choice {same}/{n_states}, regret (full-horizon cost, fraction of "
            f"the best-to-90th-percentile spread) mean {np.mean(regret):.4f} "
            f"max {np.max(regret):.4f}"
        )


def main():
    numba.set_num_threads(1)
    rng = np.random.default_rng(0)
    ttr = SimpleNamespace(values=smooth_random(rng, 60.0, 0.0), grid=GRID)
    ttc = SimpleNamespace(values=smooth_random(rng, 60.0, 40.0), grid=GRID)

    def ttc_shifted(dx):
        grid = SimpleNamespace(lo=GRID.lo + [dx, dx, 0, 0], spacing=GRID.spacing, shape=SHAPE)
        return SimpleNamespace(values=ttc.values, grid=grid)

    goal = (9.0, 5.0)
    print(f"value maps {SHAPE}, float32; one numba thread")
    for label, c in (
        ("aligned TTR/TTC grids (one combined lookup)", ReachabilityCost(ttr, ttc)),
        (
            "grids offset by half a cell (one lookup on their union lattice, 0.05 m)",
            ReachabilityCost(ttr, ttc_shifted(0.05)),
        ),
        (
            "grids offset by 0.037 m (one lookup on their union lattice, uneven)",
            ReachabilityCost(ttr, ttc_shifted(0.037)),
        ),
    ):
        for stride in (1, 4):
            expert = Expert(c, cost_stride=stride)
            for v0 in (0.0, 0.3):
                state = np.array([6.0, 5.0, v0, 0.3])
                n = len(expert.candidates(v0))
                t_min, t_med = time_replan(expert, state, goal)
                print(
                    f"{label}, stride {stride}, v0 {v0:.1f} ({n} feasible candidates): "
                    f"replan min {t_min:.1f} ms, median {t_med:.1f} ms"
                )
        same, worst = same_choices(c, Expert(c), np.random.default_rng(1))  # rng kept for the study
        ours, ref = scoring_times(c, Expert(c))
        print(
            f"{label}: the reference scoring's waypoint (two generic quadrilinear lookups a state) "
            f"chosen from {same}/40 random states, largest cost difference {worst:.1e} relative; "
            f"scoring from rest {ours:.1f} ms, the reference {ref:.1f} ms ({ref / ours:.1f}x)"
        )
    heuristic = HeuristicCost(building(rng), goal)
    for stride in (1, 4):
        expert = Expert(heuristic, cost_stride=stride)
        state = np.array([6.0, 5.0, 0.0, 0.3])
        t_min, t_med = time_replan(expert, state, goal)
        print(
            f"HeuristicCost (240 x 200 map), stride {stride}, v0 0.0: replan min {t_min:.1f} ms, "
            f"median {t_med:.1f} ms"
        )
    expert = Expert(ReachabilityCost(ttr, ttc))
    t0 = time.perf_counter()
    build_candidates(0.0, expert.grid.points, expert.limits, 6.0, 120, 4)
    print(
        f"building one speed bin's candidate set (21,483 splines, one thread): "
        f"{1e3 * (time.perf_counter() - t0):.0f} ms"
    )
    print("cost-stride study, random smooth maps:")
    stride_study(ReachabilityCost(ttr, ttc), rng)
    s_ttr, s_ttc = structured_maps(rng)
    print("cost-stride study, distance TTR and obstacle TTC:")
    stride_study(
        ReachabilityCost(
            SimpleNamespace(values=s_ttr, grid=GRID), SimpleNamespace(values=s_ttc, grid=GRID)
        ),
        rng,
    )


if __name__ == "__main__":
    main()
