"""This tree's TTR/TTC solver against another revision's, interleaved in one process.

Run: .venv/bin/python bench/compare_solvers.py REV [door|paper|ttc ...] [--rounds N]
REV is any git revision (e.g. c0143ca, the solver before the worst case). Its package is checked
out into a temporary worktree and imported beside this one; the solves alternate, so both see the
same minutes of a machine whose speed drifts (the minimum and the median of each are printed).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_reachability import door_room_clearance, rooms  # noqa: E402

import pipelines.reachability as ours  # noqa: E402
from pipelines.dynamics import CarLimits  # noqa: E402


def import_beside(root: Path):
    """`pipelines.reachability` from another checkout, imported without replacing this one's."""
    own = {k: m for k, m in sys.modules.items() if k == "pipelines" or k.startswith("pipelines.")}
    for k in own:
        del sys.modules[k]
    sys.path.insert(0, str(root))
    try:
        import pipelines.reachability as theirs
    finally:
        sys.path.remove(str(root))
        for k in [k for k in sys.modules if k == "pipelines" or k.startswith("pipelines.")]:
            del sys.modules[k]
        sys.modules.update(own)
    return theirs


def case(mod, name: str):
    """A solve of one case with a solver package."""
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


def main() -> None:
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
        try:
            theirs = import_beside(root)
            print(f"{args.rev}: {Path(theirs.__file__).parent}", flush=True)
            for name in args.cases:
                solves = {args.rev: case(theirs, name), "this tree": case(ours, name)}
                for f in solves.values():
                    f()  # compile
                times = {k: [] for k in solves}
                for r in range(args.rounds):
                    for k in list(solves)[:: 1 if r % 2 else -1]:
                        times[k].append(solves[k]().stats["seconds"])
                a, b = (np.array(times[k]) for k in solves)
                print(
                    f"{name}: {args.rev} {a.min():.2f} s (median {np.median(a):.2f}), this tree "
                    f"{b.min():.2f} s (median {np.median(b):.2f}): {b.min() / a.min():.2f}x, "
                    f"{args.rounds} interleaved rounds",
                    flush=True,
                )
        finally:
            subprocess.run(["git", "-C", str(HERE), "worktree", "remove", "--force", str(root)])


if __name__ == "__main__":
    main()
