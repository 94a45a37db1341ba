"""numba's on-disk kernel cache, kept apart for each version of this package's source.

numba checks a cached kernel against its own module's file only, so a kernel that calls or
inlines a function from another module (ReachabilityCost's scoring inlines lattice.union_cell)
would go on running the old code after only that module changed: stale costs, silently. The
cache lives instead in a directory named after a digest of every module of the package.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
_SET: set[str] = set()  # the directories use_source_keyed_cache chose in this process


def source_digest(root: Path = PACKAGE) -> str:
    """A digest of the names and contents of every module under root."""
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()[:16]


def cache_dir(root: Path = PACKAGE) -> Path:
    """Where the kernels of this version of the package under root are cached."""
    return root / "__pycache__" / "kernels" / source_digest(root)


def use_source_keyed_cache(root: Path = PACKAGE) -> None:
    """Cache the kernels compiled from now on in cache_dir(root); a NUMBA_CACHE_DIR the user set
    stands (and with it numba's per-module check only).

    Before numba is imported this sets NUMBA_CACHE_DIR (so importing the package does not
    import numba, and worker processes inherit the same directory), after it numba's config.
    """
    if os.environ.get("NUMBA_CACHE_DIR", "") not in _SET | {""}:
        return
    path = str(cache_dir(root))
    _SET.add(path)
    if "numba" in sys.modules:
        sys.modules["numba"].config.CACHE_DIR = path
    else:
        os.environ["NUMBA_CACHE_DIR"] = path
