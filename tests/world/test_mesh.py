"""Mesh buildings: synthetic rooms saved as OBJ/PLY/GLB, rasterised in the height band."""

import numpy as np
import pytest
import trimesh
from scipy import ndimage

from pipelines.world.mesh import load_mesh_building
from pipelines.world.occupancy import MapError

# Every face sits 12 mm off the 5 cm cell boundaries, so it has one unambiguous cell.
O = 0.012  # noqa: E741 (the offset reads as a coordinate in the vertex tables below)


def box(lo, hi):
    """An axis-aligned box; x and y are shifted by O."""
    lo, hi = np.asarray(lo, float) + [O, O, 0], np.asarray(hi, float) + [O, O, 0]
    return trimesh.creation.box(
        extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2)
    )


def two_rooms() -> trimesh.Trimesh:
    """Floor, 2.5 m walls around 6 x 4 m, an inner wall at x = 3 with a 1 m door, furniture."""
    x1, y1, h, w = 6.0, 4.0, 2.5, 0.2
    parts = [
        box((0, 0, -0.02), (x1, y1, 0.0)),
        box((0, 0, 0), (x1, w, h)),
        box((0, y1 - w, 0), (x1, y1, h)),
        box((0, 0, 0), (w, y1, h)),
        box((x1 - w, 0, 0), (x1, y1, h)),
        box((2.9, 0, 0), (3.1, 1.5, h)),
        box((2.9, 2.5, 0), (3.1, y1, h)),  # door y 1.5 - 2.5
        box((1.0, 1.5, 0.72), (2.0, 2.3, 0.76)),  # table top
        box((4.2, 1.0, 0), (4.8, 1.4, 1.0)),  # solid cabinet
        box((4.2, 3.0, 1.5), (5.2, 3.5, 1.8)),  # shelf above the band
        box((4.2, 2.0, 0), (4.6, 2.4, 0.06)),  # mat below the band
    ]
    parts += [box((x, y, 0), (x + 0.05, y + 0.05, 0.72)) for x in (1.0, 1.95) for y in (1.5, 2.25)]
    return trimesh.util.concatenate(parts)


def y_up(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The mesh with +y up (x stays, z becomes -y), as glTF files store it."""
    out = mesh.copy()
    out.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    return out


@pytest.fixture(scope="module")
def room_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("meshes")
    mesh = two_rooms()
    paths = {}
    for ext in ("obj", "ply"):
        paths[ext] = folder / f"rooms.{ext}"
        mesh.export(paths[ext])
    paths["z_up_glb"] = folder / "rooms_z_up.glb"  # not glTF's convention: needs up_axis: z
    mesh.export(paths["z_up_glb"])
    paths["glb"] = folder / "rooms.glb"  # y-up, as glTF defines
    y_up(mesh).export(paths["glb"])
    paths["y_up_obj"] = folder / "rooms_y_up.obj"
    y_up(mesh).export(paths["y_up_obj"])
    raised = mesh.copy()
    raised.apply_translation([0, 0, 3.0])
    paths["raised"] = folder / "raised.ply"
    raised.export(paths["raised"])
    return paths


@pytest.fixture(scope="module")
def rooms(room_files):
    return load_mesh_building(room_files["ply"])


def occ_at(omap, x, y):
    iy, ix = omap.to_cell(np.array([x, y]))
    return omap.occupied[iy, ix]


def test_walls_and_furniture_in_the_band_are_occupied(rooms):
    omap, _ = rooms
    assert omap.resolution == 0.05 and omap.name == "rooms"
    for x, y in [
        (0.1, 2.0),
        (5.9, 2.0),
        (3.0, 0.8),
        (3.0, 3.5),
        (2.0, 0.1),
        (1.5, 1.9),
        (1.03, 1.53),
    ]:
        assert occ_at(omap, x, y), (x, y)  # walls, inner wall, table top, table leg
    for x, y in [(3.0, 2.0), (4.4, 3.2), (4.4, 2.2), (0.8, 1.0), (5.5, 3.5)]:
        assert not occ_at(omap, x, y), (x, y)  # door, under the shelf, on the mat, open floor


def test_solid_objects_are_filled(rooms):
    omap, _ = rooms
    for x, y in [(4.51, 1.21), (4.3, 1.1), (3.01, 0.5), (0.12, 3.0)]:
        assert occ_at(omap, x, y), (x, y)  # inside the cabinet and inside thick walls


def test_free_space_joins_both_rooms_through_the_door(rooms):
    omap, _ = rooms
    labels, _ = ndimage.label(omap.free)
    left, right = (omap.to_cell(np.array(p)) for p in [(1.0, 3.2), (5.0, 3.2)])
    assert labels[left] > 0 and labels[left] == labels[right]
    assert omap.is_free(np.array([[3.0, 2.0]]))[0]


def test_outside_the_footprint_is_unknown(rooms):
    omap, _ = rooms
    x0, x1, y0, y1 = omap.extent
    assert x0 < O and x1 > 6 + O and y0 < O and y1 > 4 + O
    assert omap.unknown[0].all() and omap.unknown[:, -1].all()
    assert not omap.unknown[omap.to_cell(np.array([1.0, 1.0]))]
    assert not (omap.unknown & omap.occupied).any()


@pytest.mark.parametrize(
    "kind, up_axis",
    [("obj", None), ("glb", None), ("y_up_obj", "y"), ("z_up_glb", "z"), ("raised", None)],
)
def test_formats_axes_and_floor_give_the_same_map(room_files, rooms, kind, up_axis):
    omap, scene = load_mesh_building(room_files[kind], up_axis=up_axis)
    assert np.array_equal(omap.occupied, rooms[0].occupied)
    assert np.array_equal(omap.unknown, rooms[0].unknown)
    assert np.allclose(omap.origin, rooms[0].origin)
    assert np.allclose(scene.bounds[:, 2], [0.0, 2.52])  # z up, floor at 0
    assert np.allclose(scene.bounds[:, :2], [[O, O], [6 + O, 4 + O]])


@pytest.mark.parametrize("kind, read_as, fix", [("z_up_glb", "y", "z"), ("y_up_obj", "z", "y")])
def test_a_mesh_read_on_its_side_names_up_axis(room_files, kind, read_as, fix):
    with pytest.raises(MapError, match=rf"read {read_as}-up .* a side view; set up_axis: {fix}"):
        load_mesh_building(room_files[kind])


def test_given_floor_and_band(room_files):
    # floor at the raised mesh's walking surface (3.0 + 0.02 slab): the mat (6 cm) stays out
    omap, _ = load_mesh_building(room_files["raised"], floor_z=3.02, band=(0.05, 1.6))
    assert not occ_at(omap, 4.4, 2.2)
    assert occ_at(omap, 4.4, 3.2)  # the shelf is now inside the band
    coarse, _ = load_mesh_building(room_files["ply"], resolution=0.1)
    assert coarse.resolution == 0.1 and occ_at(coarse, 0.1, 2.0)


def test_mesh_without_faces_in_the_band(tmp_path):
    path = tmp_path / "flat.obj"
    box((0, 0, -0.02), (3, 3, 0)).export(path)
    with pytest.raises(MapError, match=r"flat\.obj: no geometry between 0.1 and 1.1 m"):
        load_mesh_building(path)


@pytest.mark.parametrize("name", ["junk.obj", "junk.ply", "junk.glb"])
def test_unreadable_file(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(b"\x00\x01 this is not a mesh \xff" * 10)
    with pytest.raises(MapError, match=name.replace(".", r"\.")):
        load_mesh_building(path)


def test_missing_file_and_bad_axis(tmp_path, room_files):
    with pytest.raises(MapError, match="mesh file not found"):
        load_mesh_building(tmp_path / "none.glb")
    with pytest.raises(MapError, match="up_axis"):
        load_mesh_building(room_files["ply"], up_axis="x")
