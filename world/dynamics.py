"""World dynamics, batched over B independent runs: UAV flight, wandering and fleeing targets, walls,
substeps and periodic re-randomisation. Pure numpy; each run draws from its own generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.config import WorldConfig
from common.neighbours import nearest

MAX_MOVE_SLACK = 1e-6
"""Relative slack on the actuator limit, so a command exactly `move_step` away is never rescaled."""


@dataclass
class ArenaState:
    """Positions and headings of B runs (slots by index: UAV id - 1, target index)."""

    uav_pos: np.ndarray         # (B, N, 2)
    target_pos: np.ndarray      # (B, T, 2)
    target_heading: np.ndarray  # (B, T) radians
    episode: np.ndarray         # (B,) re-randomisation count
    step: int = 0               # cycles completed


class World:
    """B runs of one scenario's world; the same code serves a single world node (B = 1)."""

    def __init__(self, config: WorldConfig, move_step: float, rngs: list[np.random.Generator]):
        self.config = config
        self.move_step = move_step
        self.rngs = rngs
        self.target_values = np.asarray(config.target_values, dtype=float)
        b, n, t = len(rngs), config.n_uavs, config.n_targets
        self.state = ArenaState(np.zeros((b, n, 2)), np.zeros((b, t, 2)), np.zeros((b, t)),
                                np.full(b, -1, dtype=np.int64))
        self._place_all()

    @property
    def batch(self) -> int:
        return len(self.rngs)

    def begin_cycle(self) -> bool:
        """Re-place everything when a re-randomisation period has elapsed; True if it did."""
        s = self.state
        if s.step > 0 and s.step % self.config.rerandomize_cycles == 0:
            self._place_all()
            return True
        return False

    def move(self, destinations: np.ndarray, active: np.ndarray | None = None) -> None:
        """Integrate one cycle: every UAV flies straight towards its destination (B, N, 2), arriving at the
        end of the cycle; targets wander or flee; walls bound everything. `active` (B, N) False holds a UAV still.
        """
        cfg, s = self.config, self.state
        start = s.uav_pos.copy()
        goal = self._limit_move(start, np.clip(destinations, 0.0, cfg.arena_side))
        if active is not None:
            goal = np.where(active[..., None], goal, start)
        noise = np.stack([rng.normal(size=(cfg.substeps, cfg.n_targets)) for rng in self.rngs], axis=1)
        dt = cfg.step_s / cfg.substeps
        turn_sd = cfg.target_turn_sd_rad / np.sqrt(cfg.substeps)
        for sub in range(cfg.substeps):
            s.uav_pos = start + (goal - start) * ((sub + 1) / cfg.substeps)
            self._move_targets(dt, turn_sd * noise[sub])
        s.uav_pos = goal
        s.step += 1

    def _limit_move(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        delta = goal - start
        length = np.hypot(delta[..., 0], delta[..., 1])
        too_far = length > self.move_step * (1.0 + MAX_MOVE_SLACK)
        scale = np.where(too_far, self.move_step / np.where(too_far, length, 1.0), 1.0)
        return np.where(too_far[..., None], start + delta * scale[..., None], goal)

    def _move_targets(self, dt: float, turn: np.ndarray) -> None:
        cfg, s = self.config, self.state
        closest = nearest(s.target_pos, s.uav_pos)                 # (B, T)
        threat = np.take_along_axis(s.uav_pos, closest[..., None].repeat(2, axis=-1), axis=1)
        away = s.target_pos - threat
        nearest_d = np.sqrt(away[..., 0] * away[..., 0] + away[..., 1] * away[..., 1])
        fleeing = (nearest_d < cfg.flee_distance) & (nearest_d > 0.0)
        flee_heading = np.arctan2(away[..., 1], away[..., 0])
        heading = np.where(fleeing, flee_heading, s.target_heading + turn)
        speed = np.where(fleeing, cfg.flee_speed_per_s, cfg.target_speed_per_s)
        pos = s.target_pos + (speed * dt)[..., None] * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
        s.target_pos, s.target_heading = self._bounce(pos, heading)

    def _bounce(self, pos: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        side = self.config.arena_side
        low, high = pos < 0.0, pos > side
        pos = np.clip(np.where(low, -pos, np.where(high, 2.0 * side - pos, pos)), 0.0, side)
        hit_x, hit_y = low[..., 0] | high[..., 0], low[..., 1] | high[..., 1]
        heading = np.where(hit_x, np.pi - heading, heading)
        heading = np.where(hit_y, -heading, heading)
        return pos, heading

    def _place_all(self) -> None:
        cfg, s = self.config, self.state
        for b, rng in enumerate(self.rngs):
            s.uav_pos[b] = rng.uniform(0.0, cfg.arena_side, size=(cfg.n_uavs, 2))
            s.target_pos[b] = rng.uniform(0.0, cfg.arena_side, size=(cfg.n_targets, 2))
            s.target_heading[b] = rng.uniform(-np.pi, np.pi, size=cfg.n_targets)
        s.episode += 1
