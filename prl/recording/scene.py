"""The paper's Figure 2, live: a `foxglove.SceneUpdate` built from a world-state message.

Entities (all in frame "arena", z up, arena units): the arena boundary, each UAV as a sphere with
its id as text and its camera cone as a translucent triangle fan, each target as a cube coloured by
value (blue: the highest value, red: the others), and a line from each UAV to every target it tracks.
Every field the official schema requires is written, empty arrays included.

Teams of more than `DETAILED_UP_TO` UAVs get the compact scene (`compact_scene`), which stays light enough for
Foxglove at 1000 UAVs: a handful of entities holding every primitive of a kind (one for the targets' cubes, one
for the UAVs' spheres, one line list for the cones' outlines, one for the rays), and no id labels or filled cones.
"""

from __future__ import annotations

import functools
import math
from typing import Any

from common.config import Scenario
from common.messages import WorldState

FRAME = "arena"
CONE_SEGMENTS = 6
DETAILED_UP_TO = 30        # UAVs; larger teams get the compact scene
LINE_LIST = 2              # foxglove.LinePrimitive type: pairs of points
UAV_COLOURS = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.58, 0.4, 0.74), (0.55, 0.34, 0.29),
               (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13), (0.09, 0.75, 0.81)]
BLUE, RED, GREY = (0.12, 0.35, 0.95), (0.9, 0.15, 0.15), (0.2, 0.2, 0.2)

Primitives = list[dict[str, Any]] | None
IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
"""Shared by every scene, as the colours are (each scene is serialised as soon as it is built; nothing changes
them)."""


def stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


@functools.cache
def _colour(rgb: tuple[float, float, float], a: float = 1.0) -> dict[str, float]:
    return {"r": rgb[0], "g": rgb[1], "b": rgb[2], "a": a}


def _point(x: float, y: float, z: float = 0.0) -> dict[str, float]:
    return {"x": x, "y": y, "z": z}


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> dict[str, Any]:
    return {"position": _point(x, y, z), "orientation": IDENTITY}


def _entity(ident: str, timestamp: dict[str, int], cubes: Primitives = None, spheres: Primitives = None,
            lines: Primitives = None, triangles: Primitives = None, texts: Primitives = None) -> dict[str, Any]:
    return {"timestamp": timestamp, "frame_id": FRAME, "id": ident, "lifetime": {"sec": 0, "nsec": 0},
            "frame_locked": False, "metadata": [], "arrows": [], "cubes": cubes or [], "spheres": spheres or [],
            "cylinders": [], "lines": lines or [], "triangles": triangles or [], "texts": texts or [], "models": []}


def _line(points: list[dict[str, float]], rgb: tuple[float, float, float], kind: int, thickness: float,
          alpha: float = 1.0) -> dict[str, Any]:
    return {"type": kind, "pose": _pose(), "thickness": thickness, "scale_invariant": False, "points": points,
            "color": _colour(rgb, alpha), "colors": [], "indices": []}


def scene_update(state: WorldState, scenario: Scenario, log_time_ns: int) -> dict[str, Any]:
    """The SceneUpdate for one world state (compact for large teams)."""
    if scenario.world.n_uavs > DETAILED_UP_TO:
        return compact_scene(state, scenario, log_time_ns)
    w = scenario.world
    side = float(w.arena_side)
    ts = stamp(log_time_ns)
    corners = [_point(0.0, 0.0), _point(side, 0.0), _point(side, side), _point(0.0, side)]
    entities = [_entity("arena", ts, lines=[_line(corners, GREY, 1, 0.01)])]
    target_pos, values = state.target_pos.tolist(), state.target_values.tolist()
    top, bottom = max(values, default=0.0), min(values, default=0.0)
    size = 2 * w.target_radius
    cube_size = _point(size, size, size)
    for n, ((x, y), value) in enumerate(zip(target_pos, values)):
        cube = {"pose": _pose(x, y, size / 2), "size": cube_size,
                "color": _colour(BLUE if value >= top and top > bottom else RED)}
        entities.append(_entity(f"target/{n}", ts, cubes=[cube]))
    cone_len = min(w.camera_range, side * 1.5)
    half_fov = w.half_fov_rad
    d = 2 * w.uav_radius
    sphere_size = _point(d, d, d)
    aims, tracked = state.aims.tolist(), state.tracked().tolist()
    for k, (x, y) in enumerate(state.uav_pos.tolist()):
        rgb = UAV_COLOURS[k % len(UAV_COLOURS)]
        sphere = {"pose": _pose(x, y, w.uav_radius), "size": sphere_size, "color": _colour(rgb)}
        text = {"pose": _pose(x + d, y + d, 0.1), "billboard": True, "font_size": 14.0,
                "scale_invariant": True, "color": _colour(rgb), "text": f"UAV {k + 1}"}
        lines, triangles = [], []
        if aims[k] >= 0:
            ax, ay = target_pos[aims[k]]
            heading = math.atan2(ay - y, ax - x)
            fan = [heading - half_fov + 2 * half_fov * i / CONE_SEGMENTS for i in range(CONE_SEGMENTS + 1)]
            rim = [_point(x + cone_len * math.cos(a), y + cone_len * math.sin(a), 0.005) for a in fan]
            centre = _point(x, y, 0.005)
            points = [p for i in range(CONE_SEGMENTS) for p in (centre, rim[i], rim[i + 1])]
            triangles.append({"pose": _pose(), "points": points, "color": _colour(rgb, 0.15), "colors": [],
                              "indices": []})
            rays = [p for n, seen in enumerate(tracked[k]) if seen
                    for p in (_point(x, y, 0.02), _point(target_pos[n][0], target_pos[n][1], 0.02))]
            if rays:
                lines.append(_line(rays, rgb, 2, 0.008))
        entities.append(_entity(f"uav/{k + 1}", ts, spheres=[sphere], texts=[text], lines=lines,
                                triangles=triangles))
    return {"deletions": [], "entities": entities}


def compact_scene(state: WorldState, scenario: Scenario, log_time_ns: int) -> dict[str, Any]:
    """The SceneUpdate of a large team: one entity per kind of thing, cones as outlines, no labels."""
    w = scenario.world
    side, ts = float(w.arena_side), stamp(log_time_ns)
    corners = [_point(0.0, 0.0), _point(side, 0.0), _point(side, side), _point(0.0, side)]
    target_pos, values = state.target_pos.tolist(), state.target_values.tolist()
    top, bottom = max(values, default=0.0), min(values, default=0.0)
    size = 2 * w.target_radius
    cube_size, d = _point(size, size, size), 2 * w.uav_radius
    sphere_size = _point(d, d, d)
    cubes = [{"pose": _pose(x, y, size / 2), "size": cube_size, "color": _colour(BLUE if v >= top and top > bottom
                                                                                  else RED)}
             for (x, y), v in zip(target_pos, values)]
    uav_pos, aims = state.uav_pos.tolist(), state.aims.tolist()
    spheres = [{"pose": _pose(x, y, w.uav_radius), "size": sphere_size, "color": _colour(UAV_COLOURS[0])}
               for x, y in uav_pos]
    cone_len, half_fov = min(w.camera_range, side * 1.5), w.half_fov_rad
    edges = []
    for (x, y), aim in zip(uav_pos, aims):
        if aim >= 0:
            ax, ay = target_pos[aim]
            heading = math.atan2(ay - y, ax - x)
            for a in (heading - half_fov, heading + half_fov):
                edges += [_point(x, y, 0.005), _point(x + cone_len * math.cos(a), y + cone_len * math.sin(a), 0.005)]
    rays = [p for k, n in zip(state.tracked_uavs.tolist(), state.tracked_targets.tolist())
            for p in (_point(uav_pos[k][0], uav_pos[k][1], 0.02), _point(target_pos[n][0], target_pos[n][1], 0.02))]
    return {"deletions": [], "entities": [
        _entity("arena", ts, lines=[_line(corners, GREY, 1, 0.01)]),
        _entity("targets", ts, cubes=cubes),
        _entity("uavs", ts, spheres=spheres),
        _entity("cones", ts, lines=[_line(edges, UAV_COLOURS[0], LINE_LIST, 0.004, 0.5)] if edges else []),
        _entity("rays", ts, lines=[_line(rays, UAV_COLOURS[1], LINE_LIST, 0.006)] if rays else [])]}


def frame_transform(log_time_ns: int) -> dict[str, Any]:
    """The identity transform world -> arena, so the 3D panel has a fixed frame to follow."""
    return {"timestamp": stamp(log_time_ns), "parent_frame_id": "world", "child_frame_id": FRAME,
            "translation": _point(0.0, 0.0, 0.0), "rotation": IDENTITY}
