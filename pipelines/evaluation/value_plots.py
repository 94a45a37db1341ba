"""Pictures of value maps: TTR and TTC slices at a fixed speed and heading over the building."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def value_slices(occ, ttr, ttc, task: dict, png: Path, v: float = 0.3) -> Path:
    """Draw x-y slices of TTR and TTC at speed v and the start heading, over the map."""
    phi = task["start"][2]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    for ax, vf, title in ((axes[0], ttr, "TTR (s)"), (axes[1], ttc, "TTC (s)")):
        xs, ys = vf.grid.axes[0], vf.grid.axes[1]
        gx, gy = np.meshgrid(xs, ys, indexing="xy")
        states = np.column_stack(
            [gx.ravel(), gy.ravel(), np.full(gx.size, v), np.full(gx.size, phi)]
        )
        vals = vf.interpolate(states).reshape(gx.shape)
        hidden = ~occ.is_free(states[:, :2]).reshape(gx.shape)
        if vf is ttr:
            hidden |= vals >= 0.999 * vf.cap  # unreachable: left blank so the scale shows the rest
        vals = np.ma.masked_where(hidden, vals)
        ax.imshow(occ.blocked, origin="lower", extent=occ.extent, cmap="Greys", alpha=0.6)
        im = ax.pcolormesh(gx, gy, vals, shading="nearest", cmap="viridis")
        fig.colorbar(im, ax=ax, label=title)
        ax.plot(*task["start"][:2], "wo", mec="k", label="start")
        ax.plot(*task["goal"], "r*", ms=12, label="goal")
        ax.set_title(f"{title} at v = {v} m/s, phi = {np.degrees(phi):.0f} deg")
        ax.set_xlim(xs[0], xs[-1])
        ax.set_ylim(ys[0], ys[-1])
        ax.set_aspect("equal")
    axes[0].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"task {task['task_id']} in {task['building']}")
    fig.tight_layout()
    fig.savefig(png, dpi=90)
    plt.close(fig)
    return png
