"""Both heads learn the synthetic task, exact resume, exports, early errors, 2-process DDP,
bfloat16 autocast."""

import json
import os
import socket

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp

from pipelines.datasets import DatasetError
from pipelines.learning.checkpoints import last_checkpoint, load_checkpoint
from pipelines.learning.data import shard_episodes, split_by_episode
from pipelines.learning.models import BackboneWeightsError, ModelConfig, NavNet
from pipelines.learning.training import TrainSpec, _loss, bf16_autocast, load_exported, train

torch.set_num_threads(1)  # shared 2-core machine: one thread avoids OpenMP spin contention

FAST = {
    "image_size": 32,
    "batch_size": 16,
    "lr": 3e-3,
    "augment_prob": 0.0,
    "seed": 0,
    "precision": "fp32",
}


@pytest.fixture(scope="module")
def split(shards):
    return split_by_episode(shard_episodes(shards[0]), 0.2, seed=0)


@pytest.mark.parametrize("head", ["wayptnav", "e2e"])
def test_learns_well_below_the_mean_baseline(head, shards, split, tmp_path):
    paths, stats = shards
    summary = train(
        TrainSpec(head=head, epochs=8, **FAST),
        paths,
        paths,
        stats,
        tmp_path,
        progress=False,
        split=split,
    )
    rows = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in rows] == list(range(1, 9))
    assert {"train_loss", "val_loss", "val_loss_mean_baseline"} <= set(rows[0])
    assert summary["train_samples"] == 160 and summary["val_samples"] == 40
    assert summary["final_val_loss"] < 0.4 * summary["val_loss_mean_baseline"]
    assert (tmp_path / "loss_curve.png").stat().st_size > 1000
    model = load_exported(tmp_path / "model.pt")
    assert model.exported["head"] == head and model.exported["format_version"] == 1
    assert model.exported["split"]["val_episodes"] == split["val_episodes"]
    out = model.predict(
        torch.zeros(2, 32, 32, 3, dtype=torch.uint8), torch.zeros(2, 2), torch.zeros(2, 2)
    )
    assert out.shape == ((2, 3) if head == "wayptnav" else (2, 5, 2))


def test_auto_precision_takes_bfloat16_where_the_device_runs_it_natively():
    native = torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported()
    assert bf16_autocast("cpu", "auto") == native
    assert bf16_autocast("cuda:0", "auto") and bf16_autocast("cpu", "bf16")
    assert not bf16_autocast("cuda", "fp32")
    with pytest.raises(ValueError, match="train.precision 'half': expected auto, bf16 or fp32"):
        bf16_autocast("cpu", "half")


def test_bf16_runs_the_backbone_in_bfloat16_and_still_learns(shards, split, tmp_path):
    paths, stats = shards
    model = NavNet(ModelConfig(image_size=32), stats)
    seen = []
    model.backbone.register_forward_hook(lambda _m, _i, out: seen.append(out.dtype))
    batch = {
        "image": torch.zeros(4, 3, 32, 32),
        "goal": torch.zeros(4, 2),
        "speed": torch.zeros(4, 2),
        "target": torch.zeros(4, 3),
    }
    losses = [_loss(model, batch, "cpu", bf16, None, None) for bf16 in (True, False)]
    assert seen == [torch.bfloat16, torch.float32]
    assert all(loss.dtype == torch.float32 for loss in losses)
    assert all(p.dtype == torch.float32 for p in model.parameters())  # weights stay float32
    spec = TrainSpec(head="wayptnav", epochs=8, **{**FAST, "precision": "bf16"})
    summary = train(spec, paths, paths, stats, tmp_path, progress=False, split=split)
    assert summary["bf16_autocast"]
    assert summary["final_val_loss"] < 0.4 * summary["val_loss_mean_baseline"]


def test_mean_baseline_is_the_variance_of_normalised_targets(shards, split, tmp_path):
    paths, stats = shards
    summary = train(
        TrainSpec(max_steps=1, **FAST), paths, paths, stats, tmp_path, progress=False, split=split
    )
    ep = shard_episodes(paths)
    wp = _waypoints(paths)
    train_wp, val_wp = (
        wp[np.isin(ep, split["train_episodes"])],
        wp[np.isin(ep, split["val_episodes"])],
    )

    def enc(w):  # the documented target space: standardised x, y and (cos, sin) of theta
        m, s = np.array(stats["waypoint"]["mean"][:2]), np.array(stats["waypoint"]["std"][:2])
        return np.column_stack([(w[:, :2] - m) / s, np.cos(w[:, 2]), np.sin(w[:, 2])])

    expected = ((enc(val_wp) - enc(train_wp).mean(0)) ** 2).mean()
    assert summary["val_loss_mean_baseline"] == pytest.approx(expected, rel=1e-5)


def _waypoints(paths):
    from pipelines.datasets import open_shard

    return np.concatenate([open_shard(p).column("waypoint") for p in paths])


def test_resume_after_a_kill_equals_an_uninterrupted_run(shards, split, tmp_path):
    paths, stats = shards
    spec = TrainSpec(max_steps=14, checkpoint_every=3, **{**FAST, "augment_prob": 0.5})
    full = train(spec, paths, paths, stats, tmp_path / "a", progress=False, split=split)
    halted = train(
        spec, paths, paths, stats, tmp_path / "b", progress=False, split=split, halt_after=13
    )
    assert halted == {"halted": True, "steps": 13}
    assert (
        last_checkpoint(tmp_path / "b").name == "step-000012.pt"
    )  # 10 steps/epoch: epoch 1 end, then 12
    resumed = train(spec, paths, paths, stats, tmp_path / "b", progress=False, split=split)
    assert resumed["steps"] == full["steps"] == 14 and resumed["resumed_from"].endswith(
        "step-000012.pt"
    )
    a, b = (
        load_checkpoint(last_checkpoint(tmp_path / "a")),
        load_checkpoint(last_checkpoint(tmp_path / "b")),
    )
    assert a["position"] == b["position"] and a["position"]["step"] == 14
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    for sa, sb in zip(a["optimizer"]["state"].values(), b["optimizer"]["state"].values()):
        assert all(torch.equal(sa[k], sb[k]) for k in sa)
    ra = [json.loads(x) for x in (tmp_path / "a" / "metrics.jsonl").read_text().splitlines()]
    rb = [json.loads(x) for x in (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()]
    assert [(r["epoch"], r["train_loss"], r["val_loss"]) for r in ra] == [
        (r["epoch"], r["train_loss"], r["val_loss"]) for r in rb
    ]
    assert (tmp_path / "b" / "checkpoints" / "LAST").read_text().strip() == "step-000014.pt"


def test_errors_before_training(shards, waypoint_only_shard, split, tmp_path):
    paths, stats = shards
    wp_path, wp_stats = waypoint_only_shard
    with pytest.raises(DatasetError, match="no 'controls'.*e2e"):
        train(
            TrainSpec(head="e2e", max_steps=1, **FAST),
            [wp_path],
            [wp_path],
            wp_stats,
            tmp_path / "a",
            progress=False,
        )
    with pytest.raises(DatasetError, match="validation split is empty"):
        train(
            TrainSpec(max_steps=1, **FAST),
            paths,
            paths,
            stats,
            tmp_path / "b",
            progress=False,
            split={"train_episodes": split["train_episodes"], "val_episodes": [999]},
        )
    torch.save({"conv1.weight": torch.zeros(1)}, tmp_path / "w.pth")
    with pytest.raises(BackboneWeightsError, match="w.pth"):
        train(
            TrainSpec(max_steps=1, backbone_weights=str(tmp_path / "w.pth"), **FAST),
            paths,
            paths,
            stats,
            tmp_path / "c",
            progress=False,
        )
    assert not any((tmp_path / d).exists() for d in "abc")  # nothing written before the checks


def _ddp_worker(rank, world, port, paths, stats, out_dir, result_dir):
    os.environ.update(
        MASTER_ADDR="127.0.0.1",
        MASTER_PORT=str(port),
        RANK=str(rank),
        WORLD_SIZE=str(world),
        LOCAL_RANK=str(rank),
    )
    torch.set_num_threads(1)
    spec = TrainSpec(epochs=1, device="cpu", **{**FAST, "batch_size": 8})
    summary = train(spec, paths, paths, stats, out_dir, progress=False)
    with open(os.path.join(result_dir, f"rank{rank}.json"), "w") as fh:
        json.dump({"summary": summary}, fh)


def test_ddp_two_cpu_processes(shards, tmp_path, monkeypatch):
    paths, stats = shards
    here = os.path.dirname(__file__)  # spawned children must import this module to find the worker
    root = os.path.dirname(os.path.dirname(here))
    monkeypatch.syspath_prepend(root)  # spawn hands the parent's sys.path to the children
    monkeypatch.syspath_prepend(here)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(
        _ddp_worker,
        args=(2, port, paths, stats, str(tmp_path / "run"), str(tmp_path)),
        nprocs=2,
        join=True,
    )
    r0 = json.loads((tmp_path / "rank0.json").read_text())["summary"]
    r1 = json.loads((tmp_path / "rank1.json").read_text())["summary"]
    # batch_size is the global batch: two processes take the steps one process takes
    one = train(
        TrainSpec(epochs=1, device="cpu", **{**FAST, "batch_size": 8}),
        paths,
        paths,
        stats,
        tmp_path / "one",
        progress=False,
    )
    assert r0["world_size"] == r1["world_size"] == 2
    assert r0["steps"] == r1["steps"] == one["steps"] == 200 // 8
    assert r0["final_val_loss"] == pytest.approx(r1["final_val_loss"])  # all-reduced validation
    assert (tmp_path / "run" / "model.pt").exists() and (
        tmp_path / "run" / "metrics.jsonl"
    ).exists()


def test_a_warm_start_begins_from_the_exported_weights(shards, split, tmp_path):
    from pipelines.learning.checkpoints import CheckpointError

    paths, stats = shards
    spec = TrainSpec(head="wayptnav", epochs=1, **FAST)
    first = tmp_path / "first" / "model.pt"
    train(spec, paths, paths, stats, first.parent, progress=False, split=split)
    kw = {"progress": False, "split": split}
    warm = train(spec, paths, paths, stats, tmp_path / "warm", init_from=str(first), **kw)
    cold = train(spec, paths, paths, stats, tmp_path / "cold", **kw)
    assert warm["final_val_loss"] < cold["final_val_loss"]  # two epochs' training, not one
    assert load_exported(tmp_path / "warm" / "model.pt").exported["init_from"] == str(first)
    assert "init_from" not in load_exported(first).exported  # a plain export as before
    e2e = TrainSpec(head="e2e", epochs=1, **FAST)
    with pytest.raises(CheckpointError, match="another config"):
        train(e2e, paths, paths, stats, tmp_path / "bad", init_from=str(first), **kw)
