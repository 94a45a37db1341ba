"""This tree's TTR/TTC solver against another revision's, each in its own process, interleaved.

Run: .venv/bin/python bench/compare_solvers.py REV [door|paper|ttc ...] [--rounds N]
     [--sweep IT [--threads N]]
REV is any git revision (e.g. c0143ca, the solver before the worst case). It is checked out into
a temporary worktree; a worker process imports each tree's package and solves on request, and
the requests alternate, so both see the same minutes of a machine whose speed drifts (the minimum
and the median of each are printed). One process per tree: two versions of the same kernels
compiled in one process share their symbols' names, and one version's calls then ran the
other's code (both revisions timed the same, whichever compiled first). Both are timed as users
run them, from numba's kernel cache: a first process per tree compiles into it, and the timed
workers load from it (a kernel loaded from the cache ran up to 1.65x slower than the same kernel
freshly compiled while some of its helpers were calls).

--sweep IT times one sweep instead of a solve: iteration IT's, from a snapshot of its inputs taken
in a first solve (every array copied afresh before each timed run), on --threads numba threads.
Its minimum moves far less with the machine's speed than a whole solve's (round 14: two kernel
variants measured 1.05x and 1.12x a baseline in iteration 3, alike on the door room and the
paper window, where whole solves of the first against the baseline read 0.82x and 1.11x in two
runs).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def case(mod, name: str):
    """A solve of one case with a solver package (imported by serve)."""
    from bench_reachability import door_room_clearance, rooms

    from pipelines.dynamics import CarLimits

    if name == "door":  # the 41 x 41 x 7 x 16 door room of bench_reachability
        grid = mod.StateGrid(
            (0.0, 0.0, 0.0, -np.pi), (10.0, 10.0, CarLimits().v_max, np.pi), (41, 41, 7, 16)
        )
        clear = door_room_clearance(*grid.xy_nodes())
        return lambda: mod.solve_ttr(grid, clear > 0, (2.5, 2.5), 0.3, clearance=clear)
    side = 12.0 if name == "ttc" else 10.0
    grid = mod.StateGrid.window((0.0, 12.0), (0.0, side), 0.1)
    free = rooms(*grid.xy_nodes(), 12.0, side)
    if name == "ttc":  # TTC of 12 m x 12 m rooms
        return lambda: mod.solve_ttc(grid, free)
    return lambda: mod.solve_ttr(grid, free, (2.0, 2.0), 0.1)  # the paper's TTR window


def serve(root: Path, sweep: int | None, threads: int | None) -> None:
    """Worker: import the package under root, then answer each case name on stdin with the
    seconds of one solve of it, or of iteration `sweep`'s sweep (the first of each case
    compiles)."""
    sys.path[:0] = [str(root), str(HERE)]
    import numba

    import pipelines.reachability as mod

    if threads:
        numba.set_num_threads(threads)
    timers = {}
    for line in sys.stdin:
        name = line.strip()
        if name not in timers:
            solve = case(mod, name)
            timers[name] = solve_timer(solve) if sweep is None else sweep_timer(solve, sweep)
        print(timers[name](), flush=True)


def solve_timer(solve):
    """A function timing one solve (its own clock: the solver's stats)."""
    return lambda: solve().stats["seconds"]


def _fresh(args) -> list:
    """The arguments with every array copied (a sweep writes into its inputs)."""
    return [a.copy() if isinstance(a, np.ndarray) else a for a in args]


def sweep_timer(solve, iteration: int):
    """A function timing iteration `iteration`'s sweep of a solve, from its inputs captured in a
    first solve (which compiles)."""
    from pipelines.reachability import solvers

    kernels, captured, seen = solvers.kernels, [], [0]
    sweep = kernels.sweep

    def capture(*args):
        if seen[0] == iteration:
            captured.append(_fresh(args))
        seen[0] += 1
        return sweep(*args)

    kernels.sweep = capture
    try:
        solve()
    finally:
        kernels.sweep = sweep
    if not captured:
        raise SystemExit(f"--sweep {iteration}: the solve ended after {seen[0]} iterations")

    def timed() -> float:
        args = _fresh(captured[0])
        start = time.perf_counter()
        sweep(*args)
        return time.perf_counter() - start

    return timed


class Worker:
    """A process solving with the package of one tree."""

    def __init__(self, root: Path, options=()):
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--serve", str(root), *options],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )

    def solve(self, name: str) -> float:
        """Seconds of one solve of a case."""
        self.proc.stdin.write(name + "\n")
        self.proc.stdin.flush()
        return float(self.proc.stdout.readline())

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev")
    ap.add_argument("cases", nargs="*", default=["door", "paper", "ttc"])
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--sweep", type=int, help="time iteration SWEEP's sweep, not whole solves")
    ap.add_argument("--threads", type=int, help="numba threads (default: all cores)")
    if sys.argv[1:2] == ["--serve"]:
        opts = ap.parse_args(["-", *sys.argv[3:]])
        return serve(Path(sys.argv[2]), opts.sweep, opts.threads)
    args = ap.parse_args()
    options = [
        f"--{k}={v}" for k, v in (("sweep", args.sweep), ("threads", args.threads)) if v is not None
    ]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "tree"
        subprocess.run(
            ["git", "-C", str(HERE), "worktree", "add", "-q", "--detach", str(root), args.rev],
            check=True,
        )
        trees = {args.rev: root, "this tree": HERE.parent}
        for tree in trees.values():  # fill each tree's kernel cache
            w = Worker(tree, options)
            for name in args.cases:
                w.solve(name)
            w.close()
        workers = {k: Worker(tree, options) for k, tree in trees.items()}
        try:
            print(f"{args.rev}: {root}", flush=True)
            for name in args.cases:
                for w in workers.values():
                    w.solve(name)  # load the kernels
                times = {k: [] for k in workers}
                for r in range(args.rounds):
                    for k in list(workers)[:: 1 if r % 2 else -1]:
                        times[k].append(workers[k].solve(name))
                a, b = (np.array(times[k]) for k in workers)
                print(
                    f"{name}: {args.rev} {a.min():.3f} s (median {np.median(a):.3f}), this tree "
                    f"{b.min():.3f} s (median {np.median(b):.3f}): {b.min() / a.min():.2f}x, "
                    f"{args.rounds} interleaved rounds"
                    + (f", iteration {args.sweep}'s sweep" if args.sweep is not None else "")
                    + (f", {args.threads} thread(s)" if args.threads else ""),
                    flush=True,
                )
        finally:
            for w in workers.values():
                w.close()
            subprocess.run(["git", "-C", str(HERE), "worktree", "remove", "--force", str(root)])


if __name__ == "__main__":
    main()
