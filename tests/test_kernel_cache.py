"""The kernel cache follows every module of the package, not only the kernel's own."""

import os
import subprocess
import sys
from pathlib import Path

from pipelines import kernel_cache

REPO = Path(__file__).resolve().parents[1]

USER = """
import numba
from toy.helper import value

@numba.njit(cache=True)
def get():
    return value()
"""


def _package(root: Path, value: int) -> None:
    """A package `toy` whose cached kernel (user.get) inlines a function of another module."""
    pkg = root / "toy"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text(
        "from pathlib import Path\n"
        "from pipelines.kernel_cache import use_source_keyed_cache\n"
        "use_source_keyed_cache(Path(__file__).parent)\n"
    )
    (pkg / "helper.py").write_text(
        f"import numba\n\n@numba.njit(inline='always')\ndef value():\n    return {value}\n"
    )
    (pkg / "user.py").write_text(USER)


def _run(root: Path) -> list[str]:
    """The kernel's value and its cache hits, in a fresh process."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = os.pathsep.join([str(root), str(REPO)])
    code = "import toy.user as u; print(u.get(), sum(u.get.stats.cache_hits.values()))"
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    return out.stdout.split()


def test_a_kernel_is_recompiled_when_a_module_it_inlines_changes(tmp_path):
    _package(tmp_path, 1)
    assert _run(tmp_path) == ["1", "0"]  # compiled and cached
    assert _run(tmp_path) == ["1", "1"]  # read back from the cache
    _package(tmp_path, 2)  # only helper.py changes: numba's own check sees user.py as is
    assert _run(tmp_path) == ["2", "0"]
    assert (tmp_path / "toy" / "__pycache__" / "kernels").is_dir()


def test_the_digest_names_every_module(tmp_path):
    _package(tmp_path, 1)
    before = kernel_cache.source_digest(tmp_path / "toy")
    (tmp_path / "toy" / "extra.py").write_text("")
    assert kernel_cache.source_digest(tmp_path / "toy") != before


def test_the_package_kernels_are_cached_under_the_digest():
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    code = "from pipelines.interpolation import quadrilinear as q; print(q._cache._cache_path)"
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, cwd=REPO, capture_output=True, text=True, check=True
    )
    assert kernel_cache.cache_dir() in Path(out.stdout.strip()).parents
