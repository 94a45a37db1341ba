"""`reachnav buildings`: a picture per building of its occupancy and what the camera sees."""

from __future__ import annotations

from pathlib import Path

from pipelines.stages import common


def run(session, force: bool = False, out: str | None = None, views: int = 4):
    """Draw every configured building; yields one line per picture."""
    from pipelines.world.camera import Renderer
    from pipelines.world.pictures import building_overview, default_poses

    folder = Path(out) if out else session.workspace / "buildings"
    folder.mkdir(parents=True, exist_ok=True)
    spec = common.camera_of(session.config)
    for split, building in common.buildings_of(session.config):
        poses = default_poses(building.map, views, seed=0)
        with Renderer(building.scene(), spec) as renderer:
            png = building_overview(building.map, renderer, poses, folder / f"{building.name}.png")
        yield f"{split:5s} {building.name}: {png}"
