"""Figures drawn from a metrics document only (plus, for trajectories, the map picture)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from pipelines.evaluation import paper
from pipelines.evaluation.metrics import BINS, check_document

OUTCOME_MARKERS = {"success": "o", "collision": "X", "timeout": "s"}
SUCCESS_RADIUS_M = 0.3


def agent_colors(doc: Mapping) -> dict[str, tuple]:
    """One tab10 colour per agent, in the document's agent order (stable across figures)."""
    cmap = plt.get_cmap("tab10")
    return {a: cmap(i % 10) for i, a in enumerate(doc["agents"])}


def _save(fig, path) -> Path:
    """Write the figure as PNG and close it (cropped to its content unless a layout engine
    already fits it: the crop draws the figure twice)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches=None if fig.get_layout_engine() else "tight")
    plt.close(fig)
    return path


def plot_success_by_difficulty(doc: Mapping, path) -> Path:
    """Grouped bars: success % per difficulty bin, one bar per agent; paper values as diamonds."""
    check_document(doc)
    agents, colors = doc["agents"], agent_colors(doc)
    rows = doc["aggregate"]["agents"]
    width = 0.8 / max(len(agents), 1)
    fig, ax = plt.subplots(figsize=(7, 4))
    x = np.arange(len(BINS))
    for i, agent in enumerate(agents):
        pos = x - 0.4 + (i + 0.5) * width
        bins = rows[agent]["by_difficulty"]
        ours = [bins[b]["success_pct"] for b in BINS]
        ax.bar(
            pos, [np.nan if v is None else v for v in ours], width, color=colors[agent], label=agent
        )
        if agent in paper.DIFFICULTY_SUCCESS_PCT:
            ax.plot(
                pos,
                [paper.DIFFICULTY_SUCCESS_PCT[agent][b] for b in BINS],
                "D",
                color="black",
                mfc="white",
                ms=6,
            )
    ax.plot([], [], "D", color="black", mfc="white", label="paper")
    counts = [sum(v == b for v in doc["difficulty"].values()) for b in BINS]
    ax.set_xticks(x, [f"{b} (n={n})" for b, n in zip(BINS, counts)])
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1))
    ax.set_title("Success by difficulty (expert's min. obstacle distance)")
    return _save(fig, path)


def plot_success_vs_frequency(doc: Mapping, path) -> Path:
    """Success % against replan frequency, one line per agent; the paper's numbers dashed."""
    check_document(doc)
    if not doc.get("sweep"):
        raise ValueError("metrics document has no 'sweep' (replan-frequency results)")
    sweep, colors = doc["sweep"], agent_colors(doc)
    fig, ax = plt.subplots(figsize=(6, 4))
    for agent, row in sweep["agents"].items():
        color = colors.get(agent, "gray")
        ys = [np.nan if v is None else v for v in row["success_pct"]]
        ax.plot(sweep["frequencies_hz"], ys, "-o", color=color, label=agent)
        if agent in paper.REPLAN_SUCCESS_PCT:
            ax.plot(
                paper.REPLAN_FREQUENCIES_HZ,
                paper.REPLAN_SUCCESS_PCT[agent],
                "--",
                color=color,
                alpha=0.7,
                label=f"{agent} (paper)",
            )
    ax.set_xlabel("replan frequency (Hz)")
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1))
    ax.set_title("Success against replan frequency")
    return _save(fig, path)


def plot_dagger_curve(doc: Mapping, path) -> Path:
    """Success % [95% interval] by DAgger round, held-out (solid) and training tasks (dashed)."""
    curve = doc["dagger_curve"]
    cmap = plt.get_cmap("tab20" if len(curve) > 10 else "tab10")
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, (agent, rows) in enumerate(curve.items()):
        for split, style in (("test", "-o"), ("train", "--s")):
            got = [r for r in rows if split in r]
            if not got:
                continue
            xs = [r["round"] for r in got]
            ys = np.array([r[split]["success_pct"] for r in got], float)
            ci = np.array([r[split]["success_ci95_pct"] for r in got], float)
            err = np.abs(ci.T - ys)
            name = "held-out" if split == "test" else "training"
            ax.errorbar(
                xs, ys, err, fmt=style, color=cmap(i % cmap.N), capsize=3, label=f"{agent}, {name}"
            )
    ax.set(
        xlabel="DAgger round (0: the network trained on the expert's data)", ylabel="success (%)"
    )
    ax.set_ylim(0, 100)
    ax.xaxis.get_major_locator().set_params(integer=True)
    # beside the axes: a study's twelve drivers would cover the curves
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    ax.set_title("Success by DAgger round")
    return _save(fig, path)


def _task_records(doc: Mapping, task_id, agents: Sequence[str]) -> dict[str, dict]:
    """Each agent's record of the task (agents that did not run it are left out)."""
    out = {}
    for agent in agents:
        for r in doc["episodes"][agent]:
            if str(r["task_id"]) == str(task_id):
                out[agent] = r
    if not out:
        raise ValueError(f"task {task_id} is in no agent's episodes")
    return out


def _draw_map(ax, map_image: np.ndarray, extent: Sequence[float]):
    """Occupancy (bool/float, [iy, ix], row 0 at y_min; occupied dark) or an RGB picture (y up, as
    `world.pictures.occupancy_picture` draws it: row 0 at y_max)."""
    img = np.asarray(map_image)
    ax.set_facecolor("0.8")  # beyond the map
    if img.ndim == 2:
        ax.imshow(
            img.astype(float),
            cmap="gray_r",
            vmin=0,
            vmax=1.5,
            origin="lower",
            extent=extent,
            interpolation="nearest",
        )
    else:
        ax.imshow(img, origin="upper", extent=extent, interpolation="nearest")


def _draw_task(ax, records: Mapping[str, dict], colors: Mapping, margin: float):
    """Start, goal with its success disc, and each agent's path with its outcome marker."""
    first = next(iter(records.values()))
    start, goal = np.asarray(first["start"][:2]), np.asarray(first["goal"][:2])
    points = [start[None], goal[None]]
    for agent, r in records.items():
        if not r.get("path"):
            raise ValueError(f"agent {agent}, task {r['task_id']}: record has no 'path'")
        p = np.asarray(r["path"])
        points.append(p)
        ax.plot(p[:, 0], p[:, 1], "-", color=colors[agent], lw=1.5)
        ax.plot(*p[-1], OUTCOME_MARKERS[r["outcome"]], color=colors[agent], mec="black", ms=8)
    ax.plot(*start, "^", color="lime", mec="black", ms=10)
    ax.plot(*goal, "*", color="gold", mec="black", ms=14)
    ax.add_patch(plt.Circle(goal, SUCCESS_RADIUS_M, fill=False, ls=":", color="black"))
    pts = np.concatenate(points)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    half = (hi - lo).max() / 2 + margin  # a square view keeps the panels equal
    ax.set_xlim((lo[0] + hi[0]) / 2 - half, (lo[0] + hi[0]) / 2 + half)
    ax.set_ylim((lo[1] + hi[1]) / 2 - half, (lo[1] + hi[1]) / 2 + half)
    ax.set_aspect("equal")
    ax.set_title(f"task {first['task_id']}", fontsize=9)


def _legend(fig, agents: Sequence[str], colors: Mapping):
    """Legend of agent colours, outcome markers, start and goal."""
    h = [plt.Line2D([], [], color=colors[a], lw=2, label=a) for a in agents]
    h += [
        plt.Line2D([], [], ls="", marker=m, color="gray", mec="black", label=o)
        for o, m in OUTCOME_MARKERS.items()
    ]
    h += [
        plt.Line2D([], [], ls="", marker="^", color="lime", mec="black", label="start"),
        plt.Line2D([], [], ls="", marker="*", color="gold", mec="black", ms=12, label="goal"),
    ]
    fig.legend(handles=h, loc="outside lower center", ncol=4, fontsize=8, frameon=False)


def plot_trajectories(
    doc: Mapping,
    task_ids: Sequence,
    map_image: np.ndarray,
    extent: Sequence[float],
    path,
    agents: Sequence[str] | None = None,
    margin_m: float = 1.0,
) -> Path:
    """One panel per task over the map: every agent's path in its colour with outcome markers.

    extent is (x_min, x_max, y_min, y_max) in metres, as `OccupancyMap.extent`.
    """
    check_document(doc)
    agents, colors = list(agents or doc["agents"]), agent_colors(doc)
    n = len(task_ids)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4 * cols, 4 * rows + 0.6), squeeze=False, layout="constrained"
    )
    for ax, task_id in zip(axes.flat, task_ids):
        _draw_map(ax, map_image, extent)
        _draw_task(ax, _task_records(doc, task_id, agents), colors, margin_m)
    for ax in axes.flat[n:]:
        ax.axis("off")
    _legend(fig, agents, colors)
    return _save(fig, path)
