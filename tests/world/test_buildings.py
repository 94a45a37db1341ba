"""Config entries -> Buildings, their scenes, and content fingerprints."""

import shutil
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import trimesh

from pipelines.world.buildings import Building, building_fingerprint, load_building
from pipelines.world.occupancy import MapError

REPO = Path(__file__).resolve().parents[2]
DATA = REPO / "tests" / "data"  # maps/: the ROS navigation stack's real maps


@pytest.fixture
def depot_copy(tmp_path):
    for name in ("depot.yaml", "depot.pgm"):
        shutil.copy(DATA / "maps" / name, tmp_path / name)
    return tmp_path


@pytest.fixture
def box_mesh(tmp_path):
    """A 4 x 3 m room of four 2 m walls, saved as GLB under tmp_path/meshes."""
    sizes = [(4, 0.2, 2), (4, 0.2, 2), (0.2, 3, 2), (0.2, 3, 2)]
    centres = [(2, 0.1, 1), (2, 2.9, 1), (0.1, 1.5, 1), (3.9, 1.5, 1)]
    walls = [trimesh.creation.box(extents=s) for s in sizes]
    for wall, centre in zip(walls, centres):
        wall.apply_translation(np.add(centre, (0.012, 0.012, 0)))
    path = tmp_path / "meshes" / "box_room.glb"
    path.parent.mkdir()
    room = trimesh.util.concatenate(walls)
    room.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    room.export(path)  # y-up, as glTF defines
    return path


def test_procedural_entry():
    b = load_building({"procedural": {"seed": 3, "width_m": 8.0, "height_m": 6.0}}, ".")
    assert isinstance(b, Building)
    assert b.name == "procedural-3" and b.source == "procedural" and b.mesh is None
    assert b.map.extent == (0.0, 8.0, 0.0, 6.0) and b.map.name == "procedural-3"
    assert b.rooms.shape == b.map.shape and b.rooms.min() == -1


def test_named_procedural_entry_with_defaults():
    b = load_building({"procedural": None, "name": "home"}, ".")
    assert b.name == "home" and b.map.name == "home" and b.map.shape == (200, 240)


def test_rosmap_entry_relative_to_base_dir():
    b = load_building({"rosmap": "maps/tb3_sandbox.yaml"}, DATA)
    assert b.name == "tb3_sandbox" and b.source == "rosmap" and b.rooms is None
    assert b.map.unknown.any() and b.map.resolution == 0.05


def test_mesh_entry_with_options_and_its_scene(box_mesh):
    entry = {"mesh": "meshes/box_room.glb", "resolution": 0.1, "band": [0.2, 1.0], "name": "box"}
    b = load_building(entry, box_mesh.parent.parent)
    assert b.name == "box" and b.source == "mesh" and b.map.resolution == 0.1
    assert isinstance(b.mesh, trimesh.Scene) and b.scene(seed=5) is b.mesh
    assert b.map.is_free(np.array([[2.0, 1.5]]))[0]


def test_scene_extrudes_the_map_when_there_is_no_mesh(monkeypatch):
    calls = []
    fake = types.ModuleType("pipelines.world.scene")
    fake.extrude = lambda omap, rooms, seed: calls.append((omap, rooms, seed)) or "extruded"
    monkeypatch.setitem(sys.modules, "pipelines.world.scene", fake)
    b = load_building({"procedural": {"seed": 1}}, ".")
    assert b.scene(seed=4) == "extruded"
    assert calls[0][0] is b.map and calls[0][1] is b.rooms and calls[0][2] == 4


@pytest.mark.parametrize(
    "entry, message",
    [
        ({"procedural": {"seed": 1}, "colour": "red"}, "unknown key.*colour"),
        ({"procedural": {"seed": 1, "rooms": 4}}, "unknown procedural field.*rooms"),
        ({"procedural": {"seed": 1}, "rosmap": "x.yaml"}, "exactly one of"),
        ({"name": "nothing"}, "exactly one of"),
        ({"rosmap": "maps/nowhere.yaml"}, "nowhere.yaml not found"),
        ({"rosmap": 42}, "expected a file path"),
        ({"mesh": "x.glb", "seed": 3}, "unknown key.*seed"),
        ({"procedural": {"door_width_m": [0.1, 0.2]}}, "door_width_m"),
        ("procedural", "expected a mapping"),
    ],
)
def test_bad_entries_name_the_entry(entry, message):
    with pytest.raises(MapError, match=message) as err:
        load_building(entry, DATA)
    assert "building entry" in str(err.value)


def test_fingerprint_is_stable_and_resolves_defaults():
    a = building_fingerprint({"procedural": {"seed": 3}}, ".")
    assert a == building_fingerprint({"procedural": {"seed": 3}}, "/elsewhere")
    assert a == building_fingerprint({"procedural": {"seed": 3, "width_m": 12.0}}, ".")
    assert a != building_fingerprint({"procedural": {"seed": 4}}, ".")
    assert a != building_fingerprint({"procedural": {"seed": 3}, "name": "other"}, ".")
    assert len(a) == 64 and int(a, 16) >= 0


def test_fingerprint_follows_file_bytes(depot_copy):
    entry = {"rosmap": "depot.yaml"}
    before = building_fingerprint(entry, depot_copy)
    assert before == building_fingerprint(entry, depot_copy)
    image = depot_copy / "depot.pgm"
    data = bytearray(image.read_bytes())
    data[-1] ^= 0xFF  # one pixel of the image, not the YAML
    image.write_bytes(bytes(data))
    assert building_fingerprint(entry, depot_copy) != before


def test_fingerprint_of_a_mesh(box_mesh):
    entry = {"mesh": str(box_mesh)}
    before = building_fingerprint(entry, "/")
    box_mesh.write_bytes(box_mesh.read_bytes() + b"\0")
    assert building_fingerprint(entry, "/") != before


@pytest.mark.parametrize(
    "entry",
    [
        {"procedural": {"seed": 1}, "name": "../../../../x"},
        {"procedural": {"seed": 1}, "name": "a/b"},
        {"procedural": {"seed": 1}, "name": ".."},
        {"procedural": {"seed": 1}, "name": ".hidden"},
    ],
)
def test_building_names_that_are_paths_are_refused(entry):
    from pipelines.config import ConfigError

    with pytest.raises(ConfigError, match="name: .* is not a valid name") as err:
        load_building(entry, DATA)
    assert repr(entry["name"]) in str(err.value) and "building entry" in str(err.value)


def test_a_rosmap_named_by_an_unsafe_file_stem_is_refused(tmp_path):
    from pipelines.config import ConfigError

    for name in ("depot.yaml", "depot.pgm"):
        shutil.copy(DATA / "maps" / name, tmp_path / name)
    (tmp_path / "..depot.yaml").write_text((tmp_path / "depot.yaml").read_text())
    with pytest.raises(ConfigError, match="'..depot' is not a valid name"):
        load_building({"rosmap": "..depot.yaml"}, tmp_path)
    assert load_building({"rosmap": "..depot.yaml", "name": "depot2"}, tmp_path).name == "depot2"
