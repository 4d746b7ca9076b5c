"""The paper's Figure 2 of one arena state: UAVs with ids and camera cones, targets coloured by value, rays to the
targets each camera holds. matplotlib with the Agg backend (no screen needed); the environment's `render()` and
the experiments' figures both draw it."""

from __future__ import annotations

from typing import cast

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.patches import Circle, Rectangle, Wedge  # noqa: E402

from common.config import Scenario  # noqa: E402

UAV_COLOURS = plt.get_cmap("tab10")


def target_colour(value: float, values: np.ndarray) -> str:
    """Blue for the most valuable targets, red for the rest (the paper's colours)."""
    return "tab:blue" if value >= values.max() and values.max() > values.min() else "tab:red"


def arena_image(scenario: Scenario, uav_pos: np.ndarray, target_pos: np.ndarray, target_values: np.ndarray,
                aim: np.ndarray, tracked: np.ndarray, title: str) -> np.ndarray:
    """Figure 2 as an (H, W, 3) uint8 RGB array (the environment's render)."""
    fig = arena_figure(scenario, uav_pos, target_pos, target_values, aim, tracked, title)
    fig.tight_layout()
    fig.canvas.draw()
    image = np.asarray(cast(FigureCanvasAgg, fig.canvas).buffer_rgba())[..., :3].copy()     # the Agg backend's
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
        for j in np.flatnonzero(tracked[k]):
            ax.plot(*zip(pos, target_pos[j]), color=colour, lw=1.2, alpha=0.8)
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


