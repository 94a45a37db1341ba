"""`make bench`: run every bench/bench_*.py in turn, each in a new process printing its figures."""

import os
import platform
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def main() -> None:
    """Run the benchmarks named on the command line, or all of them."""
    here = Path(__file__).resolve().parent
    names = sys.argv[1:] or sorted(p.stem.removeprefix("bench_") for p in here.glob("bench_*.py"))
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}"
    )
    for name in names:
        print(f"\n== {name} ==", flush=True)
        # each in its own process: JAX's threads (reachability) and torch's fork (training) clash
        subprocess.run(
            [sys.executable, str(here / f"bench_{name}.py")],
            check=True,
            env={**os.environ, "PYTHONPATH": str(here.parent)},
        )


if __name__ == "__main__":
    main()
