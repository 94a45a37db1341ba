"""Training throughput (samples/s) of both backbones on the CPU, and on a GPU when one is present.

Two figures per case: `step` times forward + backward + Adam on in-memory batches; `train` runs
pipelines.learning.training.train end to end on a small synthetic shard (zarr reads, augmentation).
Last, two trainings side by side (the train and dagger stages on two workers) against one. On a
device with native bfloat16 every case runs in both precisions (`train.precision`).
Usage: python bench/bench_training.py [--steps N] [--threads T] [--skip-train]
"""

from __future__ import annotations

import argparse
import itertools
import multiprocessing
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pipelines.datasets import normalization_stats, write_shard
from pipelines.learning.augment import AugmentSpec, augment
from pipelines.learning.models import ModelConfig, NavNet
from pipelines.learning.training import TrainSpec, bf16_autocast, train

CASES = [("small", 64, 48), ("resnet50", 224, 8)]  # backbone, input size, batch


def step_rate(
    backbone: str,
    size: int,
    batch: int,
    device: str,
    steps: int,
    source: int = 224,
    precision: str = "auto",
) -> float:
    """Samples/s of training steps on random in-memory batches of `source` px images."""
    model = NavNet(ModelConfig(backbone=backbone, image_size=size)).to(device)
    opt = torch.optim.Adam(model.parameters(), 1e-4, weight_decay=1e-6)
    gen = torch.Generator().manual_seed(0)
    image = torch.randint(0, 256, (batch, source, source, 3), dtype=torch.uint8, device=device)
    goal, speed, target = (torch.randn(batch, n, device=device) for n in (2, 2, 3))
    amp = device.startswith("cuda")
    bf16 = bf16_autocast(device, precision)

    def one():
        x = augment(image.permute(0, 3, 1, 2).float() / 255.0, AugmentSpec(0.5), gen)
        with torch.autocast(device.split(":")[0], dtype=torch.bfloat16, enabled=bf16):
            out = model(x, goal, speed)
        loss = ((out.float() - model.encode(target)) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    for _ in range(2):
        one()
    if amp:
        torch.cuda.synchronize()
    t = time.perf_counter()
    for _ in range(steps):
        one()
    if amp:
        torch.cuda.synchronize()
    return steps * batch / (time.perf_counter() - t)


def shard(root: Path, n: int, name: str) -> tuple[str, dict]:
    """A synthetic shard of n 224 x 224 samples."""
    rng = np.random.default_rng(0)
    cols = {
        "image": rng.integers(0, 256, (n, 224, 224, 3), dtype=np.uint8),
        "speed": rng.random((n, 2), dtype=np.float32),
        "goal": rng.random((n, 2), dtype=np.float32),
        "waypoint": rng.random((n, 3), dtype=np.float32),
        "controls": rng.random((n, 30, 2), dtype=np.float32),
        "state": rng.random((n, 4), dtype=np.float32),
        "episode": np.arange(n, dtype=np.int64) // 20,
        "step": np.arange(n, dtype=np.int32) % 20,
    }
    path = root / name
    write_shard(path, cols, {})
    return str(path), normalization_stats(cols)


def train_rate(
    path: str,
    val: str,
    stats: dict,
    backbone: str,
    size: int,
    batch: int,
    device: str,
    steps: int,
    workers: int,
    precision: str,
):
    """Samples/s and data-wait fraction of train() for a few steps."""
    spec = TrainSpec(
        precision=precision,
        backbone=backbone,
        image_size=size,
        batch_size=batch,
        max_steps=steps,
        device=device,
        num_workers=workers,
        checkpoint_every=10**9,
    )
    with tempfile.TemporaryDirectory() as out:
        s = train(spec, [path], [val], stats, out, progress=False)
    return s["samples_per_s"], s["data_wait_fraction"]


def side_by_side(steps: int, precision: str) -> tuple[float, float]:
    """The study's training step (small backbone, 64 px views, batch 48) in samples/s: one
    process on every core against two single-threaded processes at once (their sum)."""
    one = _rates(1, os.cpu_count() or 1, steps, precision)[0]
    return one, sum(_rates(2, 1, steps, precision))


def _rates(n: int, threads: int, steps: int, precision: str) -> list[float]:
    """The step rates of n processes of `threads` threads, started together."""
    ctx = multiprocessing.get_context("spawn")
    barrier, results = ctx.Barrier(n), ctx.Queue()
    args = (threads, steps, precision, barrier, results)
    procs = [ctx.Process(target=_steps, args=args) for _ in range(n)]
    for p in procs:
        p.start()
    rates = [results.get(timeout=600) for _ in procs]
    for p in procs:
        p.join()
    return rates


def _steps(threads: int, steps: int, precision: str, barrier, results) -> None:
    """In a child: the step rate at `threads` threads, timed once every child is ready."""
    torch.set_num_threads(threads)
    step_rate("small", 64, 48, "cpu", 2, source=64, precision=precision)  # warm
    barrier.wait()
    results.put(step_rate("small", 64, 48, "cpu", steps, source=64, precision=precision))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--threads", type=int, default=torch.get_num_threads())
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--skip-train", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    print(
        f"torch {torch.__version__}, cpu threads {args.threads}, cuda: {torch.cuda.is_available()}"
    )
    with tempfile.TemporaryDirectory() as root:
        path, stats = (None, None) if args.skip_train else shard(Path(root), 256, "train.zarr")
        val = None if args.skip_train else shard(Path(root), 8, "val.zarr")[0]
        for device in devices:
            name = torch.cuda.get_device_name() if device == "cuda" else "cpu"
            precisions = ["fp32", "bf16"] if bf16_autocast(device, "auto") else ["fp32"]
            for (backbone, size, cpu_batch), precision in itertools.product(CASES, precisions):
                batch = cpu_batch if device == "cpu" else 48
                steps = args.steps if device == "cpu" else 20
                rate = step_rate(backbone, size, batch, device, steps, precision=precision)
                line = (
                    f"{name:>24s} {backbone:>9s} {size}px batch {batch:3d} {precision}: "
                    f"step {rate:8.1f} samples/s"
                )
                if path is not None:
                    sps, wait = train_rate(
                        path,
                        val,
                        stats,
                        backbone,
                        size,
                        batch,
                        device,
                        steps,
                        args.workers,
                        precision,
                    )
                    line += f" | train() {sps:8.1f} samples/s, data wait {100 * wait:4.1f}%"
                print(line, flush=True)
    for precision in ["fp32", "bf16"] if bf16_autocast("cpu", "auto") else ["fp32"]:
        one, two = side_by_side(max(args.steps, 100), precision)
        print(
            f"two trainings side by side (small 64px from 64 px views, batch 48, {precision}): "
            f"one process {one:.1f} samples/s on {os.cpu_count()} threads, two single-threaded "
            f"{two:.1f} together ({two / one:.2f}x)",
            flush=True,
        )


if __name__ == "__main__":
    main()
