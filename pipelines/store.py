"""The artifact store: `<workspace>/<stage>/<key>/`, manifests, atomic unit commits and a lock."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

MANIFEST = "manifest.json"
PARTIAL = ".partial"
LOCK = ".lock"
LOCKS = ".locks"
UNITS = "units"
TASKS = "tasks.json"
EPISODES = "episodes.jsonl"
METRICS = "metrics.json"
PICTURES = "pictures"
STAGES = ("compute-values", "generate", "train", "evaluate")


def ttc_unit(building: str) -> str:
    """The compute-values unit of a building's TTC map."""
    return f"ttc-{building}"


def ttr_unit(task: dict) -> str:
    """The compute-values unit of a task's TTR map: one per goal, shared by tasks of one goal_id."""
    return f"ttr-{task.get('goal_id') or task['task_id']}"


class StoreError(RuntimeError):
    """An artifact that cannot be read or written as asked."""


def canonical_json(data) -> str:
    """JSON with sorted keys and no whitespace: the same data always gives the same text."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)


def stage_key(stage: str, semantic: dict, upstream: dict[str, str], version: int) -> str:
    """Content hash of a stage's semantic config, its upstream keys and its format version."""
    blob = canonical_json({"stage": stage, "semantic": semantic, "upstream": upstream,
                           "version": version})
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def package_versions() -> dict[str, str]:
    """Versions of the packages that shape an artifact."""
    names = ("reachnav", "numpy", "scipy", "numba", "zarr", "torch", "trimesh", "pyrender")
    out = {}
    for name in names:
        with contextlib.suppress(metadata.PackageNotFoundError):
            out[name] = metadata.version(name)
    return out


def write_json_atomic(path: Path, data) -> None:
    """Write JSON through a temporary file and os.replace, so readers never see half a file."""
    tmp = path.with_name(path.name + PARTIAL)
    with open(tmp, "w") as fh:
        json.dump(data, fh, indent=1, sort_keys=True, default=str)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


@dataclass(frozen=True)
class Artifact:
    """One stage output: a folder whose `manifest.json`, written last, says it is done."""

    root: Path
    stage: str
    key: str
    version: int

    @property
    def path(self) -> Path:
        """The artifact folder."""
        return self.root / self.stage / self.key

    @property
    def manifest_path(self) -> Path:
        """Where the manifest lives."""
        return self.path / MANIFEST

    @property
    def done(self) -> bool:
        """True when the manifest exists (the stage finished)."""
        return self.manifest_path.is_file()

    def manifest(self) -> dict:
        """The manifest, checked for this artifact's format version."""
        if not self.done:
            raise StoreError(f"{self.path}: not finished (no {MANIFEST}); run `reachnav {self.stage}`")
        data = json.loads(self.manifest_path.read_text())
        if data.get("format_version") != self.version:
            raise StoreError(
                f"{self.manifest_path}: format version {data.get('format_version')}, this reachnav "
                f"reads {self.version}; rerun `reachnav {self.stage} --force`")
        return data

    def write_manifest(self, body: dict, config: dict, upstream: dict[str, str]) -> dict:
        """Finish the artifact: record version, config, packages and upstream keys, atomically."""
        data = {"stage": self.stage, "key": self.key, "format_version": self.version,
                "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "config": config, "upstream": upstream, "packages": package_versions(), **body}
        write_json_atomic(self.manifest_path, data)
        return data

    def unit_path(self, name: str) -> Path:
        """Final location of a work unit."""
        return self.path / UNITS / name

    def unit_done(self, name: str) -> bool:
        """True when a unit has been committed."""
        return self.unit_path(name).exists()

    @contextlib.contextmanager
    def unit(self, name: str) -> Iterator[Path]:
        """Yield a `.partial` path to write a unit into; rename it into place only on success."""
        final = self.unit_path(name)
        tmp = final.with_name(final.name + PARTIAL)
        remove_path(tmp)
        tmp.parent.mkdir(parents=True, exist_ok=True)
        try:
            yield tmp
        except BaseException:
            remove_path(tmp)
            raise
        if not tmp.exists():
            raise StoreError(f"unit {name}: nothing was written to {tmp}")
        os.replace(tmp, final)

    def clean_partials(self) -> int:
        """Delete leftovers of a killed run; returns how many were removed."""
        count = 0
        if self.path.exists():
            for leftover in self.path.rglob(f"*{PARTIAL}"):
                remove_path(leftover)
                count += 1
        return count

    def reset(self) -> None:
        """Forget everything (for --force)."""
        remove_path(self.path)

    @contextlib.contextmanager
    def lock(self, wait_s: float = 0.0) -> Iterator[None]:
        """Exclusive lock on this artifact across processes; fails clearly when another holds it."""
        lock_path = self.root / LOCKS / f"{self.stage}-{self.key}{LOCK}"
        lock_path.parent.mkdir(parents=True, exist_ok=True)
        with open(lock_path, "a+") as fh:
            deadline = time.monotonic() + wait_s
            while True:
                try:
                    fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() >= deadline:
                        raise StoreError(
                            f"{self.path}: another reachnav process is working on this artifact "
                            f"(lock {lock_path}); wait for it or stop it") from None
                    time.sleep(0.2)
            try:
                self.path.mkdir(parents=True, exist_ok=True)
                self.clean_partials()
                yield
            finally:
                fcntl.flock(fh, fcntl.LOCK_UN)


class Store:
    """A workspace of artifacts."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    def artifact(self, stage: str, semantic: dict, upstream: dict[str, str], version: int) -> Artifact:
        """The artifact for a stage's semantic config and upstream keys."""
        return Artifact(self.root, stage, stage_key(stage, semantic, upstream, version), version)

    def existing(self, stage: str) -> list[str]:
        """Keys of the artifact folders present for a stage."""
        folder = self.root / stage
        if not folder.is_dir():
            return []
        return sorted(p.name for p in folder.iterdir() if p.is_dir())

    def state(self, art: Artifact) -> str:
        """'done', 'partial' (started, not finished), 'stale' (only other configs' artifacts) or 'missing'."""
        if art.done:
            return "done"
        if art.path.exists():
            return "partial"
        return "stale" if self.existing(art.stage) else "missing"


def remove_path(path: Path) -> None:
    """Remove a file or folder if it exists."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        path.unlink()
