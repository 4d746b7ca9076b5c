"""Headless plots: the paper's Figure 2 (arena snapshot), Figures 3-4 (q-values over training) and
learning curves. matplotlib with the Agg backend, so they render on a machine with no screen.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Rectangle, Wedge  # noqa: E402

from common.config import Scenario  # noqa: E402

RULE_LABELS = ("q1 (LOW, LOW)", "q2 (LOW, HIGH)", "q3 (HIGH, LOW)", "q4 (HIGH, HIGH)")
UAV_COLOURS = plt.get_cmap("tab10")


def target_colour(value: float, values: np.ndarray) -> str:
    """Blue for the most valuable targets, red for the rest (the paper's colours)."""
    return "tab:blue" if value >= values.max() and values.max() > values.min() else "tab:red"


def plot_arena(scenario: Scenario, uav_pos: np.ndarray, target_pos: np.ndarray, target_values: np.ndarray,
               aim: np.ndarray, tracked: np.ndarray, path: Path, title: str) -> None:
    """Figure 2 written to `path`."""
    _save(arena_figure(scenario, uav_pos, target_pos, target_values, aim, tracked, title), path)


def arena_image(scenario: Scenario, uav_pos: np.ndarray, target_pos: np.ndarray, target_values: np.ndarray,
                aim: np.ndarray, tracked: np.ndarray, title: str) -> np.ndarray:
    """Figure 2 as an (H, W, 3) uint8 RGB array (the environment's render)."""
    fig = arena_figure(scenario, uav_pos, target_pos, target_values, aim, tracked, title)
    fig.tight_layout()
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)
    return image


def arena_figure(scenario: Scenario, uav_pos: np.ndarray, target_pos: np.ndarray, target_values: np.ndarray,
                 aim: np.ndarray, tracked: np.ndarray, title: str) -> plt.Figure:
    """Figure 2: UAVs with ids and camera cones, targets coloured by value, rays to tracked targets."""
    w = scenario.world
    side = w.arena_side
    fig, ax = plt.subplots(figsize=(6, 6))
    arena = Rectangle((0, 0), side, side, fill=False, lw=2, color="black")
    ax.add_patch(arena)
    cone_len = min(w.camera_range, side * 1.5)
    for k, pos in enumerate(uav_pos):
        colour = UAV_COLOURS(k % 10)
        ax.add_patch(Circle(pos, w.uav_radius, color=colour, zorder=3))
        ax.annotate(f"UAV {k + 1}", pos, xytext=(6, 6), textcoords="offset points", fontsize=9, zorder=4)
        if aim[k] < 0:
            continue
        aim_vec = target_pos[aim[k]] - pos
        heading = np.degrees(np.arctan2(aim_vec[1], aim_vec[0]))
        half = w.camera_fov_deg / 2
        cone = ax.add_patch(Wedge(pos, cone_len, heading - half, heading + half, alpha=0.12, color=colour))
        cone.set_clip_path(arena)
        for n in np.flatnonzero(tracked[k]):
            ax.plot(*zip(pos, target_pos[n]), color=colour, lw=1.2, alpha=0.8)
    for n, pos in enumerate(target_pos):
        r = w.target_radius
        ax.add_patch(Rectangle(pos - r, 2 * r, 2 * r, color=target_colour(target_values[n], target_values), zorder=3))
    ax.set_xlim(-0.05 * side, 1.05 * side)
    ax.set_ylim(-0.05 * side, 1.05 * side)
    ax.set_aspect("equal")
    ax.set_title(title)
    ax.plot([], [], "s", color="tab:blue", label=f"target value {target_values.max():g}")
    ax.plot([], [], "s", color="tab:red", label=f"target value {target_values.min():g}")
    ax.legend(loc="upper right", fontsize=8)
    return fig


def plot_q_values(q: np.ndarray, path: Path, title: str) -> None:
    """Figures 3 and 4: q1..q4 of one rule base over a training run; q is (steps, 4)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for r in range(q.shape[1]):
        ax.plot(np.arange(1, len(q) + 1), q[:, r], label=RULE_LABELS[r])
    ax.set_xlabel("training cycle")
    ax.set_ylabel("q-value")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, path)


def plot_learning_curves(curves: dict[str, np.ndarray], path: Path, title: str, window: int = 50) -> None:
    """Reward per cycle (moving average over `window`), mean over runs with a 95% band; curves are (steps, runs)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, rewards in curves.items():
        smooth = _moving_average(rewards, window)
        mean = smooth.mean(axis=1)
        half = 1.96 * smooth.std(axis=1, ddof=1) / np.sqrt(smooth.shape[1]) if smooth.shape[1] > 1 else 0 * mean
        x = np.arange(window, window + len(mean))
        ax.plot(x, mean, label=label)
        ax.fill_between(x, mean - half, mean + half, alpha=0.2)
    ax.set_xlabel("cycle")
    ax.set_ylabel(f"reward per UAV ({window}-cycle moving average)")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, path)


def _moving_average(x: np.ndarray, window: int) -> np.ndarray:
    window = max(1, min(window, len(x)))
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    return (c[window:] - c[:-window]) / window


def _save(fig: plt.Figure, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_baselines(rows: list[dict], path: Path, title: str) -> None:
    """One bar chart per metric of the baselines experiment, each bar with its 95% CI."""
    from prl.experiments.baselines import METRIC_DOCS
    fig, axes = plt.subplots(1, len(METRIC_DOCS), figsize=(4 * len(METRIC_DOCS), 4))
    names = [r["policy"] for r in rows]
    colours = [UAV_COLOURS(i % 10) for i in range(len(rows))]
    for ax, (metric, doc) in zip(axes, METRIC_DOCS.items()):
        means = np.array([r[metric].mean for r in rows])
        err = np.array([[r[metric].mean - r[metric].low for r in rows], [r[metric].high - r[metric].mean for r in rows]])
        ax.bar(range(len(rows)), means, yerr=err, capsize=4, color=colours)
        ax.set_xticks(range(len(rows)), names, rotation=40, ha="right", fontsize=8)
        ax.set_title(doc, fontsize=10)
    fig.suptitle(title)
    _save(fig, path)
