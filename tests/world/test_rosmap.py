"""ROS map_server maps: real maps of the ROS nav stack, hand-written PGM/PNG images, and errors."""

from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from pipelines.world.occupancy import MapError
from pipelines.world.rosmap import PAD, load_rosmap

REPO = Path(__file__).resolve().parents[2]
MAPS = REPO / "tests" / "data" / "maps"  # the ROS navigation stack's real maps

# 6 columns x 5 rows; row 0 is the top of the map. 0 = occupied, 205 = unknown, 254 = free.
PIXELS = np.full((5, 6), 254, np.uint8)
PIXELS[0, 0] = 0  # top-left: the highest y, lowest x
PIXELS[4, 5] = 0  # bottom-right: the lowest y, highest x
PIXELS[2, 1] = 205
PIXELS[3, 3] = 128  # p = 0.498: between the thresholds


def write_yaml(path: Path, image: str, **fields) -> Path:
    meta = {
        "image": image,
        "resolution": 0.5,
        "origin": [1.0, -2.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        **fields,
    }
    lines = [f"{k}: {v}" for k, v in meta.items() if v is not None]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_p2(path: Path, pixels: np.ndarray) -> None:
    rows = "\n".join(" ".join(str(v) for v in row) for row in pixels)
    path.write_text(f"P2\n# plain\n{pixels.shape[1]} {pixels.shape[0]}\n255\n{rows}\n")


def write_p5(path: Path, pixels: np.ndarray) -> None:
    path.write_bytes(f"P5\n{pixels.shape[1]} {pixels.shape[0]}\n255\n".encode() + pixels.tobytes())


def cell(omap, row, col):
    """The map cell holding image pixel (row, col)."""
    return omap.occupied.shape[0] - 1 - PAD - row, col + PAD


@pytest.mark.parametrize("writer", ["p2", "p5", "png"])
def test_small_map_orientation_and_classes(tmp_path, writer):
    image = tmp_path / ("m.png" if writer == "png" else "m.pgm")
    {"p2": write_p2, "p5": write_p5, "png": lambda p, a: Image.fromarray(a).save(p)}[writer](
        image, PIXELS
    )
    m = load_rosmap(write_yaml(tmp_path / "m.yaml", image.name))
    assert m.name == "m" and m.resolution == 0.5
    assert m.shape == (5 + 2 * PAD, 6 + 2 * PAD)
    assert m.origin == (1.0 - 0.5 * PAD, -2.0 - 0.5 * PAD)
    assert m.occupied[cell(m, 0, 0)] and m.occupied[cell(m, 4, 5)]
    assert m.unknown[cell(m, 2, 1)] and m.unknown[cell(m, 3, 3)]
    assert m.occupied.sum() == 2 and m.unknown.sum() == m.occupied.size - 30 + 2
    # the top-left pixel spans x in [1.0, 1.5), y in [0.0, 0.5): the map's top-left corner
    assert m.to_cell(np.array([1.25, 0.25])) == cell(m, 0, 0)
    assert m.to_cell(np.array([3.75, -1.75])) == cell(m, 4, 5)


def test_negate_swaps_black_and_white(tmp_path):
    write_p5(tmp_path / "m.pgm", 255 - PIXELS)  # white obstacles, black free space
    m = load_rosmap(write_yaml(tmp_path / "m.yaml", "m.pgm", negate=1))
    assert m.occupied[cell(m, 0, 0)] and m.occupied.sum() == 2 and m.unknown[cell(m, 2, 1)]


def test_scale_mode_counts_partial_occupancy_as_occupied_and_transparent_as_unknown(tmp_path):
    rgba = np.dstack([PIXELS] * 3 + [np.full(PIXELS.shape, 255, np.uint8)])
    rgba[2, 1, 3] = 0  # transparent
    Image.fromarray(rgba, "RGBA").save(tmp_path / "m.png")
    m = load_rosmap(write_yaml(tmp_path / "m.yaml", "m.png", mode="scale"))
    assert m.occupied[cell(m, 3, 3)] and m.unknown[cell(m, 2, 1)]
    assert m.occupied.sum() == 3


def test_defaults_apply_when_thresholds_are_missing(tmp_path):
    write_p5(tmp_path / "m.pgm", PIXELS)
    m = load_rosmap(
        write_yaml(
            tmp_path / "m.yaml", "m.pgm", negate=None, occupied_thresh=None, free_thresh=None
        )
    )
    assert m.occupied.sum() == 2 and m.unknown[cell(m, 3, 3)]


@pytest.mark.parametrize("name", ["depot", "warehouse", "tb3_sandbox"])
def test_real_maps_load(name):
    meta = yaml.safe_load((MAPS / f"{name}.yaml").read_text())
    p = (255.0 - np.asarray(Image.open(MAPS / meta["image"]), float)) / 255.0
    m = load_rosmap(MAPS / f"{name}.yaml")
    assert m.name == name and m.resolution == meta["resolution"]
    assert m.shape == (p.shape[0] + 2 * PAD, p.shape[1] + 2 * PAD)
    inner = (slice(PAD, -PAD), slice(PAD, -PAD))
    occupied = p > meta["occupied_thresh"]
    assert np.array_equal(m.occupied[inner], np.flipud(occupied))
    assert np.array_equal(m.unknown[inner], np.flipud(~occupied & (p >= meta["free_thresh"])))
    assert m.free.any() and not m.free[0].any() and not m.free[-1].any()


def test_real_map_origin(tmp_path):
    m = load_rosmap(MAPS / "warehouse.yaml")
    assert m.resolution == 0.03
    assert np.allclose(m.origin, (-15.1 - 0.03 * PAD, -25.0 - 0.03 * PAD))
    tb3 = load_rosmap(MAPS / "tb3_sandbox.yaml")
    assert np.allclose(tb3.extent, (-10.05, 9.25, -10.05, 9.25))


def test_missing_yaml(tmp_path):
    with pytest.raises(MapError, match="nothere.yaml: map YAML not found"):
        load_rosmap(tmp_path / "nothere.yaml")


def test_missing_resolution(tmp_path):
    write_p5(tmp_path / "m.pgm", PIXELS)
    (tmp_path / "m.yaml").write_text("image: m.pgm\norigin: [0, 0, 0]\n")
    with pytest.raises(MapError, match=r"m\.yaml: missing required key\(s\) resolution"):
        load_rosmap(tmp_path / "m.yaml")


def test_missing_image(tmp_path):
    with pytest.raises(MapError, match="gone.pgm: map image not found"):
        load_rosmap(write_yaml(tmp_path / "m.yaml", "gone.pgm"))


@pytest.mark.parametrize("content", [b"not an image at all", "jpeg"])
def test_image_that_is_not_pgm_or_png(tmp_path, content):
    path = tmp_path / "m.pgm"
    if content == "jpeg":
        Image.fromarray(PIXELS).save(path, format="JPEG")
    else:
        path.write_bytes(content)
    with pytest.raises(MapError, match=r"m\.pgm: expected a PGM or PNG image"):
        load_rosmap(write_yaml(tmp_path / "m.yaml", "m.pgm"))


def test_map_with_no_free_space(tmp_path):
    write_p5(tmp_path / "m.pgm", np.zeros((5, 6), np.uint8))
    with pytest.raises(MapError, match=r"m\.yaml: .*no free"):
        load_rosmap(write_yaml(tmp_path / "m.yaml", "m.pgm"))
    write_p5(tmp_path / "m.pgm", PIXELS)  # free pixels, but too cramped for the robot
    with pytest.raises(MapError, match=r"m\.yaml: .*no free space"):
        load_rosmap(write_yaml(tmp_path / "m.yaml", "m.pgm", resolution=0.05))


def test_rotated_origin_is_unsupported(tmp_path):
    write_p5(tmp_path / "m.pgm", PIXELS)
    with pytest.raises(MapError, match="yaw 0.5 is not supported"):
        load_rosmap(write_yaml(tmp_path / "m.yaml", "m.pgm", origin=[0, 0, 0.5]))


def test_bad_mode(tmp_path):
    write_p5(tmp_path / "m.pgm", PIXELS)
    with pytest.raises(MapError, match="mode must be one of"):
        load_rosmap(write_yaml(tmp_path / "m.yaml", "m.pgm", mode="fancy"))
