"""`make bench`: run every bench/bench_*.py in turn; each prints its own figures."""

import os
import platform
import runpy
import sys
from pathlib import Path

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def main() -> None:
    """Run the benchmarks named on the command line, or all of them."""
    here = Path(__file__).resolve().parent
    names = sys.argv[1:] or sorted(p.stem.removeprefix("bench_") for p in here.glob("bench_*.py"))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}")
    for name in names:
        print(f"\n== {name} ==", flush=True)
        runpy.run_path(str(here / f"bench_{name}.py"), run_name="__main__")


if __name__ == "__main__":
    main()
