"""On-the-fly image distortions for training batches: blur, noise, colour, brightness, contrast."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass(frozen=True)
class AugmentSpec:
    """Per-sample probability of each distortion and its strength."""

    prob: float = 0.5
    blur_sigma: float = 1.2  # max Gaussian sigma (pixels)
    noise_std: float = 0.04  # max additive Gaussian noise (of 1.0)
    colour: float = 0.15  # per-channel gain in [1 - c, 1 + c]
    brightness: float = 0.15  # additive shift in [-b, b]
    contrast: float = 0.3  # scale about the image mean in [1 - c, 1 + c]


def _uniform(n: int, lo: float, hi: float, gen: torch.Generator, device) -> torch.Tensor:
    """n uniform samples in [lo, hi) drawn on the CPU generator, moved to device."""
    return (lo + (hi - lo) * torch.rand(n, generator=gen)).to(device)


def _mask(n: int, prob: float, gen: torch.Generator, device) -> torch.Tensor:
    """(n, 1, 1, 1) float mask of samples that get a distortion."""
    return (torch.rand(n, generator=gen) < prob).float().view(n, 1, 1, 1).to(device)


def gaussian_blur(images: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """Per-sample Gaussian blur (5 x 5 separable kernel) of (B, 3, H, W) images."""
    b = images.shape[0]
    r = torch.arange(-2, 3, device=images.device, dtype=images.dtype)
    k = torch.exp(-0.5 * (r[None] / sigma.clamp_min(1e-3)[:, None]) ** 2)
    k = (k / k.sum(1, keepdim=True)).repeat_interleave(3, 0)  # (3B, 5), one kernel per channel
    x = images.reshape(1, 3 * b, *images.shape[-2:])
    x = F.conv2d(F.pad(x, (2, 2, 0, 0), mode="reflect"), k.view(3 * b, 1, 1, 5), groups=3 * b)
    x = F.conv2d(F.pad(x, (0, 0, 2, 2), mode="reflect"), k.view(3 * b, 1, 5, 1), groups=3 * b)
    return x.view_as(images)


def augment(images: torch.Tensor, spec: AugmentSpec, gen: torch.Generator) -> torch.Tensor:
    """Distort float (B, 3, H, W) images in [0, 1]; each distortion hits a sample with spec.prob."""
    if spec.prob <= 0:
        return images
    n, dev, p = images.shape[0], images.device, spec.prob
    m = _mask(n, p, gen, dev)
    x = m * gaussian_blur(images, _uniform(n, 0.3, spec.blur_sigma, gen, dev)) + (1 - m) * images
    noise = torch.randn(x.shape, generator=gen).to(dev) * _uniform(
        n, 0, spec.noise_std, gen, dev
    ).view(n, 1, 1, 1)
    x = x + _mask(n, p, gen, dev) * noise
    gain = _uniform(3 * n, 1 - spec.colour, 1 + spec.colour, gen, dev).view(n, 3, 1, 1)
    m = _mask(n, p, gen, dev)
    x = x * (m * gain + (1 - m))
    shift = _uniform(n, -spec.brightness, spec.brightness, gen, dev).view(n, 1, 1, 1)
    x = x + _mask(n, p, gen, dev) * shift
    scale = _uniform(n, 1 - spec.contrast, 1 + spec.contrast, gen, dev).view(n, 1, 1, 1)
    m = _mask(n, p, gen, dev)
    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = mean + (x - mean) * (m * scale + (1 - m))
    return x.clamp(0.0, 1.0)
