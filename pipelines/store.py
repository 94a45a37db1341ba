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

from pipelines.errors import ReachnavError

MANIFEST = "manifest.json"
PARTIAL = ".partial"
LOCK = ".lock"
LOCKS = ".locks"
UNITS = "units"
TASKS = "tasks.json"
EPISODES = "episodes.jsonl"
METRICS = "metrics.json"
VALUES = "values.zarr"  # a value map in a compute-values unit
MODEL_FILE = "model.pt"  # a trained network: weights and statistics, read with weights_only=True
TRAIN_METRICS = "metrics.jsonl"  # one line per training epoch
LOSS_PLOT = "loss_curve.png"
STAGES = ("compute-values", "generate", "train", "dagger", "evaluate")
MANIFEST_HEADER = ("stage", "key", "format_version", "config")  # every manifest has these


def ttc_unit(building: str) -> str:
    """The compute-values unit of a building's TTC map (StoreError for a name that is a path)."""
    return check_unit_name(f"ttc-{building}")


def ttr_unit(task: dict) -> str:
    """The compute-values unit of a task's TTR map: one per goal, shared by tasks of one goal_id."""
    return check_unit_name(f"ttr-{task.get('goal_id') or task['task_id']}")


def file_digest(path: Path, h=None) -> str:
    """sha256 (hex) of a file's bytes, read in 1 MiB blocks; or fed into the running hash h."""
    h = hashlib.sha256() if h is None else h
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class StoreError(ReachnavError, RuntimeError):
    """An artifact that cannot be read or written as asked."""


def check_unit_name(name: str) -> str:
    """A unit name is one path component: no separator, not '.', '..' or hidden; else StoreError."""
    if (
        not isinstance(name, str)
        or not name
        or name.startswith(".")
        or "/" in name
        or "\\" in name
        or os.sep in name
        or (os.altsep and os.altsep in name)
        or "\0" in name
        or ".." in name
    ):
        raise StoreError(
            f"unit name {name!r}: not a plain folder name (no separators, no '..', "
            "not starting with '.')"
        )
    return name


def inside(folder: Path, name: str) -> Path:
    """folder / name, checked to resolve (symlinks followed) inside folder; StoreError if not."""
    path = folder / name
    base = folder.resolve()
    if not path.resolve().is_relative_to(base):
        raise StoreError(f"{path}: resolves to {path.resolve()}, outside {base}")
    return path


def canonical_json(data) -> str:
    """JSON with sorted keys and no whitespace: the same data always gives the same text."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)


def stage_key(stage: str, semantic: dict, upstream: dict[str, str], version: int) -> str:
    """Content hash of a stage's semantic config, its upstream keys and its format version."""
    blob = canonical_json(
        {"stage": stage, "semantic": semantic, "upstream": upstream, "version": version}
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def package_versions() -> dict[str, str]:
    """Versions of the packages that shape an artifact."""
    names = ("reachnav", "numpy", "scipy", "numba", "zarr", "torch", "trimesh", "pyrender")
    out = {}
    for name in names:
        with contextlib.suppress(metadata.PackageNotFoundError):
            out[name] = metadata.version(name)
    return out


def provenance() -> dict:
    """The code revision (git, when the package runs from a checkout), Python and platform."""
    import platform
    import subprocess

    root = Path(__file__).resolve().parent.parent
    try:
        rev = (
            subprocess.run(
                ["git", "-C", str(root), "describe", "--always", "--dirty"],
                capture_output=True,
                text=True,
                timeout=10,
            ).stdout.strip()
            or None
        )
    except (OSError, subprocess.SubprocessError):
        rev = None
    return {
        "code_revision": rev,
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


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
        """True when the manifest exists and reads as a JSON object (the stage finished).

        A truncated or otherwise invalid manifest is damage, not completion: see `damage`.
        """
        return self._read_manifest()[0] is not None

    @property
    def damage(self) -> str | None:
        """Why the existing manifest cannot be read (e.g. truncated); None when intact or absent."""
        return self._read_manifest()[1]

    def _read_manifest(self) -> tuple[dict | None, str | None]:
        """(manifest, None), (None, why it is damaged) or (None, None) when there is none."""
        path = self.manifest_path
        try:
            text = path.read_text()
        except FileNotFoundError:
            return None, None
        except (OSError, UnicodeDecodeError) as err:
            return None, f"{path}: damaged manifest, unreadable ({err})"
        try:
            data = json.loads(text)
        except ValueError as err:
            return None, f"{path}: damaged manifest, not valid JSON ({err})"
        if not isinstance(data, dict):
            return None, f"{path}: damaged manifest, expected a JSON object"
        missing = self._incomplete(data)
        if missing:
            return None, f"{path}: damaged manifest, {missing}"
        return data, None

    def _incomplete(self, data: dict) -> str | None:
        """What a parsed manifest lacks (its header, this artifact's stage and key, a digest per
        unit and file), or None when it is complete."""
        absent = [k for k in MANIFEST_HEADER if k not in data]
        if absent:
            return f"incomplete (no {', '.join(absent)})"
        if (data["stage"], data["key"]) != (self.stage, self.key):
            return f"of another artifact ({data['stage']}/{data['key']})"
        units, files = data.get("units") or {}, data.get("files") or {}
        if not isinstance(units, dict) or not all(
            isinstance(u, dict) and isinstance(u.get("digest"), str) for u in units.values()
        ):
            return "its units have no digests"
        if not isinstance(files, dict) or not all(isinstance(d, str) for d in files.values()):
            return "its files have no digests"
        return None

    def manifest(self) -> dict:
        """The manifest, checked to be intact and of this artifact's format version."""
        data, damage = self._read_manifest()
        if damage:
            raise StoreError(f"{damage}; rerun `reachnav {self.stage}` to redo it")
        if data is None:
            raise StoreError(
                f"{self.path}: not finished (no {MANIFEST}); run `reachnav {self.stage}`"
            )
        if data.get("format_version") != self.version:
            raise StoreError(
                f"{self.manifest_path}: format version {data.get('format_version')}, this reachnav "
                f"reads {self.version}; rerun `reachnav {self.stage} --force`"
            )
        return data

    def write_manifest(self, body: dict, config: dict, upstream: dict[str, Artifact]) -> dict:
        """Finish the artifact: record version, config, packages and the upstream artifacts it
        read (their keys and content digests), atomically."""
        data = {
            "stage": self.stage,
            "key": self.key,
            "format_version": self.version,
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "config": config,
            "upstream": {name: art.key for name, art in upstream.items()},
            "upstream_content": {name: art.content_digest() for name, art in upstream.items()},
            "packages": package_versions(),
            "provenance": provenance(),
            **body,
        }
        write_json_atomic(self.manifest_path, data)
        return data

    def content_digest(self) -> str:
        """sha256 over the digests the manifest records for its units and files: what a
        downstream artifact read (a redone unit with other bytes changes it)."""
        m = self.manifest()
        recorded = {
            "units": {n: u.get("digest") for n, u in m.get("units", {}).items()},
            "files": m.get("files", {}),
        }
        return hashlib.sha256(json.dumps(recorded, sort_keys=True).encode()).hexdigest()

    def changed_upstream(self, upstream: dict[str, Artifact]) -> list[str]:
        """The finished upstream artifacts whose content differs from what this one read."""
        read = self.manifest().get("upstream_content", {})
        return [
            n for n, a in upstream.items() if n in read and a.done and read[n] != a.content_digest()
        ]

    def unit_path(self, name: str) -> Path:
        """Final location of a work unit, checked to be one folder inside this artifact's units/."""
        return inside(self.path / UNITS, check_unit_name(name))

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
                            f"(lock {lock_path}); wait for it or stop it"
                        ) from None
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

    def artifact(
        self, stage: str, semantic: dict, upstream: dict[str, str], version: int
    ) -> Artifact:
        """The artifact for a stage's semantic config and upstream keys."""
        return Artifact(self.root, stage, stage_key(stage, semantic, upstream, version), version)

    def existing(self, stage: str) -> list[str]:
        """Keys of the artifact folders present for a stage."""
        folder = self.root / stage
        if not folder.is_dir():
            return []
        return sorted(p.name for p in folder.iterdir() if p.is_dir())

    def state(self, art: Artifact) -> str:
        """'done', 'damaged' (a manifest that cannot be read), 'partial' (started, not finished),
        'stale' (only other configs' artifacts) or 'missing'."""
        if art.done:
            return "done"
        if art.damage:
            return "damaged"
        if art.path.exists():
            return "partial"
        return "stale" if self.existing(art.stage) else "missing"


def remove_path(path: Path) -> None:
    """Remove a file or folder if it exists."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        path.unlink()
