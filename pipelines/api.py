"""A small public API: value maps, expert datasets and trained policies as numpy in, numpy out.

from pipelines.api import open_value_map, open_dataset, load_policy, export_torchscript
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

__all__ = [
    "ValueMap",
    "Dataset",
    "Policy",
    "open_value_map",
    "open_dataset",
    "load_policy",
    "export_torchscript",
]


class ValueMap:
    """A TTR or TTC map from a values.zarr group: lookups at (x, y, v, phi) states."""

    def __init__(self, path):
        from pipelines.reachability.maps import read_value_map

        self.path = Path(path)
        self.function = read_value_map(self.path)

    @property
    def cap(self) -> float:
        """The solver's time limit (s): the value of unreachable states and of off-grid states."""
        return self.function.cap

    @property
    def grid(self):
        """The StateGrid (lo, hi, shape, spacing, axes) the values live on."""
        return self.function.grid

    def at(self, states) -> np.ndarray:
        """Interpolated values (N,) at states (N, 4) [x, y, v, phi]; one (4,) state gives (1,)."""
        return self.function.interpolate(states)

    def to_xarray(self):
        """The map as an xarray Dataset (`value` over coordinates x, y, v, phi), read lazily."""
        import xarray as xr

        return xr.open_zarr(self.path)


class Dataset:
    """Expert samples of one or several shards: `ds["goal"]` is a numpy array over all samples."""

    def __init__(self, paths):
        from pipelines.datasets import open_shard

        self.shards = [open_shard(p) for p in paths]
        if not self.shards:
            raise ValueError("a dataset needs at least one shard")

    @property
    def features(self) -> list[str]:
        """Features every shard has."""
        return sorted(set.intersection(*(set(s.features) for s in self.shards)))

    def __len__(self) -> int:
        return sum(len(s) for s in self.shards)

    def __getitem__(self, feature: str) -> np.ndarray:
        """One feature over all samples, shards in order (images load whole: mind the memory)."""
        if feature not in self.features:
            raise KeyError(f"no feature '{feature}'; the dataset has {self.features}")
        return np.concatenate([s.column(feature) for s in self.shards])


def open_value_map(path) -> ValueMap:
    """Open a value map (a values.zarr group written by compute-values)."""
    return ValueMap(path)


def open_dataset(path) -> Dataset:
    """Open a generate artifact folder (its manifest.json lists the shards) or one shard.zarr."""
    path = Path(path)
    manifest = path / "manifest.json"
    if not manifest.is_file():
        return Dataset([path])
    shards = json.loads(manifest.read_text()).get("shards", [])
    return Dataset([path / s["path"] for s in shards if s.get("path")])


def _batch(array, dtype, tail: tuple, name: str) -> tuple[np.ndarray, bool]:
    """An input as a batch with the given trailing shape; True when it was one sample."""
    a = np.asarray(array)
    single = a.ndim == len(tail)
    a = a[None] if single else a
    if a.ndim != len(tail) + 1 or any(t is not None and s != t for s, t in zip(a.shape[1:], tail)):
        want = tuple("N" if t is None else t for t in tail)
        raise ValueError(f"{name}: shape {np.shape(array)}, expected {want} or (B, *{want})")
    if dtype == np.uint8 and a.dtype != np.uint8:
        raise ValueError(f"{name}: dtype {a.dtype}, expected uint8 RGB pixels 0-255")
    return np.ascontiguousarray(a, dtype), single


class Policy:
    """A trained navigation network: numpy image, goal and speed in, physical outputs out."""

    def __init__(self, model):
        self.model = model.eval()
        self.head = model.config.head

    def _predict(self, head: str, image, goal, speed) -> np.ndarray:
        """Run the network if its head is `head`; one sample in, one out."""
        import torch

        if head != self.head:
            call = "waypoint" if self.head == "wayptnav" else "controls"
            raise ValueError(
                f"this policy has the '{self.head}' head: call Policy.{call}(), "
                f"not the '{head}' output"
            )
        image, single = _batch(image, np.uint8, (None, None, 3), "image (H, W, 3)")
        goal, _ = _batch(goal, np.float32, (2,), "goal (x, y)")
        speed, _ = _batch(speed, np.float32, (2,), "speed (v, w)")
        if not len(image) == len(goal) == len(speed):
            raise ValueError(
                f"batch sizes differ: image {len(image)}, goal {len(goal)}, speed {len(speed)}"
            )
        with torch.no_grad():
            out = self.model.predict(*(torch.from_numpy(a) for a in (image, goal, speed))).numpy()
        return out[0] if single else out

    def waypoint(self, image, goal, speed) -> np.ndarray:
        """Waypoint (x m, y m, theta rad) in the robot frame: (3,) for one sample, (B, 3) for B."""
        return self._predict("wayptnav", image, goal, speed)

    def controls(self, image, goal, speed) -> np.ndarray:
        """Controls (v m/s, w rad/s) per step: (K, 2) for one sample, (B, K, 2) for B."""
        return self._predict("e2e", image, goal, speed)


def load_policy(path, device: str = "cpu") -> Policy:
    """Load an exported model.pt (from `reachnav train`) as a Policy."""
    from pipelines.learning.training import load_exported

    return Policy(load_exported(path, device))


def _scriptable(model):
    """A TorchScript-ready copy of a NavNet's inference path: uint8 NHWC in, decoded outputs out."""
    import torch
    import torch.nn.functional as F
    from torch import nn

    class Exported(nn.Module):
        """(image uint8 (B, H, W, 3), goal (B, 2), speed (B, 2))
        -> waypoint (B, 3) or controls (B, K, 2).
        """

        def __init__(self, net):
            super().__init__()
            self.backbone, self.reduce, self.fc, self.out = (
                net.backbone,
                net.reduce,
                net.fc,
                net.head,
            )
            for name, buf in net.named_buffers(recurse=False):
                self.register_buffer(name, buf.detach().clone())
            self.size = int(net.config.input_size)
            self.waypoint = net.config.head == "wayptnav"
            self.horizon = int(net.config.horizon)

        def forward(self, image: torch.Tensor, goal: torch.Tensor, speed: torch.Tensor):
            x = image.permute(0, 3, 1, 2).float() / 255.0
            if x.shape[2] != self.size or x.shape[3] != self.size:
                x = F.interpolate(
                    x,
                    size=[self.size, self.size],
                    mode="bilinear",
                    align_corners=False,
                    antialias=True,
                )
            x = self.reduce(self.backbone((x - self.image_mean) / self.image_std)).flatten(1)
            g = (goal.float() - self.goal_mean) / self.goal_std
            v = (speed.float() - self.speed_mean) / self.speed_std
            out = self.out(self.fc(torch.cat([x, g, v], 1)))
            if self.waypoint:
                xy = out[:, :2] * self.target_std + self.target_mean
                return torch.cat([xy, torch.atan2(out[:, 3:4], out[:, 2:3])], 1)
            return (out * self.target_std + self.target_mean).reshape(out.shape[0], self.horizon, 2)

    return Exported(model).eval()


def _describe(config) -> dict:
    """The exported file's metadata: head, config, what goes in and what comes out."""
    out = (
        "waypoint (B, 3) [x m, y m, theta rad] robot frame"
        if config.head == "wayptnav"
        else "controls (B, K, 2) [v m/s, w rad/s] per step"
    )
    return {
        "head": config.head,
        "config": config.to_dict(),
        "outputs": out,
        "inputs": "image uint8 (B, H, W, 3), goal float32 (B, 2) robot frame m, "
        "speed float32 (B, 2) [v m/s, w rad/s]",
    }


def export_torchscript(model_path, out_path) -> dict:
    """Write an exported model as TorchScript for plain torch.jit.load; returns its metadata."""
    import torch

    from pipelines.learning.training import load_exported

    model = load_exported(model_path).requires_grad_(False)
    meta = _describe(model.config)
    with warnings.catch_warnings():  # torch 2.13 marks torch.jit deprecated; it is still the format
        warnings.filterwarnings("ignore", r".*torch\.jit", DeprecationWarning)
        module = torch.jit.script(_scriptable(model))
        torch.jit.save(module, str(out_path), _extra_files={"reachnav.json": json.dumps(meta)})
    return meta
