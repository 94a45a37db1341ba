"""Renderer: its pose matches CameraSpec's geometry; depth, wall/floor split, reuse and caching."""

import numpy as np
import pytest
import trimesh

from pipelines.world.camera import (
    FrameMemo,
    Renderer,
    camera_pose,
    clear_renderers,
    renderer_for,
)
from pipelines.world.camera_model import CameraSpec
from pipelines.world.occupancy import OccupancyMap
from pipelines.world.scene import extrude, quads_mesh

RES = 0.05
ORIGIN = (-3.0, 2.0)
SPEC = CameraSpec()
RED = np.array([255, 0, 0], np.uint8)


def box_room(nx=200, ny=200):
    """A 10 x 10 m room with 0.1 m walls, origin ORIGIN."""
    g = np.zeros((ny, nx), bool)
    g[:2] = g[-2:] = g[:, :2] = g[:, -2:] = True
    return OccupancyMap(g, RES, origin=ORIGIN)


def robot_to_world(pose, xy):
    x, y, phi = pose
    c, s = np.cos(phi), np.sin(phi)
    return np.array([x + c * xy[0] - s * xy[1], y + s * xy[0] + c * xy[1]])


def pixel_grid(spec):
    v, u = np.mgrid[0 : spec.height, 0 : spec.width] + 0.5
    return u, v


@pytest.fixture(scope="module")
def room():
    return box_room()


POSES = [(2.0, 7.0, 0.0), (1.0, 5.0, 2.1), (0.5, 8.5, -1.2)]
MARKERS = [(1.2, 0.4), (2.0, -0.6), (0.9, 0.0)]


@pytest.mark.parametrize("pose,marker", list(zip(POSES, MARKERS)))
def test_floor_marker_lands_where_floor_to_pixel_says(room, pose, marker):
    half = 0.1
    centre = robot_to_world(pose, marker)
    scene = extrude(room, seed=0)
    lo, hi = centre - half, centre + half
    marker_mesh = quads_mesh(lo[None], hi[None], RED[None])
    marker_mesh.apply_translation((0, 0, 1e-3))
    scene.add_geometry(marker_mesh, geom_name="marker")
    with Renderer(scene, SPEC, lit=False) as renderer:
        image = renderer.render(*pose).astype(int)
    seen = (image[..., 0] > 200) & (image[..., 1] < 60) & (image[..., 2] < 60)
    # Independent reference: pixels whose centre ray hits the floor inside the marker square.
    u, v = pixel_grid(SPEC)
    floor = SPEC.pixel_to_floor(u.ravel(), v.ravel())
    world = np.array([robot_to_world(pose, p) for p in floor])
    expected = (np.abs(world - centre).max(axis=1) < half).reshape(u.shape)
    assert seen.sum() > 20
    assert abs(seen.sum() - expected.sum()) <= 0.2 * expected.sum()
    vs, us = np.nonzero(seen)
    uv = SPEC.floor_to_pixel(np.array([marker]))[0]
    assert np.hypot(us.mean() + 0.5 - uv[0], vs.mean() + 0.5 - uv[1]) < 0.7


def test_depth_matches_the_floor_geometry(room):
    pose = (1.0, 6.0, 0.3)
    with Renderer(extrude(room), SPEC) as renderer:
        depth = renderer.render_depth(*pose)
    u, v = pixel_grid(SPEC)
    floor = SPEC.pixel_to_floor(u.ravel(), v.ravel())
    t = np.radians(SPEC.tilt_deg)
    z_depth = floor[:, 0] * np.cos(t) + SPEC.height_m * np.sin(t)  # (x, y, -h) . forward axis
    world = np.array([robot_to_world(pose, p) for p in floor])
    on_floor = room.is_free(world) & (room.distance_to_obstacles(world) > 0.3)
    assert on_floor.sum() > 0.3 * u.size
    err = np.abs(depth.ravel()[on_floor] - z_depth[on_floor])
    assert np.all(err < 0.01 * z_depth[on_floor] + 2e-3)


def boundary_row(distance_m, spec):
    """Image row (pixel coordinate) where a wall face `distance_m` ahead meets the floor."""
    angle = np.arctan2(spec.height_m, distance_m) - np.radians(spec.tilt_deg)
    return spec.height / 2.0 + spec.focal_px * np.tan(angle)


@pytest.mark.parametrize("phi,distance", [(0.0, 1.5), (np.pi / 2, 1.5), (np.pi, 2.2)])
def test_facing_a_wall_shows_wall_above_and_floor_below_the_analytic_row(room, phi, distance):
    scene = extrude(room, seed=1)
    scene.geometry["walls"].visual.face_colors = [200, 40, 40, 255]
    scene.geometry["floor"].visual.face_colors = [40, 40, 200, 255]
    x0, x1, y0, y1 = room.extent
    inner = 2 * RES  # wall thickness
    centre = np.array([0.5 * (x0 + x1), 0.5 * (y0 + y1)])
    face = {
        0.0: (x1 - inner, centre[1]),
        np.pi / 2: (centre[0], y1 - inner),
        np.pi: (x0 + inner, centre[1]),
    }[phi]
    heading = np.array([np.cos(phi), np.sin(phi)])
    x, y = np.asarray(face) - distance * heading
    with Renderer(scene, SPEC) as renderer:
        image = renderer.render(x, y, phi).astype(int)
    row = boundary_row(distance, SPEC)
    assert 2 < row < SPEC.height - 2
    redder = image[..., 0] > image[..., 2] + 40
    bluer = image[..., 2] > image[..., 0] + 40
    centres = np.arange(SPEC.height) + 0.5
    assert redder[centres < row - 1.0].all()
    assert bluer[centres > row + 1.0].all()
    assert redder[centres < row - 1.0].shape[0] > 10 and bluer[centres > row + 1.0].shape[0] > 10
    # Lighting scales the surface colour without washing it out: hue and saturation survive.
    wall = image[: int(row) - 2].reshape(-1, 3).mean(axis=0)
    np.testing.assert_allclose(wall / wall[0], [1.0, 0.2, 0.2], atol=0.03)
    assert 0.6 * 200 < wall[0] <= 200


def test_render_moves_only_the_camera(room):
    with Renderer(extrude(room), SPEC, depth=True) as renderer:
        rgb_a, depth_a = renderer.render(2.0, 7.0, 0.5)
        nodes = len(renderer._scene.nodes)
        rgb_b, _ = renderer.render(1.0, 4.0, -2.0)
        rgb_c, depth_c = renderer.render(2.0, 7.0, 0.5)
        assert len(renderer._scene.nodes) == nodes
    assert rgb_a.shape == (SPEC.height, SPEC.width, 3) and rgb_a.dtype == np.uint8
    assert depth_a.dtype == np.float32
    assert not np.array_equal(rgb_a, rgb_b)
    np.testing.assert_array_equal(rgb_a, rgb_c)
    np.testing.assert_array_equal(depth_a, depth_c)


def test_camera_pose_matches_the_spec_axes():
    spec = CameraSpec(tilt_deg=30.0)
    pose = camera_pose(spec, 1.0, 2.0, np.pi / 2)
    # Optical axis (-z of the GL camera) = the spec's forward ray at the image centre,
    # rotated by phi.
    forward = spec.pixel_rays(np.array([spec.width / 2]), np.array([spec.height / 2]))[0]
    np.testing.assert_allclose(-pose[:3, 2], [-forward[1], forward[0], forward[2]], atol=1e-12)
    np.testing.assert_allclose(pose[:3, 3], [1.0, 2.0, spec.height_m])
    np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-12)


def test_small_images_and_other_specs(room):
    spec = CameraSpec(width=64, height=48, fov_deg=60.0, tilt_deg=20.0, height_m=1.0)
    with Renderer(extrude(room), spec) as renderer:
        assert renderer.render(2.0, 7.0, 0.0).shape == (48, 64, 3)
        assert renderer.render_depth(2.0, 7.0, 0.0).shape == (48, 64)


def test_renderer_for_builds_once_per_key(room):
    calls = []

    def factory():
        calls.append(1)
        return extrude(room)

    try:
        a = renderer_for("room", factory, SPEC)
        b = renderer_for("room", factory, SPEC)
        c = renderer_for("other", factory, SPEC)
        assert a is b and a is not c and len(calls) == 2
    finally:
        clear_renderers()


def test_frame_memo_draws_each_pose_once_and_returns_the_renderers_frames(room):
    with Renderer(extrude(room), SPEC) as renderer:
        drawn = []
        draw = renderer.render
        renderer.render = lambda *pose: drawn.append(pose) or draw(*pose)
        memo = FrameMemo(renderer)
        a, b, again = (memo.render(*p) for p in (POSES[0], POSES[1], POSES[0]))
        assert drawn == [POSES[0], POSES[1]] and memo.spec == SPEC
        np.testing.assert_array_equal(a, draw(*POSES[0]))
        np.testing.assert_array_equal(b, draw(*POSES[1]))
        assert again is a


def test_closed_renderer_refuses_to_render(room):
    renderer = Renderer(trimesh.Scene([extrude(room).geometry["floor"]]), SPEC)
    renderer.close()
    renderer.close()
    with pytest.raises(RuntimeError, match="closed"):
        renderer.render(0.0, 0.0, 0.0)


def test_closing_one_renderer_leaves_the_others_working(room):
    scene = extrude(room)
    a, b = Renderer(scene, SPEC), Renderer(scene, SPEC)
    expected = b.render(2.0, 7.0, 0.0)
    a.close()
    np.testing.assert_array_equal(b.render(2.0, 7.0, 0.0), expected)
    b.close()
    with Renderer(scene, SPEC) as c:
        np.testing.assert_array_equal(c.render(2.0, 7.0, 0.0), expected)


def test_shading_keeps_every_wall_brighter_than_every_floor(room):
    from pipelines.world.camera import shade

    for seed in range(5):
        scene = extrude(room, seed=seed)
        wall = shade(scene.geometry["walls"]).visual.face_colors[:, :3].max(axis=1)
        floor = shade(scene.geometry["floor"]).visual.face_colors[:, :3].max(axis=1)
        assert wall.min() > floor.max()
        normals = scene.geometry["walls"].face_normals
        raw = scene.geometry["walls"].visual.face_colors[:, :3].astype(float)
        ratio = wall / raw.max(axis=1)
        assert np.all(
            ratio[normals[:, 2] > 0.9] > ratio[np.abs(normals[:, 2]) < 0.1].max()
        )  # tops brightest


def test_a_rebuilt_renderer_gives_bit_identical_frames():
    # an office plan with doors and furniture: where surfaces meet, separate meshes drawn in
    # pyrender's set order made about one frame in ten differ in edge pixels after a rebuild
    from pipelines.world.procedural import ProceduralSpec, procedural_map

    spec = ProceduralSpec(
        seed=2,
        width_m=12,
        height_m=10,
        door_width_m=(0.8, 1.4),
        min_room_m=3.5,
        max_room_m=7.0,
        clutter_density=0.05,
    )
    omap, rooms = procedural_map(spec)
    scene = extrude(omap, rooms, seed=0)
    rng = np.random.default_rng(0)
    free = np.argwhere(omap.free)[rng.integers(int(omap.free.sum()), size=60)]
    xs, ys = omap.cell_centers()
    poses = np.column_stack([xs[free[:, 1]], ys[free[:, 0]], rng.uniform(-np.pi, np.pi, 60)])
    frames = []
    for _ in range(2):
        renderer = Renderer(scene, CameraSpec(width=224, height=224))
        frames.append(np.stack([renderer.render(*p) for p in poses]))
        renderer.close()
    assert np.array_equal(frames[0], frames[1])


def test_colour_frames_read_back_alone_are_pyrenders_own_bytes(room):
    # the colour-only readback skips pyrender's depth read; its RGBA path is pyrender's own code
    import pyrender

    flags = pyrender.RenderFlags.FLAT | pyrender.RenderFlags.RGBA
    with Renderer(extrude(room), SPEC) as renderer:
        for pose in POSES:
            rgba, depth = renderer._render(*pose, flags)
            assert depth is not None and np.array_equal(renderer.render(*pose), rgba[..., :3])
