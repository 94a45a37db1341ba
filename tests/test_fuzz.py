"""Issue 32: property-based tests over what a user writes (configs, --set values, task files, ROS
maps, mesh entries). The contract: the input is used, or refused with one error (exit 2 and one
line in the CLI) naming the file and key; never a traceback, never a finished-looking artifact.

Examples per test come from the hypothesis profile (tests/conftest.py): 'bounded' in `make test`,
'fuzz' in `make fuzz`."""

import atexit
import dataclasses
import io
import json
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from hypothesis import event, given
from hypothesis import strategies as st
from PIL import Image

from pipelines.config import AGENT_KINDS, CHOICES, Config, ConfigError, load_config
from pipelines.errors import ReachnavError
from pipelines.simulation.tasks import TaskError, validate_tasks
from pipelines.stages import common
from pipelines.stages.compute_values import read_task_file
from pipelines.world.buildings import Building, load_building
from pipelines.world.occupancy import MapError, OccupancyMap
from pipelines.world.rosmap import load_rosmap
from reachnav_cli.main import cli

TINY = Path("tests/data/tiny.yaml").resolve()
SECTIONS = {f.name: f.type for f in dataclasses.fields(Config) if f.name != "source"}
KEYS = sorted(
    f"{name}.{f.name}"
    for name, section in SECTIONS.items()
    for f in dataclasses.fields(getattr(Config(), name))
)
WORK = Path(tempfile.mkdtemp(prefix="reachnav-fuzz-"))  # files rewritten by every example
atexit.register(shutil.rmtree, WORK, True)

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(0, 100).map(lambda n: 10 ** (300 + n)),  # beyond any float
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.dates(),
)
values = st.recursive(
    scalars,
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.dictionaries(
            st.one_of(st.text(max_size=6), st.integers(), st.booleans()), inner, max_size=4
        )
    ),
    max_leaves=10,
)
names = st.text("abcdefghijklmnopqrstuvwxyz_.-/0123456789 ", min_size=0, max_size=8)


def _yaml(value) -> str:
    """A value as one line of flow-style YAML (what a user types after --set key=)."""
    text = yaml.safe_dump(value, default_flow_style=True, width=10**9)
    return text.removesuffix("\n...\n").strip()


def _one_error_line(result, *needles) -> None:
    """The CLI's contract: exit 0, or exit 2 with one `reachnav: error:` line naming the needles."""
    event(f"exit {result.exit_code}")
    if result.exit_code == 0:
        return
    assert result.exit_code == 2, (result.output, result.exception)
    assert isinstance(result.exception, SystemExit), result.exception
    lines = result.output.rstrip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("reachnav: error: "), result.output
    assert all(n in lines[0] for n in needles), (needles, lines[0])


def _status(*args):
    return CliRunner().invoke(cli, ["--workspace", str(WORK / "ws"), *args, "status"])


# configs: --set values of every type, unknown keys, nested garbage, whole files


def plausible(key: str) -> st.SearchStrategy:
    """Values a user would mean for a config key: its type, within its range or choices."""
    section, name = key.split(".")
    f = {f.name: f for f in dataclasses.fields(getattr(Config(), section))}[name]
    lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
    default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
    if key in CHOICES:
        options = sorted(CHOICES[key])
        return (
            st.lists(st.sampled_from(options), min_size=1, unique=True)
            if isinstance(default, list)
            else st.sampled_from(options)
        )
    if key in ("buildings.train", "buildings.test"):
        spec = st.fixed_dictionaries({"seed": st.integers(0, 50), "width_m": st.floats(5, 9)})
        return st.lists(spec.map(lambda p: {"procedural": p}), min_size=1, max_size=2)
    if key == "evaluate.agents":
        agents = [f"{k}-{e}" for k in AGENT_KINDS for e in sorted(CHOICES["generate.experts"])]
        return st.lists(st.sampled_from(agents), min_size=1, max_size=3, unique=True)
    if isinstance(default, bool):
        return st.booleans()
    if isinstance(default, int):
        low = 0 if lo is None else lo
        return st.integers(low, low + 1000 if hi is None else min(hi, low + 1000))
    if isinstance(default, float):
        low = -1e3 if lo is None else lo
        return st.floats(low, low + 1e3 if hi is None else hi)
    if isinstance(default, list):
        return st.lists(st.floats(0.1, 10.0), max_size=3)
    return st.just(default)


set_keys = st.one_of(
    st.sampled_from(KEYS),
    st.sampled_from(sorted(SECTIONS)),
    st.builds(lambda k, tail: f"{k}.{tail}", st.sampled_from(KEYS + sorted(SECTIONS)), names),
    names,
)
set_values = st.one_of(values.map(_yaml), st.text(max_size=12))
set_items = st.one_of(
    st.tuples(set_keys, set_values),
    st.sampled_from(KEYS).flatmap(lambda k: st.tuples(st.just(k), plausible(k).map(_yaml))),
)


@given(st.lists(set_items, min_size=1, max_size=3))
def test_set_overrides_of_any_type_are_used_or_one_error_naming_the_key(items):
    args = [a for key, value in items for a in ("--set", f"{key}={value}")]
    result = _status("--config", str(TINY), *args)
    _one_error_line(result)
    if result.exit_code != 0:
        line = result.output.split("\n")[0]
        named = [key.split(".")[0].strip() for key, _ in items] + ["building entry"]
        assert any(n in line for n in named), line


@given(st.sampled_from(KEYS).flatmap(lambda k: st.tuples(st.just(k), plausible(k) | values)))
def test_a_set_value_that_loads_is_the_value_the_config_holds(item):
    key, value = item
    try:
        cfg = load_config(TINY, [f"{key}={_yaml(value)}"])
    except ConfigError as err:
        event("refused")
        assert key in str(err) or str(TINY) in str(err), str(err)
        return
    event("value used")
    section, field = key.split(".")
    held = getattr(getattr(cfg, section), field)
    parsed = yaml.safe_load(_yaml(value))
    if isinstance(held, float) and not isinstance(parsed, bool):
        assert held == float(parsed)
    else:
        assert held == parsed


sections = st.fixed_dictionaries(
    {},
    optional={
        section: st.fixed_dictionaries(
            {},
            optional={
                key.split(".")[1]: plausible(key) | values
                for key in KEYS
                if key.startswith(section + ".")
            },
        )
        for section in SECTIONS
    },
)
documents = st.one_of(
    sections,
    st.dictionaries(st.one_of(st.sampled_from(sorted(SECTIONS)), st.text(max_size=6)), values),
    values,
)


@given(st.one_of(documents.map(lambda d: yaml.safe_dump(d).encode()), st.binary(max_size=64)))
def test_a_config_file_of_any_content_is_used_or_one_error_naming_the_file(content):
    path = WORK / "config.yaml"
    path.write_bytes(content)
    _one_error_line(_status("--config", str(path)), str(path))


# task files


@st.composite
def mutated(draw, fields: dict) -> dict:
    """A dict of plausible fields with at most one of them replaced, dropped or one added."""
    out = {k: draw(v) for k, v in fields.items()}
    how, key = (
        draw(st.sampled_from(["keep", "replace", "drop", "add"])),
        draw(st.sampled_from(sorted(out))),
    )
    if how == "replace":
        out[key] = draw(values)
    elif how == "drop":
        del out[key]
    elif how == "add":
        out[draw(st.text(max_size=6))] = draw(values)
    return out


@pytest.fixture(scope="module")
def tiny_maps() -> dict[str, OccupancyMap]:
    """The tiny config's buildings' maps, by name."""
    return {b.name: b.map for _, b in common.buildings_of(load_config(TINY))}


def _free_points(map: OccupancyMap) -> list[tuple[float, float]]:
    """Every third free cell centre of a map (plausible starts and goals)."""
    xs, ys = map.cell_centers()
    iy, ix = np.nonzero(map.free)
    return [(float(xs[i]), float(ys[j])) for j, i in zip(iy[::3], ix[::3])]


def plausible_task(maps: dict) -> st.SearchStrategy:
    """A task a user would write: a configured building, a free start and goal, maybe ids."""

    def in_building(name):
        free = st.sampled_from(_free_points(maps[name]))
        fields = {
            "building": st.just(name),
            "start": st.tuples(free, st.floats(-4, 4)).map(lambda p: [*p[0], p[1]]),
            "goal": free.map(list),
        }
        ids = st.from_regex(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,8}", fullmatch=True) | names
        optional = {"task_id": ids, "goal_id": ids}
        extra = st.fixed_dictionaries({}, optional=optional)
        return st.tuples(mutated(fields), extra).map(lambda t: {**t[1], **t[0]})

    return st.sampled_from(sorted(maps)).flatmap(in_building)


@given(st.data())
def test_a_task_file_of_any_content_gives_valid_tasks_or_one_error_naming_it(tiny_maps, data):
    content = data.draw(
        st.one_of(st.lists(plausible_task(tiny_maps), max_size=3), values, st.binary(max_size=32))
    )
    path = WORK / "tasks.json"
    path.write_bytes(content if isinstance(content, bytes) else _json(content))
    by_name = {name: ("train", None) for name in tiny_maps}
    try:
        tasks = read_task_file(path, by_name)
        validate_tasks(tasks, tiny_maps, 0.3, str(path))
    except (ConfigError, TaskError) as err:
        event(f"refused: {type(err).__name__}")
        assert str(path) in str(err) and "\n" not in str(err), str(err)
        return
    event(f"{len(tasks)} tasks used")
    for task in tasks:  # what was kept is usable: finite, on its map, outside the goal disc
        assert all(math.isfinite(v) for v in (*task.start, *task.goal))
        assert tiny_maps[task.building].is_free(np.asarray(task.start[:2]))
        assert math.dist(task.start[:2], task.goal) > 0.3


def _json(value) -> bytes:
    """JSON as Python writes it (NaN and Infinity included), dates as text."""
    return json.dumps(value, default=str).encode()


# ROS maps: the YAML and its image

ros_meta = mutated(
    {
        "image": st.sampled_from(["map.pgm", "map.png"]),
        "resolution": st.floats(0.05, 0.2),
        "origin": st.tuples(st.floats(-5, 5), st.floats(-5, 5)).map(lambda xy: [*xy, 0.0]),
        "mode": st.sampled_from(["trinary", "scale", "raw"]),
        "negate": st.sampled_from([0, 1]),
        "occupied_thresh": st.floats(0.5, 1),
        "free_thresh": st.floats(0, 0.5),
    }
)


@st.composite
def ros_images(draw) -> bytes:
    """A small image in a mode ROS maps come in, as PGM or PNG bytes, or a few random bytes."""
    if draw(st.integers(0, 9)) == 9:  # hypothesis favours small integers: bytes now and then
        return draw(st.binary(max_size=48))
    h, w = draw(st.integers(1, 60)), draw(st.integers(1, 60))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    grey = np.full((h, w), 254)  # free, walled, with specks of obstacles and unknown space
    grey[[0, -1]], grey[:, [0, -1]] = 0, 0
    specks = rng.random((h, w)) < draw(st.floats(0.0, 0.2))
    grey[specks] = rng.choice([0, 205, 100, 255], size=int(specks.sum()))
    mode = draw(st.sampled_from(["L", "LA", "RGB", "RGBA", "P", "I;16", "1"]))
    if mode == "I;16":
        img = Image.fromarray((grey * 257).astype(np.uint16))
    else:
        img = Image.fromarray(grey.astype(np.uint8), "L").convert(mode)
    buf = io.BytesIO()
    fmt = "PNG" if mode in ("LA", "RGBA", "P", "I;16") else draw(st.sampled_from(["PNG", "PPM"]))
    img.save(buf, format=fmt)
    return buf.getvalue()


@given(ros_meta, ros_images())
def test_a_ros_map_of_any_yaml_and_image_loads_or_is_one_error_naming_a_file(meta, image):
    folder = WORK / "rosmap"
    folder.mkdir(exist_ok=True)
    for name in ("map.pgm", "map.png"):
        (folder / name).write_bytes(image)
    path = folder / "map.yaml"
    path.write_text(yaml.safe_dump(meta))
    try:
        omap = load_rosmap(path)
    except MapError as err:
        event("refused")
        assert str(folder) in str(err) and "\n" not in str(err), str(err)
        return
    event("map used")
    assert math.isfinite(omap.resolution) and omap.resolution > 0
    assert all(math.isfinite(v) for v in omap.origin) and omap.free.any()


# mesh entries


@pytest.fixture(scope="module")
def room_mesh() -> Path:
    """A 4 x 3 m room of four 1 m high walls, as an OBJ file."""
    import trimesh

    walls = [
        trimesh.creation.box((4.0, 0.1, 1.0), trimesh.transformations.translation_matrix(t))
        for t in ((2.0, 0.05, 0.5), (2.0, 2.95, 0.5))
    ] + [
        trimesh.creation.box((0.1, 3.0, 1.0), trimesh.transformations.translation_matrix(t))
        for t in ((0.05, 1.5, 0.5), (3.95, 1.5, 0.5))
    ]
    path = WORK / "room.obj"
    trimesh.util.concatenate(walls).export(path)
    return path


mesh_entries = mutated(
    {
        "name": st.sampled_from(["room", "office_2", "b-1.a"]),
        "resolution": st.floats(0.05, 0.3),
        "band": st.tuples(st.floats(0.0, 0.5), st.floats(0.6, 1.2)).map(list),
        "up_axis": st.just("z"),
        "floor_z": st.floats(-0.2, 0.2),
    }
)


@given(mesh_entries)
def test_a_mesh_entry_of_any_fields_loads_or_is_one_error_naming_the_entry(room_mesh, fields):
    entry = {"mesh": str(room_mesh), **fields}
    try:
        building = load_building(entry, WORK)
    except ReachnavError as err:
        event(f"refused: {type(err).__name__}")
        assert "building entry" in str(err) or str(room_mesh) in str(err), str(err)
        assert "\n" not in str(err)
        return
    event("building used")
    assert isinstance(building, Building) and building.map.free.any()
