"""Each figure writes a real, non-blank PNG from a metrics document."""

import numpy as np
import pytest
from PIL import Image

from pipelines.evaluation import paper
from pipelines.evaluation.metrics import metrics_document
from pipelines.evaluation.plots import (
    plot_success_by_difficulty,
    plot_success_vs_frequency,
    plot_trajectories,
)


@pytest.fixture
def doc(episode):
    ramp = np.r_[np.arange(31) * 0.02, np.full(40, 0.6)]
    runs = {
        paper.REACHABILITY: [
            episode(1, "success", speeds=ramp, y=1.0),
            episode(2, "collision", speeds=ramp[:30], y=2.0),
        ],
        paper.HEURISTICS: [
            episode(1, "timeout", speeds=ramp[:50], y=1.1),
            episode(2, "success", speeds=ramp, y=2.1),
        ],
    }
    return metrics_document(runs, {1: 0.15, 2: 0.4}, {1.0: runs, 4.0: runs})


def _check_png(path):
    assert path.is_file() and path.stat().st_size > 2000
    img = np.asarray(Image.open(path).convert("L"))
    assert img.shape[0] > 100 and img.shape[1] > 100 and img.std() > 5  # not blank


def test_difficulty_bars(doc, tmp_path):
    _check_png(plot_success_by_difficulty(doc, tmp_path / "d.png"))


def test_frequency_lines(doc, tmp_path):
    _check_png(plot_success_vs_frequency(doc, tmp_path / "sub" / "f.png"))


def test_frequency_needs_a_sweep(doc, tmp_path):
    with pytest.raises(ValueError, match="sweep"):
        plot_success_vs_frequency({**doc, "sweep": None}, tmp_path / "f.png")


def test_trajectories_over_map(doc, tmp_path):
    occupied = np.zeros((60, 100), bool)  # 5 m x 3 m at 0.05 m, a wall at y = 1.5 m
    occupied[28:32, 10:90] = True
    out = plot_trajectories(doc, [1, "2"], occupied, (-0.5, 4.5, 0.0, 3.0), tmp_path / "t.png")
    _check_png(out)


def test_trajectories_unknown_task(doc, tmp_path):
    with pytest.raises(ValueError, match="task 9"):
        plot_trajectories(doc, [9], np.zeros((4, 4)), (0, 1, 0, 1), tmp_path / "t.png")
