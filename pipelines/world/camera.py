"""The robot's camera in a building: a pyrender (EGL) renderer built once, moved per frame."""

from __future__ import annotations

import os
from collections import OrderedDict
from typing import Self

os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np
import pyrender
import trimesh

from pipelines.world.camera_model import CameraSpec

AMBIENT = 0.5
SUN = np.array([0.3, 0.15, 0.94]) / np.linalg.norm(
    [0.3, 0.15, 0.94]
)  # world direction towards the light
BACKGROUND = (0.2, 0.2, 0.2, 1.0)
Z_NEAR_M, Z_FAR_M = 0.02, 200.0
MAX_CACHED_RENDERERS = 4
DEFAULT_SPEC = CameraSpec()


def camera_pose(spec: CameraSpec, x: float, y: float, phi: float) -> np.ndarray:
    """4x4 world pose of the OpenGL camera (x right, y up, looking along -z) for a robot at
    (x, y, phi).

    The same axes as `CameraSpec.pixel_rays`: forward (cos t, 0, -sin t), down (-sin t, 0, -cos t),
    right (0, -1, 0) in the robot frame, tilt t below the heading.
    """
    t = np.radians(spec.tilt_deg)
    forward = np.array([np.cos(t), 0.0, -np.sin(t)])
    up = np.array([np.sin(t), 0.0, np.cos(t)])
    right = np.array([0.0, -1.0, 0.0])
    c, s = np.cos(phi), np.sin(phi)
    robot_to_world = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pose = np.eye(4)
    pose[:3, :3] = robot_to_world @ np.column_stack([right, up, -forward])
    pose[:3, 3] = (x, y, spec.height_m)
    return pose


def shade(geometry: trimesh.Trimesh, rotation: np.ndarray | None = None) -> trimesh.Trimesh:
    """A copy with face/vertex colours scaled by a fixed sun: ambient plus wrapped (half-) Lambert.

    Baked once, so frames render unlit (several times faster than pyrender's PBR shader on a CPU)
    and a surface keeps its shade from every pose; faces of different orientation differ.
    `rotation` takes the geometry's normals to the world frame. Factors: tops ~0.99, vertical
    faces 0.67-0.83 by orientation, so any scene wall (value >= 0.85) stays brighter than any floor.
    """
    out = geometry.copy()
    kind = geometry.visual.kind
    normals = geometry.face_normals if kind == "face" else geometry.vertex_normals
    sun = SUN if rotation is None else rotation.T @ SUN
    factor = AMBIENT + (1.0 - AMBIENT) * (0.5 + 0.5 * normals @ sun)
    attr = "face_colors" if kind == "face" else "vertex_colors"
    rgba = np.array(getattr(geometry.visual, attr), dtype=float)
    rgba[:, :3] *= factor[:, None]
    setattr(out.visual, attr, np.clip(np.round(rgba), 0, 255).astype(np.uint8))
    return out


def pyrender_mesh(geometry: trimesh.Trimesh, lit: bool = True) -> pyrender.Mesh:
    """A flat-faced pyrender mesh with the trimesh colours, shaded by the sun if `lit`, opaque."""
    if lit and geometry.visual.kind in ("face", "vertex"):
        geometry = shade(geometry)
    mesh = pyrender.Mesh.from_trimesh(geometry, smooth=False)
    for primitive in mesh.primitives:
        primitive.material.alphaMode = "OPAQUE"
    return mesh


def pyrender_scene(scene: trimesh.Scene, lit: bool = True) -> pyrender.Scene:
    """The trimesh scene's geometries in the world frame, merged into one mesh where all are
    coloured alike (not textured): one draw call, so where surfaces meet the same one wins in every
    process, and frames are bit-identical (pyrender draws separate meshes in set order)."""
    out = pyrender.Scene(ambient_light=np.ones(3), bg_color=np.array(BACKGROUND))
    parts = []
    for node in scene.graph.nodes_geometry:
        transform, geom_name = scene.graph[node]
        geometry = scene.geometry[geom_name]
        if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces):
            part = geometry.copy()
            part.apply_transform(transform)
            parts.append(part)
    if len({p.visual.kind for p in parts}) == 1 and parts[0].visual.kind in ("face", "vertex"):
        parts = [trimesh.util.concatenate(parts)]
    for part in parts:
        out.add(pyrender_mesh(part, lit))
    return out


class Renderer:
    """Renders the robot's view; the pyrender scene and GL context are built once, per frame only
    the pose moves.

    Frames render unlit (pyrender's FLAT mode) with the lighting baked into the colours: ambient
    plus a fixed sun, see `shade`. `lit=False` skips the shading and shows the exact scene colours
    (for checks and segmentation-like images). With `depth=True`, `render` returns `(rgb, depth)`.
    """

    _live = 0  # open renderers in this process: they share one EGL display

    def __init__(
        self,
        scene: trimesh.Scene,
        spec: CameraSpec = DEFAULT_SPEC,
        depth: bool = False,
        lit: bool = True,
    ):
        self.spec = spec
        self.depth = depth
        self._scene = pyrender_scene(scene, lit)
        camera = pyrender.PerspectiveCamera(
            yfov=np.radians(spec.fov_deg),
            aspectRatio=spec.width / spec.height,
            znear=Z_NEAR_M,
            zfar=Z_FAR_M,
        )
        self._camera = self._scene.add(camera, pose=camera_pose(spec, 0.0, 0.0, 0.0))
        self._all_meshes = {node: 255 for node in self._scene.mesh_nodes}
        self._gl = pyrender.OffscreenRenderer(spec.width, spec.height)
        _read_colour_only(self._gl._renderer)
        Renderer._live += 1

    def _render(self, x: float, y: float, phi: float, flags, seg_node_map=None):
        if self._gl is None:
            raise RuntimeError("Renderer is closed")
        self._scene.set_pose(self._camera, camera_pose(self.spec, x, y, phi))
        return self._gl.render(self._scene, flags=flags, seg_node_map=seg_node_map)

    def render(self, x: float, y: float, phi: float):
        """The view from (x, y) with heading phi: uint8 (H, W, 3), or (rgb, depth) if depth=True."""
        color, _ = self._render(x, y, phi, pyrender.RenderFlags.FLAT)
        rgb = np.ascontiguousarray(color[..., :3])
        return (rgb, self.render_depth(x, y, phi)) if self.depth else rgb

    def render_depth(self, x: float, y: float, phi: float) -> np.ndarray:
        """Depth float32 (H, W): metres along the optical axis at pixel centres; inf where empty."""
        # SEG turns multisampling off, so depth is taken at pixel centres rather than at an
        # MSAA sample.
        flags = pyrender.RenderFlags.DEPTH_ONLY | pyrender.RenderFlags.SEG
        depth = self._render(x, y, phi, flags, seg_node_map=self._all_meshes)
        return np.where(depth > 0, depth, np.inf).astype(np.float32)

    def close(self) -> None:
        """Free the GL context; the renderer cannot be used afterwards."""
        if self._gl is None:
            return
        Renderer._live -= 1
        if Renderer._live > 0:
            _delete_keeping_display(self._gl)
        else:
            self._gl.delete()
        self._gl = None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _read_colour_only(renderer: pyrender.Renderer) -> None:
    """Make a pyrender renderer read back only the colour of a colour frame.

    pyrender reads and linearises the depth buffer after every frame, wanted or not: on the
    software rasteriser about a sixth of a frame's time. The colour path is pyrender's own
    (multisample blit, RGB read, rows flipped), so the frames are the same bytes.
    """
    from OpenGL import GL

    read_both = renderer._read_main_framebuffer

    def read(scene, flags):
        if flags & (pyrender.RenderFlags.DEPTH_ONLY | pyrender.RenderFlags.RGBA):
            return read_both(scene, flags)
        width, height = renderer._main_fb_dims
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, renderer._main_fb_ms)
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, renderer._main_fb)
        GL.glBlitFramebuffer(
            0, 0, width, height, 0, 0, width, height, GL.GL_COLOR_BUFFER_BIT, GL.GL_LINEAR
        )
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, renderer._main_fb)
        buf = GL.glReadPixels(0, 0, width, height, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
        return np.flip(np.frombuffer(buf, np.uint8).reshape(height, width, 3), axis=0), None

    renderer._read_main_framebuffer = read


def _delete_keeping_display(gl: pyrender.OffscreenRenderer) -> None:
    """Free a renderer's GL objects and context but not the EGL display other renderers still use.

    pyrender's own delete() calls eglTerminate on the process-wide display, which breaks every
    other open renderer.
    """
    platform = gl._platform
    if not hasattr(platform, "_egl_context"):
        gl.delete()
        return
    from OpenGL.EGL import eglDestroyContext

    platform.make_current()
    gl._renderer.delete()
    eglDestroyContext(platform._egl_display, platform._egl_context)
    platform._egl_context = None
    platform._egl_display = None


_RENDERERS: OrderedDict = OrderedDict()


class FrameMemo:
    """A renderer that keeps the frames it drew by pose, so a pose drawn twice is rendered once
    (a DAgger episode's policy and its label samples see the same views)."""

    def __init__(self, renderer):
        self.renderer = renderer
        self.spec = renderer.spec
        self._frames: dict[tuple[float, float, float], np.ndarray] = {}

    def render(self, x: float, y: float, phi: float) -> np.ndarray:
        """The view from (x, y) with heading phi, drawn on first request."""
        key = (float(x), float(y), float(phi))
        if key not in self._frames:
            self._frames[key] = self.renderer.render(x, y, phi)
        return self._frames[key]


def renderer_for(scene_key, scene_factory, spec: CameraSpec = DEFAULT_SPEC, **kwargs) -> Renderer:
    """The process's renderer for a scene, built by `scene_factory()` on first use and reused after.

    Keyed by process id too, so a forked worker builds its own GL context; the least recently
    used renderers beyond MAX_CACHED_RENDERERS are closed.
    """
    key = (os.getpid(), scene_key, spec, tuple(sorted(kwargs.items())))
    if key in _RENDERERS:
        _RENDERERS.move_to_end(key)
        return _RENDERERS[key]
    renderer = Renderer(scene_factory(), spec, **kwargs)
    _RENDERERS[key] = renderer
    while len(_RENDERERS) > MAX_CACHED_RENDERERS:
        old_key, old = _RENDERERS.popitem(last=False)
        if old_key[0] == os.getpid():
            old.close()
    return renderer


def clear_renderers() -> None:
    """Close and forget this process's cached renderers."""
    while _RENDERERS:
        key, renderer = _RENDERERS.popitem()
        if key[0] == os.getpid():
            renderer.close()
