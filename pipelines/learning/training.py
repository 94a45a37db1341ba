"""Training: MSE + Adam over shard datasets, resumable checkpoints, epoch metrics, DDP, export."""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass
from itertools import islice
from pathlib import Path

import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, DistributedSampler, Sampler, Subset
from tqdm import tqdm

from pipelines.config import TrainConfig
from pipelines.datasets import DatasetError
from pipelines.learning.augment import AugmentSpec, augment
from pipelines.learning.checkpoints import (
    CheckpointError,
    last_checkpoint,
    load_checkpoint,
    plain,
    safe_load,
    save_checkpoint,
)
from pipelines.learning.data import TARGET, ShardDataset
from pipelines.learning.models import ModelConfig, NavNet
from pipelines.store import LOSS_PLOT, MODEL_FILE, PARTIAL, TRAIN_METRICS

IN_MEMORY_BYTES = 2 << 30  # datasets up to this size are read into memory once
EXPORT_FORMAT = "reachnav.navnet"
EXPORT_VERSION = 1


@dataclass(frozen=True)
class TrainSpec:
    """Plain training arguments (the config's defaults: docs/paper.md's batch 48, Adam lr 1e-4,
    weight decay 1e-6)."""

    head: str = "wayptnav"
    backbone: str = TrainConfig.backbone
    image_size: int | None = None  # None: the backbone's default (small 64, resnet50 224)
    batch_size: int = TrainConfig.batch_size
    lr: float = TrainConfig.lr
    weight_decay: float = TrainConfig.weight_decay
    epochs: int = TrainConfig.epochs
    max_steps: int | None = None  # overrides epochs when given
    seed: int = TrainConfig.seed
    augment_prob: float = TrainConfig.augment_prob
    num_workers: int = 0
    device: str = "auto"  # 'auto' | 'cpu' | 'cuda' | 'cuda:N'
    backbone_weights: str | None = None
    checkpoint_every: int = 500  # steps; a checkpoint is also written at every epoch end
    precision: str = TrainConfig.precision  # see bf16_autocast


class _Skip(Sampler):
    """A sampler without its first `skip` indices (resuming inside an epoch)."""

    def __init__(self, base: Sampler, skip: int):
        self.base, self.skip = base, skip

    def __iter__(self):
        return islice(iter(self.base), self.skip, None)

    def __len__(self) -> int:
        return max(0, len(self.base) - self.skip)


@dataclass
class _Dist:
    """Process-group facts of this process."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0
    owns_group: bool = False


def _setup_dist(device: str) -> _Dist:
    """Join the torchrun process group when WORLD_SIZE > 1 (gloo on the CPU, nccl on CUDA)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return _Dist()
    owns = not dist.is_initialized()
    if owns:
        dist.init_process_group("nccl" if device.startswith("cuda") else "gloo")
    return _Dist(
        dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0")), owns
    )


def local_batch(batch_size: int, world: int) -> int:
    """Each process's share of the global batch, so that N processes train the model one does."""
    if batch_size % world:
        raise ValueError(
            f"batch size {batch_size} is the global batch: it must divide evenly "
            f"among the {world} processes"
        )
    return batch_size // world


def _device(spec: TrainSpec, local_rank: int) -> str:
    """Resolve 'auto' to cuda:LOCAL_RANK when a GPU is present, else cpu."""
    if spec.device == "auto":
        return f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu"
    if spec.device == "cuda":
        return f"cuda:{local_rank}"
    return spec.device


def _check_stats(stats: dict, head: str) -> None:
    """The statistics must cover the inputs and the head's target."""
    need = ["image", "goal", "speed", TARGET[head]]
    missing = [k for k in need if k not in stats or "mean" not in stats[k]]
    if missing:
        raise DatasetError(
            f"normalisation statistics lack {missing} (have {sorted(stats)}) for head '{head}'"
        )


def _datasets(spec: TrainSpec, train_shards, val_shards, split: dict | None):
    """Train and validation datasets; clear errors for a wrong kind of dataset or an empty split."""
    train_eps = split.get("train_episodes") if split else None
    val_eps = split.get("val_episodes") if split else None
    train_ds = ShardDataset(train_shards, spec.head, train_eps)
    val_ds = ShardDataset(val_shards, spec.head, val_eps)
    for name, ds in (("training", train_ds), ("validation", val_ds)):
        if len(ds) == 0:
            raise DatasetError(
                f"the {name} split is empty ({len(ds.paths)} shards, episode filter applied)"
            )
    if train_ds.image_shape != val_ds.image_shape or train_ds.target_shape != val_ds.target_shape:
        raise DatasetError("training and validation shards have different image or target shapes")
    if train_ds.nbytes() + val_ds.nbytes() <= IN_MEMORY_BYTES:  # no chunk reads per batch
        train_ds.load(), val_ds.load()
    return train_ds, val_ds


def _mean_baseline(model: NavNet, train_ds: ShardDataset, val_ds: ShardDataset) -> float:
    """Validation MSE (normalised target space) of always predicting the training target mean."""
    with torch.no_grad():
        t = model.encode(torch.from_numpy(train_ds.targets()).float())
        v = model.encode(torch.from_numpy(val_ds.targets()).float())
    return float(((v - t.mean(0)) ** 2).mean())


def _loader(
    ds, batch: int, sampler, workers: int, seed: int, pin: bool, drop_last: bool
) -> DataLoader:
    """A DataLoader with its own generator (keeps the global RNG untouched, for exact resumes)."""
    return DataLoader(
        ds,
        batch_size=batch,
        sampler=sampler,
        num_workers=workers,
        drop_last=drop_last,
        pin_memory=pin,
        generator=torch.Generator().manual_seed(seed),
        persistent_workers=False,
    )


def _to(batch: dict, device: str) -> dict:
    """Move a batch to the device."""
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def bf16_autocast(device: str, precision: str) -> bool:
    """Whether training on device runs under bfloat16 autocast: 'bf16', or 'auto' where the
    device has native bfloat16 (CUDA; a CPU with AVX512-BF16 or AMX, else emulated and slower)."""
    if precision not in ("auto", "bf16", "fp32"):
        raise ValueError(f"train.precision '{precision}': expected auto, bf16 or fp32")
    if precision != "auto":
        return precision == "bf16"
    if device.startswith("cuda"):
        return True
    probes = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    return any(getattr(torch.cpu, name, lambda: False)() for name in probes)


def _loss(
    model, batch: dict, device: str, bf16: bool, aug: AugmentSpec | None, gen
) -> torch.Tensor:
    """MSE in the normalised target space (images distorted when aug is given)."""
    core = model.module if hasattr(model, "module") else model
    image = batch["image"]
    if aug is not None:
        image = augment(image.permute(0, 3, 1, 2).float() / 255.0, aug, gen)
    kind = "cuda" if device.startswith("cuda") else "cpu"
    with torch.autocast(kind, dtype=torch.bfloat16, enabled=bf16):
        out = model(image, batch["goal"], batch["speed"])
    return torch.mean((out.float() - core.encode(batch["target"].float())) ** 2)


def _validate(model, val_ds, spec: TrainSpec, device: str, d: _Dist) -> float:
    """Mean validation MSE over all ranks (each rank takes every world-th sample)."""
    model.eval()
    subset = Subset(val_ds, list(range(d.rank, len(val_ds), d.world)))
    loader = _loader(
        subset,
        spec.batch_size,
        None,
        0 if val_ds.in_memory else spec.num_workers,
        spec.seed,
        device != "cpu",
        False,
    )
    sums = torch.zeros(2, dtype=torch.float64, device=device)
    bf16 = bf16_autocast(device, spec.precision)
    with torch.no_grad():
        for batch in loader:
            batch = _to(batch, device)
            n = batch["image"].shape[0]
            loss = _loss(model, batch, device, bf16, None, None).item()
            sums += torch.tensor([loss * n, n], device=device)
    if d.world > 1:
        dist.all_reduce(sums)
    model.train()
    return float(sums[0] / sums[1])


def _rng_state(device: str) -> dict:
    """Global torch RNG states (CPU and, when used, CUDA)."""
    state = {"cpu": torch.get_rng_state()}
    if device.startswith("cuda"):
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def _set_rng_state(state: dict, device: str) -> None:
    """Restore _rng_state output."""
    torch.set_rng_state(state["cpu"])
    if "cuda" in state and device.startswith("cuda"):
        torch.cuda.set_rng_state(state["cuda"], device)


def _gather(obj, d: _Dist) -> list:
    """One object per rank (only rank 0's view matters)."""
    if d.world == 1:
        return [obj]
    out = [None] * d.world
    dist.all_gather_object(out, obj)
    return out


def plot_loss_curve(metrics_path, png_path) -> None:
    """Train / validation / mean-baseline loss per epoch, drawn from metrics.jsonl."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [
        json.loads(line) for line in Path(metrics_path).read_text().splitlines() if line.strip()
    ]
    fig, ax = plt.subplots(figsize=(6, 4))
    ep = [r["epoch"] for r in rows]
    for key, style in (("train_loss", "-o"), ("val_loss", "-s"), ("val_loss_mean_baseline", "--")):
        ax.plot(ep, [r[key] for r in rows], style, label=key)
    ax.set(xlabel="epoch", ylabel="MSE (normalised targets)", yscale="log", title="training")
    ax.legend()
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)


def export_model(path, model: NavNet, stats: dict, extra: dict) -> None:
    """Write a self-describing model file: format, version, config, head, stats, weights, extras.

    Only tensors and plain data (checkpoints.plain), so load_exported reads it with weights_only.
    """
    payload = {
        "format": EXPORT_FORMAT,
        "format_version": EXPORT_VERSION,
        "config": model.config.to_dict(),
        "head": model.config.head,
        "stats": stats,
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        **extra,
    }
    payload = plain(payload, "model export")
    tmp = Path(str(path) + PARTIAL)
    torch.save(payload, tmp)
    os.replace(tmp, path)


def load_exported(path, device: str = "cpu") -> NavNet:
    """A model from export_model in eval mode; its metadata (without weights) is `model.exported`.

    Read with weights_only=True: a file holding anything but tensors and plain data is refused
    (CheckpointError) without running any of it.
    """
    payload = safe_load(path, "model export", map_location=device)
    if not isinstance(payload, dict) or payload.get("format") != EXPORT_FORMAT:
        raise CheckpointError(f"{path}: not a {EXPORT_FORMAT} export")
    if payload["format_version"] > EXPORT_VERSION:
        raise CheckpointError(
            f"{path}: format version {payload['format_version']} is newer than {EXPORT_VERSION}"
        )
    model = NavNet(ModelConfig(**payload["config"]), payload["stats"])
    model.load_state_dict(payload["state_dict"])
    model.exported = {k: v for k, v in payload.items() if k != "state_dict"}
    return model.to(device).eval()


RUN_KNOBS = (
    "num_workers",
    "device",
    "checkpoint_every",
    "epochs",
    "max_steps",
)  # may change on resume


def _fixed(spec: dict) -> dict:
    """The spec fields a resumed run must share with its checkpoint."""
    return {k: v for k, v in spec.items() if k not in RUN_KNOBS}


def _resume(
    out_dir, spec: TrainSpec, config: ModelConfig, model, opt, gen, device: str, d: _Dist
) -> dict:
    """Restore a run from its LAST checkpoint; returns the loop position (fresh run: zeros)."""
    path = last_checkpoint(out_dir)
    if path is None:
        return {
            "step": 0,
            "epoch": 0,
            "loss_sum": 0.0,
            "loss_steps": 0,
            "history": [],
            "from": None,
        }
    ck = load_checkpoint(path)
    if _fixed(ck["spec"]) != _fixed(asdict(spec)) or ck["config"] != config.to_dict():
        raise CheckpointError(f"{path}: checkpoint of a different spec/config; use another out_dir")
    model.load_state_dict(ck["model"])
    opt.load_state_dict(ck["optimizer"])
    ranks = ck["rng"]
    mine = ranks[d.rank] if len(ranks) == d.world else ranks[0]
    _set_rng_state(mine["torch"], device)
    gen.set_state(mine["augment"])
    return {**ck["position"], "history": ck["history"], "from": str(path)}


def _save(
    out_dir, spec, config, model, opt, gen, device, d: _Dist, position: dict, history
) -> None:
    """Checkpoint (rank 0 writes; all ranks contribute RNG states)."""
    rng = _gather({"torch": _rng_state(device), "augment": gen.get_state()}, d)
    if d.rank == 0:
        rng = [
            {"torch": {k: v.cpu() for k, v in r["torch"].items()}, "augment": r["augment"]}
            for r in rng
        ]
        core = model.module if hasattr(model, "module") else model
        state = {
            "spec": asdict(spec),
            "config": config.to_dict(),
            "model": core.state_dict(),
            "optimizer": opt.state_dict(),
            "rng": rng,
            "position": position,
            "history": list(history),
        }
        save_checkpoint(out_dir, position["step"], state)


def train(
    spec: TrainSpec,
    train_shards,
    val_shards,
    stats: dict,
    out_dir,
    progress: bool = True,
    split: dict | None = None,
    halt_after: int | None = None,
    init_from: str | None = None,
) -> dict:
    """Train (or resume training in out_dir) and export out_dir/model.pt; returns a summary dict.

    split: optional split_by_episode result applied to the shard lists (recorded in the export).
    halt_after: stop after this many steps of this call without saving, as a kill would (tests).
    init_from: an exported model of the same config whose weights a fresh run starts from (a
    warm start; the optimiser starts afresh); a resumed run takes its checkpoint's instead.
    """
    out_dir = Path(out_dir)
    d = _setup_dist(
        spec.device if spec.device != "auto" else ("cuda" if torch.cuda.is_available() else "cpu")
    )
    try:
        return _train(
            spec,
            train_shards,
            val_shards,
            stats,
            out_dir,
            progress,
            split,
            halt_after,
            d,
            init_from,
        )
    finally:
        if d.owns_group:
            dist.destroy_process_group()


@dataclass
class _Run:
    """What one training run carries from step to step."""

    spec: TrainSpec
    d: _Dist
    device: str
    out_dir: Path
    train_ds: ShardDataset
    val_ds: ShardDataset
    config: ModelConfig
    per_rank: int  # this process's share of the global batch
    spe: int  # steps per epoch
    total: int  # steps in all
    model: NavNet
    net: torch.nn.Module  # the model, wrapped for DDP under torchrun
    opt: torch.optim.Optimizer
    gen: torch.Generator
    aug: AugmentSpec | None
    baseline: float
    pos: dict  # step, epoch and the running loss, as checkpoints store them
    history: list
    resumed_from: str | None
    step: int = 0
    done_now: int = 0  # steps taken by this call (halt_after counts these)


def _train(
    spec, train_shards, val_shards, stats, out_dir, progress, split, halt_after, d: _Dist, init_from
) -> dict:
    """train() inside the process group: set up (or resume), run the epochs, export."""
    run = _setup(spec, train_shards, val_shards, stats, out_dir, split, d, init_from)
    bar = tqdm(
        total=run.total,
        initial=run.step,
        disable=not progress or d.rank != 0,
        desc=f"train {spec.head}",
    )
    timing = {"wait": 0.0, "compute": 0.0, "samples": 0}
    run.net.train()
    with bar:
        for epoch in range(run.pos["epoch"], math.ceil(run.total / run.spe)):
            if _epoch(run, epoch, bar, timing, halt_after):
                return {"halted": True, "steps": run.step}
            _end_epoch(run, epoch)
            if run.step >= run.total:
                break
    summary = _summary(run, timing, split)
    if d.rank == 0:
        plot_loss_curve(out_dir / TRAIN_METRICS, out_dir / LOSS_PLOT)
        extra = {
            "spec": asdict(spec),
            "split": split,
            "summary": summary,
            "train_shards": list(map(str, train_shards)),
            "val_shards": list(map(str, val_shards)),
            **({"init_from": init_from} if init_from else {}),  # a plain run's export as before
        }
        export_model(out_dir / MODEL_FILE, run.model, stats, extra)
    return summary


def _setup(spec, train_shards, val_shards, stats, out_dir, split, d: _Dist, init_from=None) -> _Run:
    """Datasets, model, optimiser and RNG streams, restored from the last checkpoint if any."""
    device = _device(spec, d.local_rank)
    train_ds, val_ds = _datasets(spec, train_shards, val_shards, split)
    _check_stats(stats, spec.head)
    horizon = train_ds.target_shape[0] if spec.head == "e2e" else ModelConfig().horizon
    config = ModelConfig(spec.head, spec.backbone, spec.image_size, horizon)
    per_rank = local_batch(spec.batch_size, d.world)
    spe = len(DistributedSampler(train_ds, d.world, d.rank, drop_last=True)) // per_rank
    if spe == 0:
        raise DatasetError(
            f"{len(train_ds)} training samples over {d.world} ranks: "
            f"fewer than batch {spec.batch_size}"
        )
    total = spec.max_steps if spec.max_steps is not None else spec.epochs * spe
    torch.manual_seed(spec.seed)
    model = NavNet(config, stats, spec.backbone_weights)  # weights errors surface here
    if init_from is not None:
        _warm_start(model, init_from)
    baseline = _mean_baseline(model, train_ds, val_ds)
    model = model.to(device)
    opt = torch.optim.Adam(model.parameters(), lr=spec.lr, weight_decay=spec.weight_decay)
    gen = torch.Generator().manual_seed(spec.seed * 1000 + d.rank)
    torch.manual_seed(spec.seed * 1000 + d.rank + 1)  # per-rank dropout streams
    pos = _resume(out_dir, spec, config, model, opt, gen, device, d)
    history, resumed_from = pos.pop("history"), pos.pop("from")
    if d.rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
        _write_metrics(out_dir, history)
    net = torch.nn.parallel.DistributedDataParallel(model) if d.world > 1 else model
    if device.startswith("cuda"):
        torch.backends.cudnn.benchmark = True
    aug = AugmentSpec(prob=spec.augment_prob) if spec.augment_prob > 0 else None
    return _Run(
        spec,
        d,
        device,
        out_dir,
        train_ds,
        val_ds,
        config,
        per_rank,
        spe,
        total,
        model,
        net,
        opt,
        gen,
        aug,
        baseline,
        pos,
        history,
        resumed_from,
        step=pos["step"],
    )


def _warm_start(model: NavNet, path: str) -> None:
    """Load an exported model's weights into a model of the same config."""
    source = load_exported(path)
    if source.config != model.config:
        raise CheckpointError(f"{path}: a model of another config, cannot warm-start from it")
    model.load_state_dict(source.state_dict())


def _epoch(run: _Run, epoch: int, bar, timing: dict, halt_after: int | None) -> bool:
    """The optimiser steps of one epoch (from where a resumed run stopped); True if halted."""
    spec, d = run.spec, run.d
    sampler = DistributedSampler(
        run.train_ds, d.world, d.rank, shuffle=True, seed=spec.seed, drop_last=True
    )
    sampler.set_epoch(epoch)
    loader = _loader(
        run.train_ds,
        run.per_rank,
        _Skip(sampler, (run.step - epoch * run.spe) * run.per_rank),
        0 if run.train_ds.in_memory else spec.num_workers,
        spec.seed + epoch,
        run.device != "cpu",
        True,
    )
    bf16 = bf16_autocast(run.device, spec.precision)
    t0 = time.perf_counter()
    for batch in loader:
        t1 = time.perf_counter()
        loss = _loss(run.net, _to(batch, run.device), run.device, bf16, run.aug, run.gen)
        run.opt.zero_grad(set_to_none=True)
        loss.backward()
        run.opt.step()
        value = loss.item()
        run.pos["loss_sum"] += value
        run.pos["loss_steps"] += 1
        run.step, run.done_now = run.step + 1, run.done_now + 1
        t2 = time.perf_counter()
        timing["wait"] += t1 - t0
        timing["compute"] += t2 - t1
        timing["samples"] += spec.batch_size
        bar.update(1)
        bar.set_postfix(
            loss=f"{value:.4f}", sps=f"{spec.batch_size / (t2 - t0):.0f}", wait=f"{t1 - t0:.3f}s"
        )
        t0 = t2
        if halt_after is not None and run.done_now >= halt_after:
            return True
        if run.step >= run.total:
            break
        if run.step % spec.checkpoint_every == 0 and run.step % run.spe != 0:
            _checkpoint(run, epoch)
    return False


def _checkpoint(run: _Run, epoch: int) -> None:
    """Save where the run is (epoch: the one to resume in)."""
    where = {**run.pos, "step": run.step, "epoch": epoch}
    _save(
        run.out_dir,
        run.spec,
        run.config,
        run.net,
        run.opt,
        run.gen,
        run.device,
        run.d,
        where,
        run.history,
    )


def _end_epoch(run: _Run, epoch: int) -> None:
    """Validate, log the epoch's row to metrics.jsonl and checkpoint."""
    val = _validate(run.net, run.val_ds, run.spec, run.device, run.d)
    whole = run.step % run.spe == 0
    run.history.append(
        {
            "epoch": epoch + 1 if whole else round(run.step / run.spe, 3),
            "step": run.step,
            "train_loss": run.pos["loss_sum"] / max(run.pos["loss_steps"], 1),
            "val_loss": val,
            "val_loss_mean_baseline": run.baseline,
            "time": time.time(),
        }
    )
    run.pos.update(loss_sum=0.0, loss_steps=0)
    if run.d.rank == 0:
        _write_metrics(run.out_dir, run.history)
    _checkpoint(run, epoch + 1)


def _summary(run: _Run, timing: dict, split) -> dict:
    """What the run did, for the manifest and the export."""
    busy = timing["wait"] + timing["compute"]
    last = run.history[-1]
    return {
        "halted": False,
        "steps": run.step,
        "epochs": last["epoch"],
        "train_samples": len(run.train_ds),
        "val_samples": len(run.val_ds),
        "final_train_loss": last["train_loss"],
        "final_val_loss": last["val_loss"],
        "val_loss_mean_baseline": run.baseline,
        "samples_per_s": timing["samples"] / busy if busy else None,
        "data_wait_fraction": timing["wait"] / busy if busy else None,
        "device": run.device,
        "bf16_autocast": bf16_autocast(run.device, run.spec.precision),
        "world_size": run.d.world,
        "resumed_from": run.resumed_from,
        "backbone_weights": run.spec.backbone_weights,
        "split": split,
        "model_path": str(run.out_dir / MODEL_FILE),
        "metrics_path": str(run.out_dir / TRAIN_METRICS),
        "plot_path": str(run.out_dir / LOSS_PLOT),
    }


def _write_metrics(out_dir: Path, history: list) -> None:
    """Rewrite metrics.jsonl from the history (a resumed run drops lines past its checkpoint)."""
    tmp = out_dir / (TRAIN_METRICS + PARTIAL)
    tmp.write_text("".join(json.dumps(r) + "\n" for r in history))
    os.replace(tmp, out_dir / TRAIN_METRICS)
