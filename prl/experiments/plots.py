"""Headless plots: the paper's Figure 2 (arena snapshot), Figures 3-4 (q-values over training) and
learning curves. matplotlib with the Agg backend, so they render on a machine with no screen.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from common.config import Scenario  # noqa: E402
from world.render import UAV_COLOURS, arena_figure  # noqa: E402

RULE_LABELS = ("q1 (LOW, LOW)", "q2 (LOW, HIGH)", "q3 (HIGH, LOW)", "q4 (HIGH, HIGH)")


def plot_arena(scenario: Scenario, uav_pos: np.ndarray, target_pos: np.ndarray, target_values: np.ndarray,
               aim: np.ndarray, tracked: np.ndarray, path: Path, title: str) -> None:
    """Figure 2 written to `path`."""
    _save(arena_figure(scenario, uav_pos, target_pos, target_values, aim, tracked, title), path)


def plot_q_values(q: np.ndarray, path: Path, title: str) -> None:
    """Figures 3 and 4: q1..q4 of one rule base over a training run; q is (steps, 4)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for r in range(q.shape[1]):
        ax.plot(np.arange(1, len(q) + 1), q[:, r], label=RULE_LABELS[r])
    _finish(fig, ax, "training cycle", "q-value", title, path)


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
    _finish(fig, ax, "cycle", f"reward per UAV ({window}-cycle moving average)", title, path)


def plot_training(generations: list[dict], path: Path, title: str) -> None:
    """`prl train-policy`'s curve: each generation's mean, elite and best score on its training worlds."""
    fig, ax = plt.subplots(figsize=(7, 4))
    x = np.arange(1, len(generations) + 1)
    for key, label in (("mean_reward", "the mean's weights"), ("elite_reward", "elite (mean of the best)"),
                       ("best_reward", "best")):
        ax.plot(x, [g[key] for g in generations], label=label)
    _finish(fig, ax, "generation", "reward per UAV-cycle (training worlds)", title, path)


def _finish(fig: plt.Figure, ax: Any, xlabel: str, ylabel: str, title: str, path: Path) -> None:
    """A line plot's labels, legend and grid, saved to `path`."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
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
    from prl.experiments.metrics import METRIC_DOCS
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


def plot_calibration_study(rows: list[dict], data: dict, path: Path) -> None:
    """The learned teams' test reward per arm and lambda (95% CIs), with the baselines as horizontal bands."""
    arms = list(dict.fromkeys(r["arm"] for r in rows))
    lambdas = list(dict.fromkeys(r["lambda"] for r in rows))
    fig, ax = plt.subplots(figsize=(max(8, 0.9 * len(arms) * len(lambdas) / 2), 5))
    width = 0.8 / len(lambdas)
    for j, lam in enumerate(lambdas):
        sel = [next(r for r in rows if r["arm"] == a and r["lambda"] == lam) for a in arms]
        means = np.array([r["reward"].mean for r in sel])
        err = np.array([[r["reward"].mean - r["reward"].low for r in sel], [r["reward"].high - r["reward"].mean
                                                                             for r in sel]])
        ax.bar(np.arange(len(arms)) + (j - (len(lambdas) - 1) / 2) * width, means, width, yerr=err, capsize=2,
               label=f"learned, λ = {lam}", color=UAV_COLOURS(j))
    for (name, values), colour in zip(data["baselines"].items(), ("0.5", "tab:purple", "black")):
        m = float(np.mean(values["reward"]))
        ax.axhline(m, color=colour, ls="--", lw=1.2, label=f"{name} ({m:.2f})")
    ax.set_xticks(range(len(arms)), arms, rotation=35, ha="right", fontsize=8)
    ax.set_ylabel("test reward per UAV-cycle")
    ax.set_title(f"{data['scenario']}: learned team by label calibration ({data['runs']} runs, 95% CIs)")
    ax.legend(fontsize=8, ncol=2)
    _save(fig, path)


def plot_sweep_line(rows: list[dict], field: str, lambdas: list[float], path: Path, title: str) -> None:
    """A 1-D sweep: the ratio to before learning against the field's value, one line per lambda, 95% bands."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for j, lam in enumerate(lambdas):
        sel = [r for r in rows if r["policy"] == f"lambda={lam:g}"]
        x = np.arange(len(sel))
        ax.plot(x, [r["ratio"] for r in sel], "o-", color=UAV_COLOURS(j), label=f"λ = {lam:g}")
        ax.fill_between(x, [r["ratio_ci95_low"] for r in sel], [r["ratio_ci95_high"] for r in sel],
                        color=UAV_COLOURS(j), alpha=0.2)
        ax.set_xticks(x, [str(r[field]) for r in sel])
    ax.axhline(1.0, color="0.5", lw=1, ls="--")
    ax.set_xlabel(field)
    ax.set_ylabel("after / before learning")
    ax.set_title(title)
    ax.legend()
    _save(fig, path)


def plot_sweep_heatmap(rows: list[dict], fields: list[str], lambdas: list[float], path: Path, title: str) -> None:
    """A 2-D sweep: one annotated heatmap of the ratio to before learning per lambda."""
    xs = list(dict.fromkeys(r[fields[1]] for r in rows))
    ys = list(dict.fromkeys(r[fields[0]] for r in rows))
    fig, axes = plt.subplots(1, len(lambdas), figsize=(4.2 * len(lambdas), 3.8), squeeze=False)
    for ax, lam in zip(axes[0], lambdas):
        grid = np.full((len(ys), len(xs)), np.nan)
        for r in rows:
            if r["policy"] == f"lambda={lam:g}":
                grid[ys.index(r[fields[0]]), xs.index(r[fields[1]])] = r["ratio"]
        image = ax.imshow(grid, cmap="viridis", origin="lower", aspect="auto")
        for (i, j), value in np.ndenumerate(grid):
            ax.text(j, i, f"{value:.2f}", ha="center", va="center", color="white", fontsize=8)
        ax.set_xticks(range(len(xs)), [str(x) for x in xs], fontsize=8)
        ax.set_yticks(range(len(ys)), [str(y) for y in ys], fontsize=8)
        ax.set_xlabel(fields[1])
        ax.set_ylabel(fields[0])
        ax.set_title(f"λ = {lam:g}")
        fig.colorbar(image, ax=ax, shrink=0.8)
    fig.suptitle(title)
    _save(fig, path)
