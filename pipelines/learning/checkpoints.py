"""Training checkpoints: checkpoints/step-000123.pt plus a LAST pointer replaced only after a
full save.

Checkpoints and model exports hold only tensors and plain data (dicts, lists, tuples, str, int,
float, bool, None; see `plain`) and are read with `torch.load(weights_only=True)` (`safe_load`), so
a crafted file cannot run code when it is loaded. A checkpoint that cannot be read (truncated,
refused) is skipped with a warning: training resumes from the one before, or starts fresh.
"""

from __future__ import annotations

import os
import pickle
import re
import warnings
from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch

from pipelines.errors import ReachnavError
from pipelines.store import PARTIAL, file_digest

KEEP = 3  # checkpoints kept besides the one LAST points to
STEP_FILE = re.compile(r"step-\d{6,}\.pt")
_PLAIN = (bool, int, float, str)


class CheckpointError(ReachnavError, ValueError):
    """A torch file that is damaged, or refused as it holds more than tensors and plain data."""


class CheckpointWarning(UserWarning):
    """A damaged checkpoint was skipped (training resumes from an older one, or starts fresh)."""


def plain(obj, where: str = "state"):
    """obj with numpy scalars and arrays made Python numbers and lists, Paths made str; TypeError
    naming the key for anything else that is not a tensor or plain data (weights_only could not
    read it back). Dict types (OrderedDict with a state dict's `_metadata`) are kept."""
    if (
        obj is None
        or type(obj) in _PLAIN
        or isinstance(obj, (torch.Tensor, torch.dtype, torch.Size))
    ):
        return obj
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    for kind in _PLAIN:  # subclasses (IntEnum, str enums): their plain value
        if isinstance(obj, kind):
            return kind(obj)
    if isinstance(obj, dict):
        out = OrderedDict() if isinstance(obj, OrderedDict) else {}
        for k, v in obj.items():
            out[plain(k, f"{where} key")] = plain(v, f"{where}[{k!r}]")
        if hasattr(obj, "_metadata"):
            out._metadata = plain(obj._metadata, f"{where}._metadata")
        return out
    if isinstance(obj, list):
        return [plain(v, f"{where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, tuple):
        return tuple(plain(v, f"{where}[{i}]") for i, v in enumerate(obj))
    raise TypeError(
        f"{where}: {type(obj).__name__} is not a tensor or plain data; it cannot be "
        "stored in a file read with weights_only=True"
    )


def safe_load(path, what: str = "checkpoint", map_location="cpu"):
    """torch.load with weights_only=True: tensors and plain data only, never code.

    CheckpointError (a ValueError) naming the file when it is refused (it asks for other objects,
    e.g. a pickle whose unpickling would call os.system) or damaged (truncated, not a torch file).
    """
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        text = str(err)
        if "Weights only load failed" in text:
            found = re.search(
                r"GLOBAL (\S+) (?:was not an allowed global|whose module)", text
            ) or re.search(r"WeightsUnpickler error:\s*(.+?)\s*(?:\n\n|$)", text, re.S)
            detail = (
                f"it asks for {found.group(1)}"
                if found and "GLOBAL" in found.group(0)
                else found.group(1).strip()
                if found
                else "not a torch weights file"
            )
            raise CheckpointError(
                f"{path}: refused to load this {what}: it is not made of tensors and plain data "
                f"only ({detail}); unpickling it unrestricted could run code, so it is not read"
            ) from None
        raise CheckpointError(f"{path}: {what} is damaged or not a torch file ({text})") from None
    except FileNotFoundError:
        raise CheckpointError(f"{path}: {what} not found") from None
    except (
        RuntimeError,
        EOFError,
        OSError,
        ValueError,
        KeyError,
        IndexError,
        TypeError,
        AttributeError,
        MemoryError,
        OverflowError,
    ) as err:
        raise CheckpointError(
            f"{path}: {what} is damaged or not a torch file ({type(err).__name__}: "
            f"{str(err).splitlines()[0] if str(err) else ''})"
        ) from None


def checkpoint_dir(out_dir) -> Path:
    """The checkpoints folder of a run."""
    return Path(out_dir) / "checkpoints"


def _atomic_write(path: Path, write) -> None:
    """Write through a temporary file, fsync, then os.replace (readers never see a partial file)."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}{PARTIAL}")  # cleaned with other leftovers
    with open(tmp, "wb") as fh:
        write(fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def save_checkpoint(out_dir, step: int, state: dict) -> Path:
    """Save state (made `plain`) as step-{step:06d}.pt, then point LAST at it; prune older ones."""
    folder = checkpoint_dir(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"step-{step:06d}.pt"
    state = plain(state, "checkpoint")
    _atomic_write(path, lambda fh: torch.save(state, fh))
    _atomic_write(_digest_file(path), lambda fh: fh.write(file_digest(path).encode() + b"\n"))
    _atomic_write(folder / "LAST", lambda fh: fh.write(path.name.encode() + b"\n"))
    for old in sorted(folder.glob("step-*.pt"))[:-KEEP]:
        if old != path:
            old.unlink(missing_ok=True)
            _digest_file(old).unlink(missing_ok=True)
    return path


def _digest_file(path: Path) -> Path:
    """Where a checkpoint's sha256 is kept."""
    return path.with_name(path.name + ".sha256")


def _check_digest(path: Path) -> None:
    """CheckpointError when the checkpoint's bytes differ from the digest saved beside it (a
    flipped bit that still unpickles); checkpoints from before digests pass."""
    recorded = _digest_file(path)
    if recorded.is_file() and recorded.read_text().strip() != file_digest(path):
        raise CheckpointError(f"{path}: damaged: its bytes differ from the digest saved with it")


# The state last_checkpoint read to check a checkpoint, handed to the load_checkpoint that follows
# (so a resume reads the file once): {str(path): (mtime_ns, size, state)}, at most one entry.
_CHECKED: dict = {}


def _stamp(path: Path) -> tuple[int, int]:
    st = path.stat()
    return st.st_mtime_ns, st.st_size


def _step_of(path: Path) -> int:
    return int(path.name[len("step-") : -len(".pt")])


def last_checkpoint(out_dir) -> Path | None:
    """The newest readable checkpoint: the one LAST points to, or else the newest one before it.

    None for a fresh run (no LAST), and when no checkpoint can be read (then with a warning).
    Each damaged or refused checkpoint skipped gives a CheckpointWarning naming it and why.
    """
    folder = checkpoint_dir(out_dir)
    pointer = folder / "LAST"
    if not pointer.is_file():
        return None
    _CHECKED.clear()
    name, candidates = _candidates(folder, pointer)
    for path in candidates:
        state = _sound_state(path)
        if state is None:
            continue
        if path.name != name:
            warnings.warn(
                f"{folder}: resuming from the older checkpoint {path.name}",
                CheckpointWarning,
                stacklevel=2,
            )
        _CHECKED[str(path)] = state
        return path
    warnings.warn(
        f"{folder}: no readable checkpoint; training starts fresh", CheckpointWarning, stacklevel=2
    )
    return None


def _candidates(folder: Path, pointer: Path) -> tuple[str, list[Path]]:
    """The name LAST holds and the checkpoints to try, newest first: LAST's, then older ones
    (every one when LAST is unreadable)."""
    steps = sorted(
        (p for p in folder.glob("step-*.pt") if STEP_FILE.fullmatch(p.name)),
        key=_step_of,
        reverse=True,
    )
    try:
        name = pointer.read_text().strip()
    except (OSError, UnicodeDecodeError) as err:
        name, why = "", f"unreadable ({err})"
    else:
        why = "" if STEP_FILE.fullmatch(name) else f"holds {name[:80]!r}, not a checkpoint name"
    if why:
        warnings.warn(
            f"{pointer}: {why}; trying the newest checkpoint file", CheckpointWarning, stacklevel=3
        )
        return name, steps
    target = folder / name
    if not target.is_file():
        warnings.warn(
            f"{pointer} points to {name}, which does not exist; trying older checkpoints",
            CheckpointWarning,
            stacklevel=3,
        )
    candidates = [target] if target.is_file() else []
    return name, candidates + [p for p in steps if _step_of(p) < _step_of(target)]


def _sound_state(path: Path) -> tuple | None:
    """(file stamp..., state) of a checkpoint that matches its digest and loads safely; None,
    with a warning saying why, for any other."""
    try:
        stamp = _stamp(path)
        _check_digest(path)
        state = safe_load(path)
        if not isinstance(state, dict):
            raise CheckpointError(f"{path}: not a checkpoint (a {type(state).__name__})")
    except (CheckpointError, OSError) as err:
        warnings.warn(f"skipping checkpoint {path.name}: {err}", CheckpointWarning, stacklevel=3)
        return None
    return (*stamp, state)


def load_checkpoint(path) -> dict:
    """A checkpoint's state dict (on the CPU), read with weights_only=True; CheckpointError if the
    file is damaged or holds anything but tensors and plain data."""
    path = Path(path)
    held = _CHECKED.pop(str(path), None)
    if held is not None:
        try:
            if _stamp(path) == held[:2]:
                return held[2]
        except OSError:
            pass
    return safe_load(path)
