"""Small hand-made maps (0.05 m cells) for the simulation tests."""

import numpy as np
import pytest

from pipelines.world.occupancy import OccupancyMap

RES = 0.05


def room(nx: int, ny: int) -> np.ndarray:
    """An nx by ny cell grid whose border cells are walls."""
    occ = np.zeros((ny, nx), bool)
    occ[0], occ[-1], occ[:, 0], occ[:, -1] = True, True, True, True
    return occ


@pytest.fixture(scope="session")
def room_map():
    """Factory: an OccupancyMap of an nx by ny cell room with border walls."""
    return lambda nx, ny, name: OccupancyMap(room(nx, ny), RES, name=name)


@pytest.fixture(scope="session")
def corridor():
    """6 m x 2 m room, border walls (wall cell centres at x = 0.025, 5.975 and y = 0.025, 1.975)."""
    return OccupancyMap(room(120, 40), RES, name="corridor")


@pytest.fixture(scope="session")
def two_rooms():
    """6 m x 3 m, split at x = 3.0-3.1 by a wall from the floor to y = 2.0, leaving a door above."""
    occ = room(120, 60)
    occ[:40, 60:62] = True
    return OccupancyMap(occ, RES, name="two_rooms")


@pytest.fixture(scope="session")
def sealed_rooms():
    """Like two_rooms but the dividing wall is closed: no path between the halves."""
    occ = room(120, 60)
    occ[:, 60:62] = True
    return OccupancyMap(occ, RES, name="sealed")


@pytest.fixture(scope="session")
def pillar_room():
    """5 m square room, a 1 m square pillar in the middle: most start-goal pairs see each other."""
    occ = room(100, 100)
    occ[40:60, 40:60] = True
    return OccupancyMap(occ, RES, name="pillar")
