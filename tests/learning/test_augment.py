"""Image distortions: seeded, probability-controlled, bounded, blur is a normalised low-pass."""

import torch

from pipelines.learning.augment import AugmentSpec, augment, gaussian_blur


def images(n=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, 3, 16, 16, generator=g)


def test_seeded_and_probability_zero_is_identity():
    x = images()
    a = augment(x, AugmentSpec(prob=0.7), torch.Generator().manual_seed(3))
    b = augment(x, AugmentSpec(prob=0.7), torch.Generator().manual_seed(3))
    c = augment(x, AugmentSpec(prob=0.7), torch.Generator().manual_seed(4))
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert torch.equal(augment(x, AugmentSpec(prob=0.0), torch.Generator()), x)


def test_distortions_change_every_sample_within_range():
    x = images()
    y = augment(x, AugmentSpec(prob=1.0), torch.Generator().manual_seed(0))
    assert y.shape == x.shape and y.min() >= 0 and y.max() <= 1
    assert ((y - x).abs().flatten(1).mean(1) > 1e-3).all()


def test_blur_keeps_constants_and_smooths_noise():
    flat = torch.full((2, 3, 12, 12), 0.4)
    assert torch.allclose(gaussian_blur(flat, torch.tensor([0.5, 2.0])), flat, atol=1e-6)
    noise = images(2)
    blurred = gaussian_blur(noise, torch.tensor([1.5, 1.5]))
    assert blurred.var() < 0.5 * noise.var()
    assert torch.allclose(blurred.mean(), noise.mean(), atol=0.02)
