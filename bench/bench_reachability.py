"""Reachability solver figures: TTR window throughput, TTC scaling with area, optional
hj_reachability check.

Run: .venv/bin/python bench/bench_reachability.py [--skip-hj] [--hj-large] [--hj-only]
--hj-only runs only the door-room comparison with hj_reachability: the 41 x 41 x 7 x 16 grid, and
the 61 x 61 x 9 x 24 one too with --hj-large.
"""

from __future__ import annotations

import os
import platform
import resource
import sys
import time

import numpy as np

from pipelines.dynamics import CarLimits, Disturbance
from pipelines.reachability import StateGrid, solve_ttc, solve_ttr


def rooms(xs, ys, width, height, wall=0.2, door=1.0):
    """Free mask of a floor: outer walls and a cross of inner walls, each with a centred door."""
    blocked = (xs < wall) | (ys < wall) | (xs > width - wall) | (ys > height - wall)
    for pos in np.arange(4.0, width - 1.0, 4.0):
        blocked |= (np.abs(xs - pos) < wall / 2) & (np.abs(ys % 4.0 - 2.0) > door / 2)
    for pos in np.arange(4.0, height - 1.0, 4.0):
        blocked |= (np.abs(ys - pos) < wall / 2) & (np.abs(xs % 4.0 - 2.0) > door / 2)
    return ~blocked


def repeated(solve, n=3):
    """The last of n solves and the min and median of their seconds (one solve is at the mercy
    of a machine whose speed drifts by tens of percent from minute to minute)."""
    seconds = []
    for _ in range(n):
        vf = None  # the last solve freed first: the memory figure is one solve's
        vf = solve()
        seconds.append(vf.stats["seconds"])
    return vf, min(seconds), float(np.median(seconds))


def bench_ttr_window():
    """The paper's TTR window: 12 m x 10 m at 0.1 m, 9 speeds over [-0.1, 0.7], 30 headings."""
    grid = StateGrid.window((0.0, 12.0), (0.0, 10.0), 0.1)
    xs, ys = grid.xy_nodes()
    free = rooms(xs, ys, 12.0, 10.0)
    solve_ttr(
        StateGrid.window((0, 2), (0, 2), 0.1), np.ones((21, 21), bool), (1, 1), 0.1
    )  # compile
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    vf, fastest, median = repeated(lambda: solve_ttr(grid, free, (2.0, 2.0), 0.1))
    grown = (
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss
    ) * 1024  # ru_maxrss is in KiB on Linux
    s = vf.stats
    reached = (vf.values < vf.cap)[free].mean()
    print(
        f"TTR window {grid.shape} = {grid.n_nodes / 1e6:.2f} M nodes: {median:.2f} s (median of "
        f"3 solves, fastest {fastest:.2f} s), {s['iterations']} iterations, final change "
        f"{s['final_change']:.4f} s, {grid.n_nodes / median / 1e6:.2f} M nodes/s, "
        f"reached {100 * reached:.1f}% of free states; peak memory grew "
        f"{grown / vf.values.nbytes:.1f} x the value array ({vf.values.nbytes / 2**20:.0f} MiB)"
    )


def bench_ttc_scaling():
    """TTC on floors of growing area: seconds per square metre should stay about constant."""
    for side in (8.0, 12.0, 16.0):
        grid = StateGrid.window((0.0, side), (0.0, side), 0.1)
        xs, ys = grid.xy_nodes()
        vf = solve_ttc(grid, rooms(xs, ys, side, side))
        s = vf.stats
        print(
            f"TTC {side:.0f} m x {side:.0f} m {grid.shape}: {s['seconds']:.2f} s, "
            f"{s['iterations']} iterations, {1e3 * s['seconds'] / side**2:.2f} ms per m^2, "
            f"{s['nodes_per_second'] / 1e6:.2f} M nodes/s"
        )


def door_room_clearance(xs, ys):
    """NUMERICS.md door room: signed distance (m, > 0 free) to 0.3 m outer walls and a 0.4 m wall at
    x = 5 with a 1 m door at y in [4.5, 5.5]."""
    boxes = [
        (0.0, 0.3, 0.0, 10.0),
        (9.7, 10.0, 0.0, 10.0),
        (0.0, 10.0, 0.0, 0.3),
        (0.0, 10.0, 9.7, 10.0),
        (4.8, 5.2, 0.0, 4.5),
        (4.8, 5.2, 5.5, 10.0),
    ]
    dist = np.full(xs.shape, np.inf)
    for x0, x1, y0, y1 in boxes:
        qx = np.abs(xs - 0.5 * (x0 + x1)) - 0.5 * (x1 - x0)
        qy = np.abs(ys - 0.5 * (y0 + y1)) - 0.5 * (y1 - y0)
        box = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0)
        dist = np.minimum(dist, box)
    return dist


def hj_door_ttr(shape, goal, radius, horizon=25.0, dt=0.25):
    """TTR by hj_reachability (WENO5, TVD-RK3): first entry time of the reach-avoid tube.

    Run as its users run it: the dynamics, grid and solver settings are built once (the dynamics are
    a static argument of `hj.step`'s jit, so a new object per step recompiles at every step), one
    warm-up step compiles, then the whole horizon is solved from the initial values and timed.
    Returns (ttr, solve seconds, first-call seconds, number of compilations of `hj.step` or None).
    """
    import hj_reachability as hj
    import jax.numpy as jnp
    from flax import struct

    lim, dist = CarLimits(), Disturbance()

    @struct.dataclass
    class DiscAndInterval(hj.sets.BoundedSet):
        """xy disc of radius r times a heading interval [-p, p]."""

        r: float
        p: float

        def extreme_point(self, direction):
            xy = direction[:2] / jnp.maximum(jnp.linalg.norm(direction[:2]), 1e-12)
            return jnp.concatenate([self.r * xy, jnp.array([self.p]) * jnp.sign(direction[2:])])

        @property
        def bounding_box(self):
            return hj.sets.Box(
                -jnp.array([self.r, self.r, self.p]), jnp.array([self.r, self.r, self.p])
            )

        @property
        def ndim(self):
            return 3

    class Car(hj.ControlAndDisturbanceAffineDynamics):
        def __init__(self):
            super().__init__(
                "min",
                "max",
                hj.sets.Box(jnp.array([-lim.a_max, -lim.w_max]), jnp.array([lim.a_max, lim.w_max])),
                DiscAndInterval(dist.xy, dist.phi),
            )

        def open_loop_dynamics(self, s, t):
            return jnp.array([s[2] * jnp.cos(s[3]), s[2] * jnp.sin(s[3]), 0.0, 0.0])

        def control_jacobian(self, s, t):
            return jnp.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])

        def disturbance_jacobian(self, s, t):
            return jnp.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 0], [0, 0, 1.0]])

        def optimal_control_and_disturbance(self, s, t, grad):
            u, d = super().optimal_control_and_disturbance(s, t, grad)
            a = jnp.where(
                ((s[2] >= lim.v_max) & (u[0] > 0)) | ((s[2] <= 0.0) & (u[0] < 0)), 0.0, u[0]
            )
            return jnp.array([a, u[1]]), d

    grid = hj.Grid.from_lattice_parameters_and_boundary_conditions(
        hj.sets.Box(jnp.array([0.0, 0.0, 0.0, -np.pi]), jnp.array([10.0, 10.0, lim.v_max, np.pi])),
        shape,
        periodic_dims=3,
    )
    xs, ys = np.meshgrid(
        np.asarray(grid.coordinate_vectors[0]),
        np.asarray(grid.coordinate_vectors[1]),
        indexing="ij",
    )
    avoid = np.broadcast_to(-door_room_clearance(xs, ys)[:, :, None, None], shape)
    target = np.broadcast_to(
        (np.hypot(xs - goal[0], ys - goal[1]) - radius)[:, :, None, None], shape
    )
    settings = hj.SolverSettings.with_accuracy(
        "very_high",
        hamiltonian_postprocessor=hj.solver.backwards_reachable_tube,
        value_postprocessor=hj.solver.static_obstacle(jnp.asarray(avoid)),
    )
    car = Car()  # once: a new Car per call is a new static argument, hence a new compilation
    initial = jnp.maximum(jnp.asarray(target), jnp.asarray(avoid))
    cache_size = getattr(hj.step, "_cache_size", None)
    compiles_before = cache_size() if cache_size else None

    start = (
        time.perf_counter()
    )  # warm-up: trace + XLA compile + one step, same argument types as below
    hj.step(settings, car, grid, 0.0, initial, -dt, progress_bar=False).block_until_ready()
    first_call = time.perf_counter() - start

    start = time.perf_counter()
    values = initial
    ttr = np.where(np.asarray(values) <= 0, 0.0, np.inf)
    prev, t = np.asarray(values), 0.0
    while t < horizon - 1e-9:
        values = hj.step(settings, car, grid, -t, values, -(t + dt), progress_bar=False)
        now = np.asarray(values)
        cross = (prev > 0) & (now <= 0) & ~np.isfinite(ttr)
        ttr[cross] = t + dt * prev[cross] / (prev[cross] - now[cross])
        prev, t = now, t + dt
    solve = time.perf_counter() - start
    compiles = cache_size() - compiles_before if cache_size else None
    return ttr, solve, first_call, compiles


def bench_hj_door_room(shape):
    """Door room: this solver against hj_reachability on the same nodes."""
    goal, radius = (2.5, 2.5), 0.3
    grid = StateGrid((0.0, 0.0, 0.0, -np.pi), (10.0, 10.0, CarLimits().v_max, np.pi), shape)
    xs, ys = grid.xy_nodes()
    clearance = door_room_clearance(xs, ys)
    solve_ttr(grid, clearance > 0, goal, radius, clearance=clearance, max_iterations=1)  # compile
    mine, fastest, ours_seconds = repeated(
        lambda: solve_ttr(grid, clearance > 0, goal, radius, clearance=clearance)
    )
    horizon, dt = 25.0, 0.25
    ref, hj_seconds, first_call, compiles = hj_door_ttr(shape, goal, radius, horizon, dt)
    steps = int(round(horizon / dt))
    compile_seconds = max(first_call - hj_seconds / steps, 0.0)  # the first call also ran one step
    free = (clearance > 0)[:, :, None, None]
    ours, theirs = free & (mine.values < mine.cap), free & np.isfinite(ref)
    both = ours & theirs & (ref > 1.0)
    rel = np.where(both, (mine.values - ref) / np.where(both, ref, 1.0), np.nan)
    by_speed = " ".join(f"{np.nanmean(rel[:, :, k]):+.3f}" for k in range(shape[2]))
    flat = rel[both]
    print(
        f"door room {shape} ({grid.n_nodes:,} nodes): ours {ours_seconds:.2f} s (median of 3 "
        f"solves, fastest {fastest:.2f} s; {mine.stats['iterations']} iterations), "
        f"hj_reachability solve {hj_seconds:.1f} s "
        f"({steps} steps of {dt} s to a {horizon:.0f} s horizon, "
        f"{1e3 * hj_seconds / steps:.0f} ms a step), speed ratio {hj_seconds / ours_seconds:.0f}x\n"
        f"  hj_reachability compile {compile_seconds:.1f} s apart from the solve (first call "
        f"{first_call:.1f} s incl. one step; hj.step compiled "
        f"{'?' if compiles is None else compiles} time(s) in all)\n"
        f"  TTR relative difference over {both.sum()} states both reach (TTR > 1 s): "
        f"mean {flat.mean():+.3f}, mean abs {np.abs(flat).mean():.3f}, "
        f"worst {flat[np.argmax(np.abs(flat))]:+.3f}\n"
        f"  mean by speed (v = 0 .. v_max): {by_speed}\n"
        f"  reached by ours only: {(ours & ~theirs).sum()} (median clearance "
        f"""{
            np.median(np.broadcast_to(clearance[:, :, None, None], shape)[ours & ~theirs])
            if (ours & ~theirs).any()
            else 0:.2f} m), """
        f"by hj_reachability only: {(theirs & ~ours).sum()}"
    )


def hardware():
    """CPU model from /proc/cpuinfo and the core counts, for the top of the output."""
    model = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            model = next(
                (line.split(":", 1)[1].strip() for line in f if line.startswith("model name")),
                model,
            )
    except OSError:
        pass
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return (
        f"{model}, {os.cpu_count()} cores ({usable} usable by this process), {platform.machine()}, "
        f"Python {platform.python_version()}"
    )


def main():
    print(f"hardware: {hardware()}", flush=True)
    if "--hj-only" not in sys.argv:
        bench_ttr_window()
        bench_ttc_scaling()
    if "--skip-hj" in sys.argv:
        return
    try:
        import hj_reachability  # noqa: F401
    except ImportError:
        print(
            "hj_reachability comparison skipped: `import hj_reachability` failed "
            "(pip install jax hj-reachability)"
        )
        return
    for shape in ((41, 41, 7, 16), (61, 61, 9, 24)):
        if shape[0] > 41 and "--hj-large" not in sys.argv:
            print(
                "door room 61 x 61 x 9 x 24 skipped "
                "(about 4 min of hj_reachability; pass --hj-large)"
            )
            continue
        bench_hj_door_room(shape)


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"total {time.perf_counter() - t0:.1f} s")
