"""Public API: value maps, datasets, policies, and the TorchScript export run without reachnav."""

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from pipelines.api import load_policy, open_dataset, open_value_map
from pipelines.datasets import normalization_stats, write_shard
from pipelines.learning.models import ModelConfig, NavNet
from pipelines.learning.training import export_model
from pipelines.reachability import StateGrid, ValueFunction
from pipelines.reachability.maps import write_value_map
from reachnav_cli.main import cli

K = 4
README = (
    """\
import numpy as np
from pipelines.api import load_policy, open_dataset, open_value_map

ttr = open_value_map(VALUES)  # a values.zarr group from `reachnav compute-values`
"""
    "print(ttr.cap, ttr.grid.shape, ttr.at(np.array([[0.5, 1.0, 0.3, 0.0]])))"
    "  # seconds; cap: unreachable\n"
    """data = open_dataset(DATA)  # a `reachnav generate` artifact folder, or one shard.zarr
image, goal, speed = data["image"], data["goal"], data["speed"]  # numpy, one row per sample
policy = load_policy(MODEL)  # model.pt from `reachnav train` (wayptnav head)
print(len(data), policy.waypoint(image[0], goal[0], speed[0]))  # [x m, y m, theta rad], robot frame
"""
    "# shell: reachnav export model.pt model.ts; then anywhere: "
    'torch.jit.load("model.ts")(image, goal, speed)\n'
)


def columns(n, seed, first_episode=0, size=32):
    """Random columns of the shard schema (episodes of 5 steps)."""
    rng = np.random.default_rng(seed)
    return {
        "image": rng.integers(0, 256, (n, size, size, 3), dtype=np.uint8),
        "speed": rng.uniform(0, 0.6, (n, 2)).astype(np.float32),
        "goal": rng.normal(size=(n, 2)).astype(np.float32),
        "waypoint": rng.normal(size=(n, 3)).astype(np.float32),
        "controls": rng.normal(size=(n, K, 2)).astype(np.float32),
        "state": rng.normal(size=(n, 4)).astype(np.float32),
        "episode": (first_episode + np.arange(n) // 5).astype(np.int64),
        "step": (np.arange(n) % 5).astype(np.int32),
    }


@pytest.fixture(scope="module")
def value_map(tmp_path_factory):
    """A TTR map linear in x, y, v (so quadrilinear lookups are exact); its path and function."""
    grid = StateGrid((0.0, 0.0, -0.1, -np.pi), (1.0, 2.0, 0.7, np.pi), (5, 9, 3, 8))
    x, y, v, _ = np.meshgrid(*grid.axes, indexing="ij")
    vf = ValueFunction(grid, (1 + x + 2 * y + 0.5 * v).astype(np.float32), 50.0)
    path = tmp_path_factory.mktemp("values") / "values.zarr"
    write_value_map(path, vf, "ttr", "b0", "dstb")
    return path, vf


@pytest.fixture(scope="module")
def artifact(tmp_path_factory):
    """A generate-like artifact: manifest.json with two shards and one empty unit (path None)."""
    root = tmp_path_factory.mktemp("generate")
    cols, shards = [columns(12, 0), columns(8, 1, first_episode=3)], []
    for i, c in enumerate(cols):
        rel = f"units/shard-{i:05d}/shard.zarr"
        write_shard(root / rel, c, {})
        shards.append({"path": rel, "samples": len(c["goal"])})
    shards.append({"path": None, "samples": 0})
    (root / "manifest.json").write_text(json.dumps({"stage": "generate", "shards": shards}))
    return root, cols


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A tiny exported NavNet per head (32 px images, K control steps), with dataset statistics."""
    root = tmp_path_factory.mktemp("models")
    stats = normalization_stats(columns(40, 5))
    paths = {}
    for head in ("wayptnav", "e2e"):
        torch.manual_seed(0)
        model = NavNet(
            ModelConfig(head=head, image_size=32, horizon=K, fc_width=32, fc_layers=2), stats
        )
        paths[head] = root / f"{head}.pt"
        export_model(paths[head], model.eval(), stats, {"expert": "reachability"})
    return paths


def test_value_map_lookups_cap_grid_and_xarray(value_map):
    path, vf = value_map
    vm = open_value_map(path)
    states = np.array([[0.3, 1.1, 0.2, 0.4], [0.0, 0.0, -0.1, -3.0], [1.0, 2.0, 0.7, 3.1]])
    exact = 1 + states[:, 0] + 2 * states[:, 1] + 0.5 * states[:, 2]
    np.testing.assert_allclose(vm.at(states), exact, atol=1e-5)
    np.testing.assert_allclose(vm.at(states), vf.interpolate(states))
    assert vm.at(np.array([[5.0, 1.0, 0.2, 0.0]]))[0] == vm.cap == 50.0  # off the grid: the cap
    assert vm.grid.shape == (5, 9, 3, 8) and vm.at(states[0]).shape == (1,)
    ds = vm.to_xarray()
    assert ds.value.dims == ("x", "y", "v", "phi")
    assert float(ds.value.sel(x=0.5, y=1.0, v=0.3).isel(phi=0)) == pytest.approx(1 + 0.5 + 2 + 0.15)


def test_dataset_from_manifest_and_from_one_shard(artifact):
    root, cols = artifact
    data = open_dataset(root)
    assert len(data) == 20 and "image" in data.features and "controls" in data.features
    for name in ("image", "goal", "controls", "episode"):
        np.testing.assert_array_equal(data[name], np.concatenate([c[name] for c in cols]))
    one = open_dataset(root / "units/shard-00001/shard.zarr")
    assert len(one) == 8 and one["waypoint"].shape == (8, 3)
    with pytest.raises(KeyError, match="no feature 'depth'"):
        one["depth"]


def test_policy_matches_the_model_one_sample_and_batches(models):
    x = columns(3, 9)
    tensors = [torch.from_numpy(x[k]) for k in ("image", "goal", "speed")]
    for head, call, shape in (("wayptnav", "waypoint", (3,)), ("e2e", "controls", (K, 2))):
        policy = load_policy(models[head])
        want = policy.model.predict(*tensors).numpy()
        got = getattr(policy, call)(x["image"], x["goal"], x["speed"])
        assert got.shape == (3, *shape) and isinstance(got, np.ndarray)
        np.testing.assert_allclose(got, want, atol=1e-6)
        one = getattr(policy, call)(x["image"][1], x["goal"][1].tolist(), x["speed"][1])
        assert one.shape == shape
        np.testing.assert_allclose(one, want[1], atol=1e-5)


def test_policy_errors_are_clear(models):
    x = columns(2, 3)
    wp, e2e = load_policy(models["wayptnav"]), load_policy(models["e2e"])
    with pytest.raises(ValueError, match="'wayptnav' head: call Policy.waypoint"):
        wp.controls(x["image"], x["goal"], x["speed"])
    with pytest.raises(ValueError, match="'e2e' head: call Policy.controls"):
        e2e.waypoint(x["image"], x["goal"], x["speed"])
    with pytest.raises(ValueError, match="expected uint8"):
        wp.waypoint(x["image"].astype(np.float32), x["goal"], x["speed"])
    with pytest.raises(ValueError, match="goal"):
        wp.waypoint(x["image"], x["goal"][:, :1], x["speed"])
    with pytest.raises(ValueError, match="batch sizes differ"):
        wp.waypoint(x["image"], x["goal"][:1], x["speed"])


RUN_ALONE = (
    """
import importlib.util, json, sys
import numpy as np, torch
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in type(f).__module__ + str(f)]
"""
    'assert importlib.util.find_spec("pipelines") is None'
    ' and importlib.util.find_spec("reachnav_cli") is None\n'
    """assert "{repo}" not in [p.rstrip("/") for p in sys.path], sys.path
files = {{"reachnav.json": ""}}
m = torch.jit.load("model.ts", _extra_files=files)
out = {{}}
for size in (32, 48):
    x = np.load(f"in{{size}}.npz")
    out[str(size)] = m(*(torch.from_numpy(x[k]) for k in ("image", "goal", "speed"))).numpy()
np.savez("out.npz", **out)
print(json.loads(files["reachnav.json"])["head"])
"""
)


@pytest.mark.parametrize("head", ["wayptnav", "e2e"])
def test_export_runs_with_plain_torch_and_matches(models, tmp_path, head):
    result = CliRunner().invoke(cli, ["export", str(models[head]), str(tmp_path / "model.ts")])
    assert result.exit_code == 0, result.output
    assert "TorchScript" in result.output and head in result.output
    policy = load_policy(models[head])
    want = {}
    for size in (32, 48):  # the model's own size, and one the module must resize
        x = columns(3, size, size=size)
        np.savez(tmp_path / f"in{size}.npz", **{k: x[k] for k in ("image", "goal", "speed")})
        want[size] = getattr(policy, "waypoint" if head == "wayptnav" else "controls")(
            x["image"], x["goal"], x["speed"]
        )
    repo = str(__import__("pathlib").Path(__file__).resolve().parents[1])
    script = textwrap.dedent(RUN_ALONE.format(repo=repo))
    proc = subprocess.run(
        [sys.executable, "-I", "-c", script],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == head
    out = np.load(tmp_path / "out.npz")
    for size in (32, 48):
        np.testing.assert_allclose(out[str(size)], want[size], atol=1e-5)


def test_export_of_a_non_model_fails_clearly(tmp_path):
    bad = tmp_path / "bad.pt"
    torch.save({"weights": 1}, bad)
    result = CliRunner().invoke(cli, ["export", str(bad), str(tmp_path / "out.ts")])
    assert result.exit_code == 2 and "not a" in result.output


def test_readme_snippet_runs(value_map, artifact, models, capsys):
    exec(
        README,
        {"VALUES": str(value_map[0]), "DATA": str(artifact[0]), "MODEL": str(models["wayptnav"])},
    )
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("50.0 (5, 9, 3, 8)") and lines[1].startswith("20 [")
