"""Training checkpoints: checkpoints/step-000123.pt plus a LAST pointer replaced only after a full save."""

from __future__ import annotations

import os
from pathlib import Path

import torch

KEEP = 3  # checkpoints kept besides the one LAST points to


def checkpoint_dir(out_dir) -> Path:
    """The checkpoints folder of a run."""
    return Path(out_dir) / "checkpoints"


def _atomic_write(path: Path, write) -> None:
    """Write through a temporary file, fsync, then os.replace (readers never see a partial file)."""
    tmp = path.with_name(path.name + f".tmp-{os.getpid()}")
    with open(tmp, "wb") as fh:
        write(fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def save_checkpoint(out_dir, step: int, state: dict) -> Path:
    """Save state as step-{step:06d}.pt, then point LAST at it; prune older checkpoints."""
    folder = checkpoint_dir(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"step-{step:06d}.pt"
    _atomic_write(path, lambda fh: torch.save(state, fh))
    _atomic_write(folder / "LAST", lambda fh: fh.write(path.name.encode() + b"\n"))
    for old in sorted(folder.glob("step-*.pt"))[:-KEEP]:
        if old != path:
            old.unlink(missing_ok=True)
    return path


def last_checkpoint(out_dir) -> Path | None:
    """The checkpoint LAST points to, or None for a fresh run."""
    pointer = checkpoint_dir(out_dir) / "LAST"
    if not pointer.is_file():
        return None
    path = checkpoint_dir(out_dir) / pointer.read_text().strip()
    if not path.is_file():
        raise FileNotFoundError(f"{pointer} points to {path.name}, which does not exist")
    return path


def load_checkpoint(path) -> dict:
    """A checkpoint's state dict (on the CPU)."""
    return torch.load(path, map_location="cpu", weights_only=False)
