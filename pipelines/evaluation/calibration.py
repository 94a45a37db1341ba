"""Success against the disturbance bound: the NoDstb, paper and calibrated value maps' arms."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

# the reachability experts in order of their bound: none, the paper's, the measured one
BOUND_OF = {
    "reachability-nodstb": "none",
    "reachability": "paper",
    "reachability-calibrated": "calibrated",
}


def disturbance_curve(doc: Mapping, arms: Mapping[str, str], bounds: Mapping[str, Mapping]):
    """One row per arm (label -> expert) trained on a reachability expert: its value maps'
    bound and its success % with the interval over tasks and replicates (or tasks alone)."""
    replicated = doc.get("replicates", {}).get("arms", {})
    single = doc["aggregate"]["agents"]
    rows = []
    for label, expert in arms.items():
        if expert not in BOUND_OF or label not in {**replicated, **single}:
            continue
        bound = bounds[BOUND_OF[expert]]
        if label in replicated:
            entry = replicated[label]
            rate, interval, n = entry["success_pct"], entry["interval_pct"], entry["n_tasks"]
            runs = entry["replicates"]
        else:
            agent = single[label]
            rate, interval = agent["success_pct"], agent["success_ci95_pct"]
            n, runs = agent["n_episodes"], 1
        rows.append(
            {
                "agent": label,
                "bound": BOUND_OF[expert],
                "xy_m_s": bound["xy"],
                "phi_rad_s": bound["phi"],
                "success_pct": rate,
                "interval_pct": interval,
                "tasks": n,
                "replicates": runs,
            }
        )
    return sorted(rows, key=lambda r: (r["phi_rad_s"], r["xy_m_s"]))


def calibration_table(doc: Mapping) -> str:
    """The report's table: each arm's bound and success, then the measured errors."""
    cal = doc["calibration"]
    lines = [
        "| arm | bound | \\|(dx, dy)\\| m/s | \\|dphi\\| rad/s | success % [95%] "
        "| tasks x replicates |",
        "|---|---|---|---|---|---|",
    ]
    for r in cal["curve"]:
        lo, hi = r["interval_pct"]
        lines.append(
            f"| {r['agent']} | {r['bound']} | {r['xy_m_s']:.3f} | {r['phi_rad_s']:.3f} | "
            f"{r['success_pct']:.1f} [{lo:.1f}, {hi:.1f}] | {r['tasks']} x {r['replicates']} |"
        )
    err = cal["prediction_error"]
    xy, w = err["xy_norm_m_s"], err["w_abs_rad_s"]
    lines += [
        "",
        f"Measured on {cal['arm']}'s networks ({err['steps']} steps of their replans on "
        f"{cal['tasks']} training tasks each): |(vx, vy)| gap median {xy['p50']:.3f}, 90th "
        f"{xy['p90']:.3f}, 95th {xy['p95']:.3f} m/s; |w| gap median {w['p50']:.3f}, 90th "
        f"{w['p90']:.3f}, 95th {w['p95']:.3f} rad/s. The calibrated bound is their "
        f"{cal['quantile']:g} quantile.",
    ]
    return "\n".join(lines)


def plot_disturbance_curve(doc: Mapping, path) -> Path:
    """Success % [95% interval] against the heading bound, each point named by its bound."""
    from pipelines.evaluation.plots import _save, plt

    rows: Sequence[Mapping] = doc["calibration"]["curve"]
    fig, ax = plt.subplots(figsize=(6, 4))
    xs = np.array([r["phi_rad_s"] for r in rows], float)
    ys = np.array([r["success_pct"] for r in rows], float)
    err = np.abs(np.array([r["interval_pct"] for r in rows], float).T - ys)
    ax.errorbar(xs, ys, err, fmt="o-", capsize=4)
    for i, (x, y, r) in enumerate(zip(xs, ys, rows)):
        ax.annotate(  # alternately above and below, so that near bounds' labels do not overlap
            f"{r['bound']}: {r['xy_m_s']:.3f} m/s, {r['phi_rad_s']:.2f} rad/s",
            (x, y),
            textcoords="offset points",
            xytext=(6, 8 if i % 2 == 0 else -16),
            fontsize=8,
        )
    ax.set(xlabel="heading disturbance bound |dphi| (rad/s)", ylabel="held-out success (%)")
    ax.set_ylim(0, 100)
    ax.set_title("Success against the value maps' disturbance bound")
    return _save(fig, path)
