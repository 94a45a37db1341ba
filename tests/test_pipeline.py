"""End to end: all four stages on a tiny config, a second run that skips, and kills that resume."""

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

TINY = Path(__file__).parent / "data" / "tiny.yaml"
STAGES = ("compute-values", "generate", "train", "evaluate")


def cli(workspace, *args) -> list[str]:
    """The command line of the CLI on the tiny config in a workspace."""
    return [
        sys.executable,
        "-m",
        "reachnav_cli.main",
        "--config",
        str(TINY),
        "--workspace",
        str(workspace),
        "--quiet",
        *args,
    ]


def reachnav(workspace, *args, check=True, **kwargs):
    """Run the CLI in a fresh process, as a user would."""
    cmd = cli(workspace, *args)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, **kwargs)
    if check and proc.returncode != 0:
        raise AssertionError(f"{' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc


def array_digests(root: Path) -> dict:
    """sha256 of every zarr array's contents under a stage folder, by path (timings excluded)."""
    out = {}
    for meta in sorted(root.rglob("zarr.json")):
        node = zarr.open(str(meta.parent), mode="r")
        if isinstance(node, zarr.Array):
            out[str(meta.parent.relative_to(root))] = hashlib.sha256(
                np.ascontiguousarray(node[...]).tobytes()
            ).hexdigest()
    return out


def unit_digests(root: Path) -> dict:
    """The unit digests that the manifests of a stage folder record, by artifact and unit."""
    return {
        f"{m.parent.name}/{name}": unit["digest"]
        for m in sorted(root.glob("*/manifest.json"))
        for name, unit in json.loads(m.read_text())["units"].items()
    }


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A workspace where the whole pipeline ran once, stage by stage."""
    ws = tmp_path_factory.mktemp("ws")
    outputs = {
        stage: reachnav(ws, "--workers", "2" if stage != "train" else "1", stage).stdout
        for stage in STAGES
    }
    return ws, outputs


def test_all_stages_produce_their_artifacts(finished):
    ws, outputs = finished
    for stage, count in zip(STAGES, (2, 2, 4, 1)):  # training and held-out value maps
        keys = [p for p in (ws / stage).iterdir() if p.is_dir()]
        assert len(keys) == count
        for key in keys:
            manifest = json.loads((key / "manifest.json").read_text())
            assert manifest["stage"] == stage and manifest["config"]["camera"]["width"] == 32
    values = next((ws / "compute-values").iterdir())
    assert any(values.glob("units/ttc-*/values.zarr")) and any(
        values.glob("units/ttr-*/values.zarr")
    )
    for data in (p for p in (ws / "generate").iterdir() if p.is_dir()):
        episodes = [json.loads(line) for line in (data / "episodes.jsonl").read_text().splitlines()]
        assert episodes and all(
            e["outcome"] in ("success", "collision", "timeout") for e in episodes
        )
    assert "experts side by side" in outputs["generate"]
    assert len(list((ws / "generate").glob("compare-*.png"))) == 1
    for model in (ws / "train").iterdir():
        if model.is_dir():
            assert (model / "model.pt").is_file() and (model / "metrics.jsonl").is_file()
    report = next(p for p in (ws / "evaluate").iterdir() if p.is_dir()) / "report.md"
    assert "WayPtNav-ReachabilityCost" in report.read_text()
    for picture in ("difficulty.png", "frequency.png", "trajectories-procedural-2.png"):
        assert (report.parent / "pictures" / picture).stat().st_size > 0
    metrics = json.loads((report.parent / "metrics.json").read_text())
    assert metrics["sweep"]["frequencies_hz"] == [1.0, 4.0]
    assert "report:" in outputs["evaluate"]


def snapshot(root: Path) -> dict:
    """Every file under root (locks aside) with its modification time and size."""
    return {
        str(p.relative_to(root)): (p.stat().st_mtime_ns, p.stat().st_size)
        for p in root.rglob("*")
        if p.is_file() and ".locks" not in p.parts
    }


def test_a_second_run_skips_every_stage_and_writes_nothing(finished):
    ws, _ = finished
    before = snapshot(ws)
    start = time.perf_counter()
    out = reachnav(ws, "--workers", "1", "run").stdout
    assert out.count("done already") == 9  # two values, two datasets, four models, evaluation
    assert time.perf_counter() - start < 60
    status = reachnav(ws, "status").stdout
    assert "missing" not in status and "partial" not in status and status.count("done") == 9
    table = reachnav(ws, "report").stdout
    assert "WayPtNav-ReachabilityCost | ours |" in table and "| paper |" in table
    assert "McNemar" in table and "hard" in table
    assert snapshot(ws) == before  # run, status and report only read


def kill_when(workspace, stage, ready, sig, *args):
    """Start a stage (with extra CLI args), send it a signal once `ready()` holds, return its exit
    code."""
    proc = subprocess.Popen(
        cli(workspace, "--workers", "1", stage, *args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 300
    while not ready() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, f"{stage} finished before it could be interrupted"
    proc.send_signal(sig)
    return proc.wait(60)


def committed(workspace, stage):
    """How many units of a stage are committed."""
    return lambda: len(
        [p for p in (workspace / stage).glob("*/units/*") if not p.name.endswith(".partial")]
    )


def test_killed_stages_resume_to_identical_artifacts(finished, tmp_path):
    reference, _ = finished
    ws = tmp_path / "ws"
    for stage in ("compute-values", "generate"):
        code = kill_when(ws, stage, lambda s=stage: committed(ws, s)() >= 1, signal.SIGKILL)
        assert code == -signal.SIGKILL
        assert not list((ws / stage).glob("*/manifest.json"))  # nothing looks finished
        reachnav(ws, "--workers", "1", stage)
        assert array_digests(ws / stage) == array_digests(reference / stage)


def test_sigterm_stops_with_an_error_and_marks_nothing_done(tmp_path):
    ws = tmp_path / "ws"
    more = ("--set", "tasks.train_per_building=24")  # units enough to outlast the signal
    units = committed(ws, "compute-values")
    code = kill_when(ws, "compute-values", lambda: units() >= 1, signal.SIGTERM, *more)
    assert code == 130
    assert not list((ws / "compute-values").glob("*/manifest.json"))
    reachnav(ws, "--workers", "1", "compute-values", *more)
    assert list((ws / "compute-values").glob("*/manifest.json"))


def test_a_damaged_shard_is_redone(finished, tmp_path):
    import shutil

    ws = tmp_path / "ws"
    shutil.copytree(finished[0], ws)
    data = next(p for p in (ws / "generate").iterdir() if p.is_dir())
    chunk = next(
        p for p in sorted((data / "units").rglob("*")) if p.is_file() and "image" in p.parts
    )
    chunk.write_bytes(chunk.read_bytes()[:5])  # a truncated chunk
    verify = reachnav(ws, "verify", check=False)
    assert verify.returncode != 0 and "DAMAGED" in verify.stdout
    train = reachnav(ws, "train", "--force", check=False)
    assert train.returncode != 0 and "damaged since written: shard-" in train.stderr
    assert "run `reachnav generate` to redo them" in train.stderr
    out = reachnav(ws, "--workers", "1", "generate").stdout
    assert "damaged units" in out
    assert array_digests(ws / "generate") == array_digests(finished[0] / "generate")
    assert reachnav(ws, "verify").returncode == 0


def test_no_stage_reads_a_damaged_value_map_or_model(finished, tmp_path):
    import shutil

    ws = tmp_path / "ws"
    shutil.copytree(finished[0] / "compute-values", ws / "compute-values")
    values = next(  # the training buildings' value maps, which generate reads
        p.parent
        for p in (ws / "compute-values").glob("*/tasks.json")
        if json.loads(p.read_text())[0]["split"] == "train"
    )
    ttc = next(values.glob("units/ttc-*"))
    chunk = next(
        p
        for p in sorted((ttc / "values.zarr" / "value").rglob("*"))
        if p.is_file() and p.name != "zarr.json"
    )
    chunk.unlink()  # a deleted chunk reads as zeros: TTC 0 everywhere in it
    gen = reachnav(ws, "generate", check=False)
    assert gen.returncode == 2 and f"damaged since written: {ttc.name}" in gen.stderr
    assert "run `reachnav compute-values` to redo them" in gen.stderr
    assert not (ws / "generate").exists() or not any((ws / "generate").glob("*/manifest.json"))
    assert "damaged units" in reachnav(ws, "--workers", "1", "compute-values").stdout
    assert array_digests(ws / "compute-values") == array_digests(finished[0] / "compute-values")

    shutil.rmtree(ws)
    shutil.copytree(finished[0], ws)
    model = next(  # the model of an evaluated agent
        m.parent / "model.pt"
        for m in (ws / "train").glob("*/manifest.json")
        if json.loads(m.read_text())["head"] == "wayptnav"
        and json.loads(m.read_text())["expert"] == "reachability"
    )
    model.write_bytes(model.read_bytes()[:-100])  # truncated
    ev = reachnav(ws, "evaluate", "--force", check=False)
    assert ev.returncode == 2 and "damaged since written: model.pt" in ev.stderr
    assert "run `reachnav train` to redo them" in ev.stderr
    verify = reachnav(ws, "verify", check=False)
    assert verify.returncode != 0 and "DAMAGED: model.pt" in verify.stdout


def test_bad_input_is_one_clear_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("train: {epoch: 3}\n")
    proc = subprocess.run(
        [sys.executable, "-m", "reachnav_cli.main", "--config", str(bad), "status"],
        capture_output=True,
        text=True,
        env={**os.environ},
    )
    assert proc.returncode == 2
    assert (
        proc.stderr.strip() == f"reachnav: error: {bad}: unknown key train.epoch "
        "(known: heads, backbone, backbone_weights, image_size, batch_size, lr, weight_decay, "
        "epochs, augment_prob, precision, val_fraction, split_by, seed, replicates)"
    )


def test_no_training_building_is_named_as_the_cause(tmp_path):
    proc = reachnav(tmp_path, "--set", "buildings.train=[]", "generate", check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip() == (
        f"reachnav: error: {TINY}: buildings.train is empty: generate "
        "drives the experts in the training buildings"
    )


def test_a_dask_cluster_makes_the_same_artifacts(finished, tmp_path):
    from distributed import LocalCluster

    ws = tmp_path / "ws"
    with LocalCluster(
        n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        for stage in ("compute-values", "generate"):
            reachnav(ws, stage, "--scheduler", cluster.scheduler_address)
            assert array_digests(ws / stage) == array_digests(finished[0] / stage)
            # the digests in the manifests cover content only: no timing tells the runs apart
            assert unit_digests(ws / stage) == unit_digests(finished[0] / stage)
    assert sorted(p.name for p in (ws / "generate").iterdir() if p.is_dir()) == sorted(
        p.name for p in (finished[0] / "generate").iterdir() if p.is_dir()
    )  # same keys


def test_a_model_of_the_wrong_kind_or_format_fails_clearly(finished, tmp_path):
    from pipelines.stages.common import load_model
    from pipelines.store import StoreError

    models = {
        json.loads((p / "manifest.json").read_text())["head"]: p / "model.pt"
        for p in (finished[0] / "train").iterdir()
        if p.is_dir()
    }
    with pytest.raises(StoreError, match="a wayptnav model, but the agent needs a e2e model"):
        load_model(str(models["wayptnav"]), "e2e")
    bogus = tmp_path / "model.pt"
    bogus.write_bytes(b"not a model")
    with pytest.raises(StoreError, match="not a reachnav model export"):
        load_model(str(bogus), "wayptnav")


def test_an_unwritable_workspace_is_one_clear_line(tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("a file where the workspace's parent folder should be")
    proc = reachnav(blocker / "ws", "compute-values", check=False)
    assert proc.returncode != 0
    assert "compute-values: Not a directory: " + str(blocker) in proc.stderr
    assert len(proc.stderr.splitlines()) == 1


@pytest.mark.parametrize(
    "tasks, needle",
    [
        ([{"building": "procedural-1", "start": [1.0, 1.0, 0.0]}], "task 0: missing field 'goal'"),
        (
            [{"building": "nowhere", "start": [1.0, 1.0, 0.0], "goal": [2.0, 2.0]}],
            "unknown building 'nowhere'",
        ),
        (
            [{"building": "procedural-1", "start": [1.2, 1.2, 0.0], "goal": [0.02, 0.02]}],
            "task procedural-1-0000: goal",
        ),
    ],
)
def test_a_bad_task_file_names_the_task(tmp_path, tasks, needle):
    path = tmp_path / "tasks.json"
    path.write_text(json.dumps(tasks))
    proc = reachnav(tmp_path / "ws", "--tasks", str(path), "compute-values", check=False)
    assert proc.returncode == 2 and needle in proc.stderr, proc.stderr
    assert not list((tmp_path / "ws").glob("compute-values/*/manifest.json"))


def test_split_by_building_and_training_tasks(tmp_path):
    room = "width_m: 6, height_m: 5, corridor: false, min_room_m: 2.5"
    sets = {
        "buildings.train": f"[{{procedural: {{seed: 1, {room}}}}}, "
        f"{{procedural: {{seed: 3, {room}}}}}]",
        "train.split_by": "building",
        "train.heads": "[wayptnav]",
        "generate.experts": "[reachability]",
        "evaluate.sweep_hz": "[]",
        "evaluate.agents": "[wayptnav-reachability, expert-reachability]",
        "evaluate.train_tasks": "3",
    }
    args = [a for k, v in sets.items() for a in ("--set", f"{k}={v}")]
    reachnav(tmp_path, *args, "--workers", "2", "run")
    model = json.loads(next((tmp_path / "train").glob("*/manifest.json")).read_text())
    split, summary = model["split"], model["summary"]
    assert split["by"] == "building" and split["val_buildings"] == ["procedural-3"]
    data_manifest = next((tmp_path / "generate").glob("*/manifest.json"))
    data = json.loads(data_manifest.read_text())
    val = {s["path"] for s in data["shards"] if s["buildings"] == ["procedural-3"] and s["samples"]}
    assert {
        Path(p).relative_to(data_manifest.parent).as_posix() for p in split["val_shards"]
    } == val
    assert summary["val_samples"] == sum(s["samples"] for s in data["shards"] if s["path"] in val)
    assert summary["train_samples"] + summary["val_samples"] == data["samples"]
    metrics = json.loads(next((tmp_path / "evaluate").glob("*/metrics.json")).read_text())
    on_train = metrics["training_tasks"]
    assert on_train["meta"]["tasks"] == 3 and on_train["meta"]["split"] == "train"
    ids = {e["task_id"] for e in on_train["episodes"]["WayPtNav-ReachabilityCost"]}
    assert {i.rsplit("-", 1)[0] for i in ids} == {"procedural-1", "procedural-3"}
    assert (
        "Closed loop on training tasks"
        in next((tmp_path / "evaluate").glob("*/report.md")).read_text()
    )


def test_another_cap_works_end_to_end(tmp_path):
    from pipelines.api import open_value_map

    sets = ["--set", "values.cap=50", "--set", "generate.experts=[reachability]"]
    reachnav(tmp_path, *sets, "--workers", "2", "compute-values")
    out = reachnav(tmp_path, *sets, "--workers", "2", "generate").stdout
    values = next((tmp_path / "compute-values").glob("*/manifest.json")).parent
    for path in values.glob("units/*/values.zarr"):
        vmap = open_value_map(path)
        assert vmap.cap == 50.0 and float(vmap.function.values.max()) <= 50.0
    tasks = json.loads((values / "manifest.json").read_text())["tasks"]
    assert all(t["reachable"] == (t["start_ttr"] < 0.999 * 50.0) for t in tasks)
    assert "samples" in out and any((tmp_path / "generate").glob("*/manifest.json"))


def statuses(workspace, *args) -> dict:
    """(stage, variant) -> state from `reachnav status`."""
    out = {}
    for line in reachnav(workspace, *args, "status").stdout.splitlines():
        cols = line.split()
        out[(cols[0], cols[1] if len(cols) == 4 else "")] = cols[-1]
    return out


def test_a_new_held_out_building_redoes_only_its_value_maps_and_the_evaluation(finished):
    ws, _ = finished
    room = "width_m: 6, height_m: 5, corridor: false, min_room_m: 2.5"
    more = (
        f"buildings.test=[{{procedural: {{seed: 2, {room}}}}}, {{procedural: {{seed: 4, {room}}}}}]"
    )
    states = statuses(ws, "--set", more)
    to_do = {row for row, state in states.items() if state != "done"}
    assert to_do == {("compute-values", "test:dstb"), ("evaluate", "")}
    assert len(states) == 9  # every training-side artifact is listed, and done


def write_room_map(folder: Path) -> Path:
    """A 6 x 5 m ROS map (0.05 m cells): walls around and across, a 1.2 m door in the middle."""
    free = np.full((100, 120), 254, np.uint8)
    free[:3, :], free[-3:, :], free[:, :3], free[:, -3:] = 0, 0, 0, 0
    free[:38, 58:62], free[62:, 58:62] = 0, 0  # the dividing wall at x = 3 m
    (folder / "room.pgm").write_bytes(b"P5\n120 100\n255\n" + free.tobytes())
    yaml = "image: room.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
    (folder / "room.yaml").write_text(yaml + "occupied_thresh: 0.65\nfree_thresh: 0.2\n")
    return folder / "room.yaml"


def test_a_trained_policy_is_evaluated_in_a_ros_map_it_was_never_configured_with(
    finished, tmp_path
):
    ws = tmp_path / "ws"
    shutil.copytree(finished[0], ws)
    before = statuses(ws)
    tasks = [
        {"building": "room", "start": [1.0, 1.2, 0.0], "goal": [4.8, 2.5]},
        {"building": "room", "start": [1.0, 3.8, 0.0], "goal": [2.2, 3.0]},
    ]
    (tmp_path / "tasks.json").write_text(json.dumps(tasks))
    model = next(
        m
        for m in (ws / "train").glob("*/manifest.json")
        if (json.loads(m.read_text())["head"], json.loads(m.read_text())["expert"])
        == ("wayptnav", "reachability")
    )
    reachnav(ws, "export", str(model.parent / "model.pt"), str(tmp_path / "scripted.pt"))
    out = reachnav(
        ws,
        "evaluate",
        "--model",
        "wayptnav-reachability",
        "--model",
        f"scripted={tmp_path / 'scripted.pt'}",
        "--building",
        str(write_room_map(tmp_path)),
        "--tasks",
        str(tmp_path / "tasks.json"),
    ).stdout
    assert "compute-values [test:dstb]" in out and "on 2 held-out tasks" in out
    report = Path(out.split("report: ")[-1].strip())
    metrics = json.loads((report.parent / "metrics.json").read_text())
    eager, scripted = (
        metrics["episodes"][a] for a in ("WayPtNav-ReachabilityCost", "policy-scripted")
    )
    assert set(metrics["episodes"]) == {
        "expert-reachability",
        "WayPtNav-ReachabilityCost",
        "policy-scripted",
    }
    assert all(
        len(eps) == 2 and {e["building"] for e in eps} == {"room"}
        for eps in metrics["episodes"].values()
    )
    assert [e["outcome"] for e in eager] == [
        e["outcome"] for e in scripted
    ]  # one network, two formats
    assert "policy-scripted" in report.read_text()
    assert (report.parent / "pictures" / "trajectories-room.png").stat().st_size > 0
    assert (
        statuses(ws) == before
    )  # the configured run's artifacts, training side and all, untouched


def test_train_says_it_redoes_a_model_whose_manifest_was_damaged(finished, tmp_path):
    ws = tmp_path / "ws"
    shutil.copytree(finished[0], ws)
    manifest = next((ws / "train").glob("*/manifest.json"))
    manifest.write_text(manifest.read_text()[:50])
    out = reachnav(ws, "--workers", "1", "train").stdout
    assert f"{manifest.parent.name}: " in out and "redone after a damaged manifest" in out
    assert out.count("redone after") == 1 and out.count("done already") == 3


def test_two_workers_train_the_models_side_by_side_to_the_same_losses(finished, tmp_path):
    ws = tmp_path / "ws"
    shutil.copytree(finished[0], ws)
    shutil.rmtree(ws / "train")
    out = reachnav(ws, "--workers", "2", "train").stdout
    assert out.count("steps, val loss") == 4
    losses = {}
    for root in (finished[0], ws):
        for m in sorted((root / "train").glob("*/manifest.json")):
            losses.setdefault(m.parent.name, []).append(
                json.loads(m.read_text())["summary"]["final_val_loss"]
            )
    # the same keys and, one thread each instead of two in one process, the same training
    assert all(len(pair) == 2 for pair in losses.values()) and len(losses) == 4
    for one_process, side_by_side in losses.values():
        assert side_by_side == pytest.approx(one_process, rel=1e-3)
