"""Which code each stage's output follows, and a digest of it that a test holds to the versions."""

from __future__ import annotations

import ast
import hashlib
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]

# Modules (files or packages, relative to pipelines/) whose code decides each stage's output.
STAGE_CODE = {
    "compute-values": (
        "reachability",
        "interpolation.py",
        "dynamics.py",
        "simulation/tasks.py",
        "world/occupancy.py",
        "stages/compute_values.py",
    ),
    "generate": (
        "planning",
        "simulation",
        "world/camera.py",
        "world/camera_model.py",
        "world/scene.py",
        "interpolation.py",
        "dynamics.py",
        "datasets.py",
        "samples.py",
        "stages/common.py",
        "stages/generate.py",
    ),
    "train": ("learning", "datasets.py", "stages/train.py"),
    "evaluate": (
        "evaluation/agents.py",
        "evaluation/metrics.py",
        "evaluation/stats.py",
        "planning",
        "simulation",
        "world/camera.py",
        "world/camera_model.py",
        "world/scene.py",
        "stages/common.py",
        "stages/calibrate.py",
        "evaluation/calibration.py",
        "stages/evaluate.py",
    ),
    "dagger": (
        "learning",
        "planning",
        "simulation",
        "world/camera.py",
        "world/camera_model.py",
        "world/scene.py",
        "evaluation/agents.py",
        "interpolation.py",
        "dynamics.py",
        "datasets.py",
        "samples.py",
        "stages/common.py",
        "stages/dagger.py",
    ),
}

# (format version, code digest) as last reviewed: tests/test_code_versions.py fails when a
# stage's code changes until both are looked at (bump the version if the output changes).
# the measurement is the DAgger pass (pipelines/stages/dagger.py) over calibrate.tasks tasks
STAGE_CODE["calibrate"] = (*STAGE_CODE["dagger"], "stages/calibrate.py")

REVIEWED = {
    "compute-values": (12, "4075a6842e3b"),
    "generate": (6, "07cccae70fbb"),
    "train": (2, "1f439f89cd08"),
    "evaluate": (11, "9d8a20295b74"),
    "dagger": (2, "c96b4b4d8f0c"),
    "calibrate": (4, "0b27c690033d"),
}


def code_digest(stage: str) -> str:
    """sha256 (12 hex) of the syntax trees of a stage's modules, docstrings and comments aside."""
    h = hashlib.sha256()
    for path in _files(STAGE_CODE[stage]):
        h.update(str(path.relative_to(PACKAGE)).encode())
        h.update(ast.dump(_without_docstrings(ast.parse(path.read_text()))).encode())
    return h.hexdigest()[:12]


def _files(entries) -> list[Path]:
    """The .py files named by the entries, sorted."""
    out = set()
    for entry in entries:
        path = PACKAGE / entry
        out.update(path.rglob("*.py") if path.is_dir() else [path])
    return sorted(out)


def _without_docstrings(tree: ast.AST) -> ast.AST:
    """The tree with every module, class and function docstring removed."""
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (
            isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
            and body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            node.body = body[1:] or [ast.Pass()]
    return tree
