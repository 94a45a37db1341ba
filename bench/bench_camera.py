"""Camera frame rate: pyrender (EGL) views at 224 x 224 in a procedural building, printed as
figures.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pipelines.world.camera import Renderer
from pipelines.world.camera_model import CameraSpec
from pipelines.world.pictures import default_poses
from pipelines.world.scene import extrude, triangle_count


def building(seed: int):
    """A procedural building map and its room labels."""
    from pipelines.world.procedural import ProceduralSpec, procedural_map

    return procedural_map(ProceduralSpec(seed=seed, width_m=20.0, height_m=16.0))


def timed(fn, poses) -> float:
    """Seconds per call of fn(x, y, phi) over the poses."""
    start = time.perf_counter()
    for pose in poses:
        fn(*pose)
    return (time.perf_counter() - start) / len(poses)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    start = time.perf_counter()
    occupancy, rooms = building(args.seed)
    plan_s = time.perf_counter() - start
    start = time.perf_counter()
    scene = extrude(occupancy, rooms, seed=args.seed)
    extrude_s = time.perf_counter() - start
    spec = CameraSpec()
    start = time.perf_counter()
    renderer = Renderer(scene, spec)
    build_s = time.perf_counter() - start
    poses = default_poses(occupancy, n=50, seed=args.seed)
    poses = poses[np.arange(args.frames) % len(poses)] + np.linspace(0, 0.3, args.frames)[
        :, None
    ] * [0, 0, 1]
    renderer.render(*poses[0])  # first frame uploads the meshes
    rgb_s = timed(renderer.render, poses)
    depth_s = timed(renderer.render_depth, poses)
    renderer.close()

    print(
        f"building: {occupancy.name}, grid {occupancy.shape[1]} x {occupancy.shape[0]} "
        f"at {occupancy.resolution} m"
    )
    print(
        f"floor plan {plan_s * 1e3:.0f} ms, extrude {extrude_s * 1e3:.1f} ms, "
        f"renderer build {build_s * 1e3:.0f} ms"
    )
    print(
        f"scene triangles: {triangle_count(scene)} "
        + ", ".join(f"{k} {len(g.faces)}" for k, g in scene.geometry.items())
    )
    print(
        f"rgb {spec.width}x{spec.height}: {1 / rgb_s:.1f} fps, {rgb_s * 1e3:.2f} ms/frame "
        f"over {args.frames} frames"
    )
    print(f"depth {spec.width}x{spec.height}: {1 / depth_s:.1f} fps, {depth_s * 1e3:.2f} ms/frame")


if __name__ == "__main__":
    main()
