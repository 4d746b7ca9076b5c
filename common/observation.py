"""What a UAV senses in one phase of a cycle, batched over UAVs (leading axis A).

This is exactly what the world's sensor message carries to one agent; the in-process runner
stacks the observations of many UAVs (of many runs) along the leading axis. Ids are 1-based;
array slots are by index (id - 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MOVE, ALIGN = "move", "align"
PHASES = (MOVE, ALIGN)


@dataclass(frozen=True)
class Observation:
    """One phase's sensing of A UAVs."""

    phase: str
    step: int                 # cycle index t (0-based)
    episode: np.ndarray       # (A,) re-randomisation count; a change resets the TD traces
    own_pos: np.ndarray       # (A, 2) GPS position of the sensing UAV
    uav_pos: np.ndarray       # (A, N, 2) positions of all UAVs by index (own slot included)
    uav_seen: np.ndarray      # (A, N) bool: the UAV senses that peer (own slot False)
    target_pos: np.ndarray    # (A, T, 2) target positions by target index
    target_values: np.ndarray  # (A, T) target values (from the camera's colour segmentation)

    @property
    def size(self) -> int:
        return self.own_pos.shape[0]
