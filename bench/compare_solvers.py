"""This tree's TTR/TTC solver against another revision's, each in its own process, interleaved.

Run: .venv/bin/python bench/compare_solvers.py REV [door|paper|ttc ...] [--rounds N]
REV is any git revision (e.g. c0143ca, the solver before the worst case). It is checked out into
a temporary worktree; a worker process imports each tree's package and solves on request, and
the requests alternate, so both see the same minutes of a machine whose speed drifts (the minimum
and the median of each are printed). One process per tree: two versions of the same kernels
compiled in one process share their symbols' names, and one version's calls then ran the
other's code (both revisions timed the same, whichever compiled first). Both are timed as users
run them, from numba's kernel cache: a first process per tree compiles into it, and the timed
workers load from it (a kernel loaded from the cache ran up to 1.65x slower than the same kernel
freshly compiled while some of its helpers were calls).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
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


def serve(root: Path) -> None:
    """Worker: import the package under root, then answer each case name on stdin with the
    seconds of one solve of it (the first of each case compiles)."""
    sys.path[:0] = [str(root), str(HERE)]
    import pipelines.reachability as mod

    for line in sys.stdin:
        print(case(mod, line.strip())().stats["seconds"], flush=True)


class Worker:
    """A process solving with the package of one tree."""

    def __init__(self, root: Path):
        self.proc = subprocess.Popen(
            [sys.executable, __file__, "--serve", str(root)],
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
    if sys.argv[1:2] == ["--serve"]:
        return serve(Path(sys.argv[2]))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev")
    ap.add_argument("cases", nargs="*", default=["door", "paper", "ttc"])
    ap.add_argument("--rounds", type=int, default=4)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "tree"
        subprocess.run(
            ["git", "-C", str(HERE), "worktree", "add", "-q", "--detach", str(root), args.rev],
            check=True,
        )
        trees = {args.rev: root, "this tree": HERE.parent}
        for tree in trees.values():  # fill each tree's kernel cache
            w = Worker(tree)
            for name in args.cases:
                w.solve(name)
            w.close()
        workers = {k: Worker(tree) for k, tree in trees.items()}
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
                    f"{name}: {args.rev} {a.min():.2f} s (median {np.median(a):.2f}), this tree "
                    f"{b.min():.2f} s (median {np.median(b):.2f}): {b.min() / a.min():.2f}x, "
                    f"{args.rounds} interleaved rounds",
                    flush=True,
                )
        finally:
            for w in workers.values():
                w.close()
            subprocess.run(["git", "-C", str(HERE), "worktree", "remove", "--force", str(root)])


if __name__ == "__main__":
    main()
