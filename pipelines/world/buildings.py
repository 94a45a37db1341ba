"""Config entries -> Buildings: procedural plans, ROS maps or meshes, with a content fingerprint."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pipelines.config import check_name
from pipelines.world.occupancy import MapError, OccupancyMap
from pipelines.world.procedural import ProceduralSpec, procedural_map
from pipelines.world.rosmap import load_rosmap, read_metadata

if TYPE_CHECKING:  # trimesh (0.4 s to import) only where a mesh is loaded or drawn
    import trimesh

FINGERPRINT_VERSION = 1  # bump when a loader's output changes for the same inputs
SOURCES = ("procedural", "rosmap", "mesh")
MESH_OPTIONS = ("resolution", "band", "up_axis", "floor_z")
ENTRY_KEYS = {"procedural": ("name",), "rosmap": ("name",), "mesh": ("name",) + MESH_OPTIONS}


@dataclass(frozen=True, eq=False)
class Building:
    """A named building: its floor map, where it came from, room labels and mesh when known."""

    name: str
    map: OccupancyMap
    source: str  # 'procedural', 'rosmap' or 'mesh'
    rooms: np.ndarray | None = None
    mesh: trimesh.Scene | None = None

    def scene(self, seed: int = 0) -> trimesh.Scene:
        """The 3D scene to render: the mesh itself, or the map extruded into walls."""
        if self.mesh is not None:
            return self.mesh
        from pipelines.world.scene import extrude

        return extrude(self.map, self.rooms, seed)


def load_building(entry: dict, base_dir) -> Building:
    """Build the Building a config entry describes; relative paths are taken from `base_dir`.

    The name (the entry's `name`, procedural-<seed> or the file's stem) must be a safe name
    (pipelines.config.check_name): it becomes a folder name in the workspace. ConfigError if not.
    """
    kind = _kind(entry)
    name = entry.get("name")
    if name is not None and name != "":
        name = check_name(
            str(name) if isinstance(name, int) and not isinstance(name, bool) else name,
            f"building entry {entry!r}",
            "name",
        )
    if kind == "procedural":
        spec = procedural_spec(entry)
        name = check_name(name or f"procedural-{spec.seed}", f"building entry {entry!r}", "name")
        omap, rooms = procedural_map(spec, name)
        return Building(name, omap, kind, rooms=rooms)
    path = _path(entry[kind], base_dir, entry)
    name = check_name(name or path.stem, f"building entry {entry!r}", "name")
    if kind == "rosmap":
        omap = load_rosmap(path, name=name)
        return Building(omap.name, omap, kind)
    from pipelines.world.mesh import load_mesh_building

    omap, scene = load_mesh_building(path, name=name, **mesh_options(entry))
    return Building(omap.name, omap, kind, mesh=scene)


def mesh_options(entry: dict) -> dict:
    """The loader options of a mesh entry, checked; MapError naming the entry and the key."""
    from pipelines.world.mesh import UP_AXES

    def bad(key: str, expected: str):
        return MapError(f"building entry {entry!r}: {key}: expected {expected}, got {entry[key]!r}")

    options = {k: entry[k] for k in MESH_OPTIONS if k in entry}
    if "resolution" in options and not (
        _finite(options["resolution"]) and 0.005 <= options["resolution"] <= 1.0
    ):
        raise bad("resolution", "a cell size in [0.005, 1.0] m")
    if "band" in options:
        band = options["band"]
        if not (isinstance(band, (list, tuple)) and len(band) == 2 and all(map(_finite, band))):
            raise bad("band", "[low, high] heights in metres")
        if not band[0] < band[1]:
            raise bad("band", "[low, high] with low < high")
        options["band"] = (float(band[0]), float(band[1]))
    if "up_axis" in options and options["up_axis"] not in UP_AXES:
        raise bad("up_axis", f"one of {', '.join(UP_AXES)}")
    if "floor_z" in options and not (options["floor_z"] is None or _finite(options["floor_z"])):
        raise bad("floor_z", "a height in metres")
    return options


def _finite(value) -> bool:
    """True for a finite real number (not a bool) that a float holds."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond any float
        return False


def check_entry(entry) -> None:
    """MapError naming the entry unless it has one source, known keys and, when procedural, a
    valid spec (files and mesh options are checked where they are loaded)."""
    if _kind(entry) == "procedural":
        procedural_spec(entry)


def procedural_spec(entry: dict) -> ProceduralSpec:
    """The ProceduralSpec of a `{procedural: {...}}` entry; unknown fields are errors."""
    fields = entry["procedural"]
    if fields is None:
        fields = {}
    if not isinstance(fields, dict):
        raise MapError(f"building entry {entry!r}: procedural must be a mapping of spec fields")
    known = {f.name for f in dataclasses.fields(ProceduralSpec)}
    unknown = sorted(set(fields) - known)
    if unknown:
        raise MapError(
            f"building entry {entry!r}: unknown procedural field(s) {', '.join(unknown)}; "
            f"known: {', '.join(sorted(known))}"
        )
    try:
        return ProceduralSpec(**fields)
    except (TypeError, ValueError) as err:
        raise MapError(f"building entry {entry!r}: {err}") from None


def building_fingerprint(entry: dict, base_dir) -> str:
    """sha256 (hex) of the entry, resolved procedural spec and the bytes of the files it names."""
    kind = _kind(entry)
    digest = hashlib.sha256(f"reachnav-building-v{FINGERPRINT_VERSION}".encode())
    described = dict(entry)
    if kind == "procedural":
        described["procedural"] = dataclasses.asdict(procedural_spec(entry))
    if kind == "mesh":  # what an entry without up_axis means follows the loader
        from pipelines.world.mesh import default_up_axis

        described.setdefault("up_axis", default_up_axis(entry["mesh"]))
    digest.update(json.dumps(described, sort_keys=True, default=str).encode())
    if kind != "procedural":
        for path in _referenced_files(kind, _path(entry[kind], base_dir, entry)):
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def _kind(entry) -> str:
    """The entry's source key; MapError naming the entry for anything else."""
    if not isinstance(entry, dict):
        raise MapError(
            f"building entry {entry!r}: expected a mapping like {{procedural: {{seed: 0}}}}"
        )
    kinds = [k for k in SOURCES if k in entry]
    if len(kinds) != 1:
        raise MapError(f"building entry {entry!r}: expected exactly one of {', '.join(SOURCES)}")
    extra = sorted(set(entry) - {kinds[0], *ENTRY_KEYS[kinds[0]]}, key=str)
    if extra:
        allowed = ", ".join(ENTRY_KEYS[kinds[0]])
        shown = ", ".join(str(k) if str(k).isprintable() else repr(k) for k in extra)
        raise MapError(
            f"building entry {entry!r}: unknown key(s) {shown}; "
            f"a {kinds[0]} entry also takes: {allowed}"
        )
    return kinds[0]


def _path(value, base_dir, entry) -> Path:
    """A file path of an entry, resolved against base_dir, which must exist."""
    if not isinstance(value, (str, Path)):
        raise MapError(f"building entry {entry!r}: expected a file path, got {value!r}")
    path = Path(value).expanduser()
    path = path if path.is_absolute() else Path(base_dir) / path
    if not path.is_file():
        raise MapError(f"building entry {entry!r}: file {path} not found")
    return path


def _referenced_files(kind: str, path: Path) -> list[Path]:
    """The files whose bytes define the building: the YAML and its image, or the mesh."""
    if kind == "rosmap":
        return [path, read_metadata(path)["image"]]
    return [path]
