"""The paper's Figure 2, live: a `foxglove.SceneUpdate` built from a world-state message.

Entities (all in frame "arena", z up, arena units): the arena boundary, each UAV as a sphere with
its id as text and its camera cone as a translucent triangle fan, each target as a cube coloured by
value (blue: the highest value, red: the others), and a line from each UAV to every target it tracks.
Every field the official schema requires is written, empty arrays included.
"""

from __future__ import annotations

import math
from typing import Any

from common.config import Scenario
from common.messages import WorldState

FRAME = "arena"
CONE_SEGMENTS = 6
UAV_COLOURS = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.58, 0.4, 0.74), (0.55, 0.34, 0.29),
               (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13), (0.09, 0.75, 0.81)]
BLUE, RED, GREY = (0.12, 0.35, 0.95), (0.9, 0.15, 0.15), (0.2, 0.2, 0.2)


def stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _colour(rgb: tuple[float, float, float], a: float = 1.0) -> dict[str, float]:
    return {"r": rgb[0], "g": rgb[1], "b": rgb[2], "a": a}


def _point(x: float, y: float, z: float = 0.0) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> dict[str, Any]:
    return {"position": _point(x, y, z), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def _entity(ident: str, ns: int, **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    entity: dict[str, Any] = {"timestamp": stamp(ns), "frame_id": FRAME, "id": ident, "lifetime": stamp(0),
                              "frame_locked": False, "metadata": []}
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        entity[kind] = primitives.get(kind, [])
    return entity


def _line(points: list[dict[str, float]], rgb: tuple[float, float, float], kind: int, thickness: float,
          alpha: float = 1.0) -> dict[str, Any]:
    return {"type": kind, "pose": _pose(), "thickness": thickness, "scale_invariant": False, "points": points,
            "color": _colour(rgb, alpha), "colors": [], "indices": []}


def scene_update(state: WorldState, scenario: Scenario, log_time_ns: int) -> dict[str, Any]:
    """The SceneUpdate for one world state."""
    w = scenario.world
    side = w.arena_side
    corners = [_point(0, 0), _point(side, 0), _point(side, side), _point(0, side)]
    entities = [_entity("arena", log_time_ns, lines=[_line(corners, GREY, 1, 0.01)])]
    top = float(state.target_values.max())
    for n, (pos, value) in enumerate(zip(state.target_pos, state.target_values)):
        size = 2 * w.target_radius
        cube = {"pose": _pose(pos[0], pos[1], size / 2), "size": _point(size, size, size),
                "color": _colour(BLUE if value >= top and top > state.target_values.min() else RED)}
        entities.append(_entity(f"target/{n}", log_time_ns, cubes=[cube]))
    cone_len = min(w.camera_range, side * 1.5)
    for k, pos in enumerate(state.uav_pos):
        rgb = UAV_COLOURS[k % len(UAV_COLOURS)]
        d = 2 * w.uav_radius
        sphere = {"pose": _pose(pos[0], pos[1], w.uav_radius), "size": _point(d, d, d), "color": _colour(rgb)}
        text = {"pose": _pose(pos[0] + d, pos[1] + d, 0.1), "billboard": True, "font_size": 14.0,
                "scale_invariant": True, "color": _colour(rgb), "text": f"UAV {k + 1}"}
        lines, triangles = [], []
        if state.aims[k] >= 0:
            aim = state.target_pos[state.aims[k]]
            heading = math.atan2(aim[1] - pos[1], aim[0] - pos[0])
            fan = [heading - w.half_fov_rad + 2 * w.half_fov_rad * i / CONE_SEGMENTS for i in range(CONE_SEGMENTS + 1)]
            rim = [_point(pos[0] + cone_len * math.cos(a), pos[1] + cone_len * math.sin(a), 0.005) for a in fan]
            centre = _point(pos[0], pos[1], 0.005)
            points = [p for i in range(CONE_SEGMENTS) for p in (centre, rim[i], rim[i + 1])]
            triangles.append({"pose": _pose(), "points": points, "color": _colour(rgb, 0.15), "colors": [],
                              "indices": []})
            rays = [p for n in range(len(state.target_pos)) if state.tracked[k, n]
                    for p in (_point(pos[0], pos[1], 0.02), _point(*state.target_pos[n], 0.02))]
            if rays:
                lines.append(_line(rays, rgb, 2, 0.008))
        entities.append(_entity(f"uav/{k + 1}", log_time_ns, spheres=[sphere], texts=[text], lines=lines,
                                triangles=triangles))
    return {"deletions": [], "entities": entities}


def frame_transform(log_time_ns: int) -> dict[str, Any]:
    """The identity transform world -> arena, so the 3D panel has a fixed frame to follow."""
    return {"timestamp": stamp(log_time_ns), "parent_frame_id": "world", "child_frame_id": FRAME,
            "translation": _point(0, 0, 0), "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
