"""Issue 13: exports and checkpoints load with weights_only (no code runs), damage falls back."""

import contextlib
import os
import pickle
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

from pipelines.learning import checkpoints
from pipelines.learning.checkpoints import (
    CheckpointError,
    CheckpointWarning,
    last_checkpoint,
    load_checkpoint,
    plain,
    save_checkpoint,
)
from pipelines.learning.models import ModelConfig, NavNet
from pipelines.learning.training import export_model, load_exported

torch.set_num_threads(1)


@contextlib.contextmanager
def _warns(pattern: str):
    """Expect CheckpointWarnings, one of them matching pattern (the others are expected too)."""
    with pytest.warns(CheckpointWarning) as caught:
        yield
    assert any(re.search(pattern, str(w.message)) for w in caught), [str(w.message) for w in caught]


class Evil:
    """Unpickling this runs `touch MARKER` (what a crafted model.pt or checkpoint would do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def _crafted(path: Path, marker: Path, how: str) -> Path:
    payload = {"format": "reachnav.navnet", "format_version": 1, "x": Evil(marker)}
    if how == "torch":  # a torch zip archive whose data.pkl holds the call
        torch.save(payload, path)
    else:  # a bare pickle (protocol 2, so that the unpickler reaches the os.system global)
        path.write_bytes(pickle.dumps(payload, protocol=2))
    return path


def test_the_crafted_file_would_run_code_when_unpickled_unsafely(tmp_path):
    marker = tmp_path / "MARKER"
    path = _crafted(tmp_path / "x.pt", marker, "pickle")
    pickle.loads(path.read_bytes())  # what torch.load(weights_only=False) would do
    assert marker.exists()


@pytest.mark.parametrize("how", ["torch", "pickle", "pickle4"])
def test_load_exported_refuses_a_file_that_would_run_code(tmp_path, how):
    marker = tmp_path / "MARKER"
    path = _crafted(tmp_path / "model.pt", marker, how)
    if how == "pickle4":  # today's default protocol: refused at its first frame
        path.write_bytes(pickle.dumps({"x": Evil(marker)}))
    with pytest.warns() if how == "pickle4" else warnings.catch_warnings():
        with pytest.raises(CheckpointError, match="refused to load this model export") as err:
            load_exported(path)
    assert str(path) in str(err.value)
    assert ("it asks for posix.system" in str(err.value)) == (how != "pickle4")
    assert isinstance(err.value, ValueError)  # the CLI and evaluate report ValueErrors cleanly
    assert not marker.exists()


@pytest.mark.parametrize("how", ["torch", "pickle"])
def test_the_checkpoint_loader_refuses_a_file_that_would_run_code(tmp_path, how):
    marker = tmp_path / "MARKER"
    folder = tmp_path / "run" / "checkpoints"
    folder.mkdir(parents=True)
    path = _crafted(folder / "step-000005.pt", marker, how)
    with pytest.raises(CheckpointError, match="refused to load this checkpoint"):
        load_checkpoint(path)
    (folder / "LAST").write_text("step-000005.pt\n")
    with _warns("refused"):
        assert last_checkpoint(tmp_path / "run") is None  # nothing safe to resume from: fresh
    assert not marker.exists()


def _model():
    torch.manual_seed(0)
    return NavNet(ModelConfig("wayptnav", "small", 32), None)


def test_exports_hold_only_plain_data_and_load_with_weights_only(tmp_path):
    model = _model()
    stats = {
        "waypoint": {"mean": np.zeros(3).tolist(), "std": [1.0, 1.0, 1.0], "count": np.int64(7)}
    }
    extra = {
        "summary": {"loss": np.float64(0.5), "device": "cpu"},
        "out": tmp_path,
        "split": {"val_episodes": [np.int64(3)]},
        "shape": (1, 2),
    }
    export_model(tmp_path / "model.pt", model, stats, extra)
    raw = torch.load(tmp_path / "model.pt", weights_only=True)  # no allow-list needed
    assert type(raw["stats"]["waypoint"]["count"]) is int and raw["out"] == str(tmp_path)
    assert type(raw["summary"]["loss"]) is float and raw["shape"] == (1, 2)
    loaded = load_exported(tmp_path / "model.pt")
    for k, v in model.state_dict().items():
        assert torch.equal(v, loaded.state_dict()[k]), k
    assert loaded.exported["split"]["val_episodes"] == [3]


def test_plain_names_what_cannot_be_stored():
    with pytest.raises(TypeError, match=r"state\['bad'\]: object is not a tensor or plain data"):
        plain({"ok": 1, "bad": object()})


def _state(step):
    """A checkpoint as training writes it: model, Adam state, RNG states, position, history."""
    model = _model()
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for p in model.parameters():
        p.grad = torch.ones_like(p)
    opt.step()  # Adam state: step tensors, moments
    return {
        "spec": {"head": "wayptnav", "seed": 0},
        "config": model.config.to_dict(),
        "model": model.state_dict(),
        "optimizer": opt.state_dict(),
        "rng": [
            {
                "torch": {"cpu": torch.get_rng_state()},
                "augment": torch.Generator().manual_seed(step).get_state(),
            }
        ],
        "position": {"step": step, "epoch": 0, "loss_sum": np.float64(1.5), "loss_steps": 2},
        "history": [{"epoch": 1, "val_loss": 0.25}],
    }


def test_checkpoints_load_with_weights_only(tmp_path):
    path = save_checkpoint(tmp_path, 3, _state(3))
    raw = torch.load(path, weights_only=True)
    assert raw["position"] == {"step": 3, "epoch": 0, "loss_sum": 1.5, "loss_steps": 2}
    assert torch.equal(raw["rng"][0]["torch"]["cpu"], _state(3)["rng"][0]["torch"]["cpu"])
    assert hasattr(raw["model"], "_metadata")  # the state dict's version metadata survives
    assert last_checkpoint(tmp_path) == path
    assert load_checkpoint(path)["history"] == [{"epoch": 1, "val_loss": 0.25}]


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def test_a_truncated_checkpoint_falls_back_to_the_previous_one(tmp_path):
    save_checkpoint(tmp_path, 2, _state(2))
    newest = save_checkpoint(tmp_path, 4, _state(4))
    _truncate(newest)
    with pytest.raises(CheckpointError, match="damaged"):
        load_checkpoint(newest)
    with pytest.warns(CheckpointWarning) as caught:
        path = last_checkpoint(tmp_path)
    assert path.name == "step-000002.pt" and load_checkpoint(path)["position"]["step"] == 2
    text = " ".join(str(w.message) for w in caught)
    assert "step-000004.pt" in text and "damaged" in text and "older checkpoint" in text


def test_a_checkpoint_that_loads_but_differs_from_its_digest_is_skipped(tmp_path):
    save_checkpoint(tmp_path, 2, _state(2))
    newest = save_checkpoint(tmp_path, 4, _state(4))
    other = _state(4)
    other["position"]["loss_sum"] = 99.0  # silent damage: still a valid torch file
    torch.save(other, newest)
    with _warns("differ from the digest"):
        assert last_checkpoint(tmp_path).name == "step-000002.pt"


def test_a_truncated_only_checkpoint_starts_fresh(tmp_path):
    _truncate(save_checkpoint(tmp_path, 4, _state(4)))
    with _warns("starts fresh"):
        assert last_checkpoint(tmp_path) is None


def test_a_last_pointer_out_of_the_folder_or_to_nothing_is_not_followed(tmp_path):
    save_checkpoint(tmp_path, 2, _state(2))
    (tmp_path / "checkpoints" / "LAST").write_text("../../elsewhere.pt\n")
    with _warns("not a checkpoint name"):
        assert last_checkpoint(tmp_path).name == "step-000002.pt"
    (tmp_path / "checkpoints" / "LAST").write_text("step-000009.pt\n")
    with _warns("does not exist"):
        assert last_checkpoint(tmp_path).name == "step-000002.pt"


def test_an_intact_run_resumes_without_warnings(tmp_path):
    save_checkpoint(tmp_path, 2, _state(2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert last_checkpoint(tmp_path).name == "step-000002.pt"
    assert last_checkpoint(tmp_path / "nothing") is None
    assert checkpoints._CHECKED  # the checked state waits for load_checkpoint


def test_training_resumes_from_the_checkpoint_before_a_truncated_one(shards, tmp_path):
    from pipelines.learning.training import TrainSpec, train

    paths, stats = shards
    spec = TrainSpec(
        max_steps=14, checkpoint_every=3, image_size=32, batch_size=16, lr=3e-3, augment_prob=0.0
    )
    halted = train(
        spec, paths, paths, stats, tmp_path, progress=False, halt_after=13
    )  # 12 steps/epoch
    assert halted["halted"] and last_checkpoint(tmp_path).name == "step-000012.pt"
    _truncate(tmp_path / "checkpoints" / "step-000012.pt")
    with _warns("step-000012.pt"):
        resumed = train(spec, paths, paths, stats, tmp_path, progress=False)
    assert resumed["steps"] == 14 and resumed["resumed_from"].endswith("step-000009.pt")
    assert load_exported(tmp_path / "model.pt").exported["summary"]["steps"] == 14
