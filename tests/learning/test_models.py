"""Networks: torchvision-compatible ResNet-50 names, weight loading, heads, heading encoding."""

import math

import pytest
import torch

from pipelines.learning.models import (
    BackboneWeightsError,
    ModelConfig,
    NavNet,
    ResNet50Backbone,
    load_backbone_weights,
)


def torchvision_resnet50_shapes() -> dict:
    """Parameter/buffer names and shapes of torchvision.models.resnet50, written out by hand."""
    shapes = {}

    def bn(prefix, c):
        shapes.update(
            {
                f"{prefix}.weight": (c,),
                f"{prefix}.bias": (c,),
                f"{prefix}.running_mean": (c,),
                f"{prefix}.running_var": (c,),
                f"{prefix}.num_batches_tracked": (),
            }
        )

    shapes["conv1.weight"] = (64, 3, 7, 7)
    bn("bn1", 64)
    cin = 64
    for layer, (blocks, width) in enumerate(zip((3, 4, 6, 3), (64, 128, 256, 512)), start=1):
        for i in range(blocks):
            p = f"layer{layer}.{i}"
            shapes[f"{p}.conv1.weight"] = (width, cin, 1, 1)
            bn(f"{p}.bn1", width)
            shapes[f"{p}.conv2.weight"] = (width, width, 3, 3)
            bn(f"{p}.bn2", width)
            shapes[f"{p}.conv3.weight"] = (4 * width, width, 1, 1)
            bn(f"{p}.bn3", 4 * width)
            if i == 0:
                shapes[f"{p}.downsample.0.weight"] = (4 * width, cin, 1, 1)
                bn(f"{p}.downsample.1", 4 * width)
            cin = 4 * width
    shapes["fc.weight"], shapes["fc.bias"] = (1000, 2048), (1000,)
    return shapes


@pytest.fixture(scope="module")
def resnet():
    torch.manual_seed(0)
    return ResNet50Backbone()


def test_resnet50_names_and_shapes_match_torchvision(resnet):
    expected = {k: v for k, v in torchvision_resnet50_shapes().items() if not k.startswith("fc.")}
    own = {k: tuple(v.shape) for k, v in resnet.state_dict().items()}
    assert own == expected
    assert (
        sum(p.numel() for p in resnet.parameters()) == 25_557_032 - 2048 * 1000 - 1000
    )  # resnet50 less fc


def test_torchvision_style_state_dict_loads_strictly(resnet, tmp_path):
    state = {
        f"module.{k}": v.clone() + 1.0
        for k, v in resnet.state_dict().items()
        if "num_batches" not in k
    }
    state["module.fc.weight"], state["module.fc.bias"] = torch.zeros(1000, 2048), torch.zeros(1000)
    torch.save(state, tmp_path / "tv.pth")
    fresh = ResNet50Backbone()
    load_backbone_weights(fresh, tmp_path / "tv.pth")
    got = fresh.state_dict()
    for k, v in resnet.state_dict().items():
        if "num_batches" not in k:
            assert torch.equal(got[k], v + 1.0), k


def test_mismatching_weights_fail_clearly(resnet, tmp_path):
    state = dict(resnet.state_dict())
    state["layer3.0.conv2.weight"] = torch.zeros(256, 256, 1, 1)
    del state["layer4.2.bn3.bias"]
    torch.save(state, tmp_path / "bad.pth")
    with pytest.raises(
        BackboneWeightsError,
        match=r"missing 1.*layer4\.2\.bn3\.bias.*wrong shape 1.*layer3\.0\.conv2",
    ):
        load_backbone_weights(ResNet50Backbone(), tmp_path / "bad.pth")
    torch.save({"conv1.weight": torch.zeros(32, 3, 5, 5)}, tmp_path / "small.pth")
    with pytest.raises(BackboneWeightsError, match="missing"):
        NavNet(
            ModelConfig(backbone="resnet50", image_size=64), backbone_weights=tmp_path / "small.pth"
        )
    with pytest.raises(BackboneWeightsError, match="does not exist"):
        load_backbone_weights(ResNet50Backbone(), tmp_path / "nope.pth")


def test_heads_shapes_and_resize():
    for head, shape in (("wayptnav", (3, 3)), ("e2e", (3, 30, 2))):
        model = NavNet(ModelConfig(head=head, image_size=32)).eval()
        out = model.predict(
            torch.zeros(3, 64, 48, 3, dtype=torch.uint8), torch.zeros(3, 2), torch.zeros(3, 2)
        )
        assert out.shape == shape
    n_fc = [m for m in model.fc if isinstance(m, torch.nn.Linear)]
    drop = [m for m in model.fc if isinstance(m, torch.nn.Dropout)]
    assert (
        len(n_fc) == 5
        and all(m.out_features == 128 for m in n_fc)
        and all(d.p == 0.2 for d in drop)
    )
    assert (
        n_fc[0].in_features == 128 + 4
    )  # flattened conv-128 features (1 x 1 at 32 px) + goal, speed
    assert model.reduce[0].out_channels == 128 and model.reduce[0].kernel_size == (3, 3)


def test_the_channels_last_layout_computes_what_the_plain_one_does():
    torch.manual_seed(0)
    model = NavNet(ModelConfig()).eval()
    convs = [m.weight for m in model.modules() if isinstance(m, torch.nn.Conv2d)]
    assert convs and all(w.is_contiguous(memory_format=torch.channels_last) for w in convs)
    plain = NavNet(ModelConfig()).to(memory_format=torch.contiguous_format).eval()
    plain.load_state_dict(model.state_dict())
    image = torch.randint(0, 256, (4, 64, 64, 3), dtype=torch.uint8)
    goal, speed = torch.randn(4, 2), torch.randn(4, 2)
    with torch.no_grad():
        torch.testing.assert_close(
            model.predict(image, goal, speed), plain.predict(image, goal, speed)
        )


def test_resnet_backbone_model_runs():
    model = NavNet(ModelConfig(backbone="resnet50", image_size=64)).eval()
    assert model.predict(
        torch.zeros(1, 64, 64, 3, dtype=torch.uint8), torch.zeros(1, 2), torch.zeros(1, 2)
    ).shape == (1, 3)


def test_heading_encoding_has_no_wrap_jump_and_decodes():
    stats = {"waypoint": {"mean": [1.0, 0.5, 0.0], "std": [2.0, 0.5, 1.0]}}
    model = NavNet(ModelConfig(image_size=32), stats)
    a = torch.tensor([[1.0, 0.0, math.pi - 0.01]])
    b = torch.tensor([[1.0, 0.0, -math.pi + 0.01]])
    assert (
        float(((model.encode(a) - model.encode(b)) ** 2).sum()) < 1e-3
    )  # 0.02 rad apart, not 2 pi
    wp = torch.tensor([[3.0, -0.5, 2.5], [1.0, 0.5, -3.1]])
    enc = model.encode(wp)
    assert torch.allclose(enc[:, 0], torch.tensor([1.0, 0.0])) and torch.allclose(
        enc[:, 1], torch.tensor([-2.0, 0.0])
    )
    assert torch.allclose(model.decode(enc), wp, atol=1e-6)
    e2e = NavNet(ModelConfig(head="e2e", image_size=32, horizon=4))
    controls = torch.randn(2, 4, 2)
    assert torch.allclose(e2e.decode(e2e.encode(controls)), controls, atol=1e-6)
