"""Navigation networks: a conv backbone, conv 128 + max-pool, goal and speed, 5 FC layers, a head.

Heads: 'wayptnav' predicts a robot-frame waypoint (x, y, theta); 'e2e' predicts K steps of (v, w).
The network works in a normalised target space: waypoint (x, y) and controls are standardised
with the dataset statistics, and theta is predicted as (cos, sin), so a heading near +-pi has no
wrap-around jump in the loss; `decode` maps back with atan2.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from pipelines.errors import ReachnavError

log = logging.getLogger(__name__)

HEADS = ("wayptnav", "e2e")
BACKBONES = {"small": 64, "resnet50": 224}  # name -> default input size (pixels)
INPUT_FEATURES = ("goal", "speed")  # concatenated as [goal x, goal y, v, w]


class BackboneWeightsError(ReachnavError, ValueError):
    """A backbone weights file does not match the backbone's parameter names or shapes."""


@dataclass(frozen=True)
class ModelConfig:
    """Everything needed to rebuild a network (stored in checkpoints and exports)."""

    head: str = "wayptnav"
    backbone: str = "small"
    image_size: int | None = None  # None: the backbone's default
    horizon: int = 30  # K control steps of the e2e head
    fc_width: int = 128
    fc_layers: int = 5
    dropout: float = 0.2

    def __post_init__(self):
        if self.head not in HEADS:
            raise ValueError(f"head '{self.head}': expected one of {HEADS}")
        if self.backbone not in BACKBONES:
            raise ValueError(f"backbone '{self.backbone}': expected one of {list(BACKBONES)}")

    @property
    def input_size(self) -> int:
        """Side of the square image the backbone sees."""
        return self.image_size or BACKBONES[self.backbone]

    @property
    def target_dim(self) -> int:
        """Outputs in the normalised target space."""
        return 4 if self.head == "wayptnav" else 2 * self.horizon

    def to_dict(self) -> dict:
        """Plain dict for storage."""
        return asdict(self)


def conv_bn(cin: int, cout: int, k: int, stride: int) -> nn.Sequential:
    """Conv, batch norm, ReLU."""
    return nn.Sequential(
        nn.Conv2d(cin, cout, k, stride, k // 2, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class SmallBackbone(nn.Sequential):
    """Four stride-2 conv layers (32-64-128-128 channels): trains from scratch on a CPU."""

    out_channels = 128

    def __init__(self):
        super().__init__(
            conv_bn(3, 32, 5, 2),
            conv_bn(32, 64, 3, 2),
            conv_bn(64, 128, 3, 2),
            conv_bn(128, 128, 3, 2),
        )


class Bottleneck(nn.Module):
    """torchvision's ResNet v1.5 bottleneck (stride on the 3x3 conv), same module names."""

    expansion = 4

    def __init__(self, cin: int, width: int, stride: int):
        super().__init__()
        cout = width * self.expansion
        self.conv1 = nn.Conv2d(cin, width, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, stride, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(width)
        self.conv3 = nn.Conv2d(width, cout, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(cout)
        self.relu = nn.ReLU(inplace=True)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout)
            )

    def forward(self, x):
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        identity = x if self.downsample is None else self.downsample(x)
        return self.relu(out + identity)


class ResNet50Backbone(nn.Module):
    """ResNet-50 without avgpool/fc; parameter names match torchvision.models.resnet50."""

    out_channels = 2048
    blocks = (3, 4, 6, 3)

    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        cin = 64
        for i, (n, width) in enumerate(zip(self.blocks, (64, 128, 256, 512))):
            layers = []
            for j in range(n):
                layers.append(Bottleneck(cin, width, 2 if (j == 0 and i > 0) else 1))
                cin = width * Bottleneck.expansion
            setattr(self, f"layer{i + 1}", nn.Sequential(*layers))

    def forward(self, x):
        x = self.maxpool(self.relu(self.bn1(self.conv1(x))))
        return self.layer4(self.layer3(self.layer2(self.layer1(x))))


def build_backbone(name: str) -> nn.Module:
    """A backbone by name."""
    return SmallBackbone() if name == "small" else ResNet50Backbone()


def _strip_prefix(state: dict) -> dict:
    """Drop a common 'module.' / 'backbone.' prefix (DDP or wrapper checkpoints)."""
    for prefix in ("module.", "backbone."):
        if state and all(k.startswith(prefix) for k in state):
            state = {k[len(prefix) :]: v for k, v in state.items()}
    return state


def load_backbone_weights(backbone: nn.Module, path) -> None:
    """Load a (torchvision-style) state dict into a backbone: strict names, shapes; fc.* ignored."""
    path = Path(path)
    if not path.is_file():
        raise BackboneWeightsError(f"backbone weights file {path} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise BackboneWeightsError(f"{path}: not a torch state dict ({exc})") from exc
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise BackboneWeightsError(f"{path}: expected a state dict, got {type(state).__name__}")
    state = {k: v for k, v in _strip_prefix(state).items() if not k.startswith("fc.")}
    own = backbone.state_dict()
    optional = {
        k for k in own if k.endswith("num_batches_tracked")
    }  # absent from old torchvision files
    missing = sorted(set(own) - set(state) - optional)
    unexpected = sorted(set(state) - set(own))
    wrong = sorted(k for k in set(own) & set(state) if tuple(own[k].shape) != tuple(state[k].shape))
    if missing or unexpected or wrong:
        detail = "; ".join(
            f"{what} {len(keys)} (e.g. {keys[:3]})"
            for what, keys in (
                ("missing", missing),
                ("unexpected", unexpected),
                ("wrong shape", wrong),
            )
            if keys
        )
        raise BackboneWeightsError(
            f"{path}: does not match the {type(backbone).__name__} keys: {detail}"
        )
    backbone.load_state_dict({**{k: own[k] for k in optional}, **state}, strict=True)


def _buffer(name: str, stats: dict | None, key: str, default: float, size: int) -> torch.Tensor:
    """A float32 statistics vector from stats[name][key] or a default."""
    if stats is not None and name in stats:
        return torch.as_tensor(stats[name][key], dtype=torch.float32).reshape(-1)
    return torch.full((size,), default)


class NavNet(nn.Module):
    """Image + goal + speed -> normalised targets; `predict` returns physical outputs."""

    def __init__(self, config: ModelConfig, stats: dict | None = None, backbone_weights=None):
        super().__init__()
        self.config = config
        self.backbone = build_backbone(config.backbone)
        if backbone_weights:
            load_backbone_weights(self.backbone, backbone_weights)
            log.info("backbone %s: loaded weights from %s", config.backbone, backbone_weights)
        else:
            (log.warning if config.backbone == "resnet50" else log.info)(
                "backbone %s: no weights given, training from scratch", config.backbone
            )
        self.reduce = nn.Sequential(
            nn.Conv2d(self.backbone.out_channels, 128, 3, padding=1),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(2),
        )
        flat = self._flat_size()
        layers, width = [], flat + 4
        for _ in range(config.fc_layers):
            layers += [
                nn.Linear(width, config.fc_width),
                nn.ReLU(inplace=True),
                nn.Dropout(config.dropout),
            ]
            width = config.fc_width
        self.fc = nn.Sequential(*layers)
        self.head = nn.Linear(width, config.target_dim)
        self._register_stats(stats)
        # the images arrive as (B, H, W, 3): in this layout the convolutions need no transpose
        # (one view's prediction 1.4x as fast on the CPU, a training step 1.0x to 1.2x)
        self.to(memory_format=torch.channels_last)

    def _flat_size(self) -> int:
        """Flattened feature size at the configured input size."""
        s = self.config.input_size
        with torch.no_grad():
            self.backbone.eval()
            n = self.reduce(self.backbone(torch.zeros(1, 3, s, s))).numel()
            self.backbone.train()
        return n

    def _register_stats(self, stats: dict | None) -> None:
        """Normalisation statistics as buffers, so they travel with the state dict."""
        k = self.config.horizon
        self.register_buffer("image_mean", _buffer("image", stats, "mean", 0.5, 3).view(1, 3, 1, 1))
        self.register_buffer("image_std", _buffer("image", stats, "std", 0.25, 3).view(1, 3, 1, 1))
        for name in INPUT_FEATURES:
            self.register_buffer(f"{name}_mean", _buffer(name, stats, "mean", 0.0, 2))
            self.register_buffer(f"{name}_std", _buffer(name, stats, "std", 1.0, 2))
        if self.config.head == "wayptnav":
            self.register_buffer("target_mean", _buffer("waypoint", stats, "mean", 0.0, 3)[:2])
            self.register_buffer("target_std", _buffer("waypoint", stats, "std", 1.0, 3)[:2])
        else:
            self.register_buffer("target_mean", _buffer("controls", stats, "mean", 0.0, 2 * k))
            self.register_buffer("target_std", _buffer("controls", stats, "std", 1.0, 2 * k))

    def prepare_image(self, image: torch.Tensor) -> torch.Tensor:
        """uint8 (B, H, W, 3) or float (B, 3, H, W) in [0, 1] -> normalised (B, 3, S, S)."""
        if image.dtype == torch.uint8:
            image = image.permute(0, 3, 1, 2).float() / 255.0
        s = self.config.input_size
        if image.shape[-2:] != (s, s):
            image = F.interpolate(
                image, size=(s, s), mode="bilinear", align_corners=False, antialias=True
            )
        return (image - self.image_mean) / self.image_std

    def forward(self, image: torch.Tensor, goal: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """Normalised target-space outputs (B, target_dim)."""
        x = self.reduce(self.backbone(self.prepare_image(image))).flatten(1)
        g = (goal - self.goal_mean) / self.goal_std
        v = (speed - self.speed_mean) / self.speed_std
        return self.head(self.fc(torch.cat([x, g.to(x.dtype), v.to(x.dtype)], 1)))

    def encode(self, target: torch.Tensor) -> torch.Tensor:
        """Physical targets (waypoint (B, 3) / controls (B, K, 2)) -> normalised (B, target_dim)."""
        if self.config.head == "wayptnav":
            xy = (target[:, :2] - self.target_mean) / self.target_std
            theta = target[:, 2:3]
            return torch.cat([xy, torch.cos(theta), torch.sin(theta)], 1)
        return (target.reshape(target.shape[0], -1) - self.target_mean) / self.target_std

    def decode(self, out: torch.Tensor) -> torch.Tensor:
        """Normalised outputs -> waypoint (B, 3) (theta = atan2(sin, cos)) or controls (B, K, 2)."""
        out = out.float()
        if self.config.head == "wayptnav":
            xy = out[:, :2] * self.target_std + self.target_mean
            return torch.cat([xy, torch.atan2(out[:, 3:4], out[:, 2:3])], 1)
        return (out * self.target_std + self.target_mean).reshape(
            out.shape[0], self.config.horizon, 2
        )

    @torch.no_grad()
    def predict(self, image, goal, speed) -> torch.Tensor:
        """Physical predictions for a batch (eval mode is the caller's choice)."""
        return self.decode(self(image, goal, speed))
