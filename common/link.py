"""The scenario's radio link (`[link]`) on what one node receives: a message on a UAV key is lost with the link's
probability (a beacon with `beacon_heard_probability`), else delivered after the link's delay and jitter. Seeded
per node, so a run's losses repeat exactly."""

from __future__ import annotations

import numpy as np

from common import keys
from common.config import LinkConfig


class LinkModel:
    """One receiving node's link: its draws and how many messages it lost."""

    def __init__(self, config: LinkConfig, rng: np.random.Generator):
        self.config, self.rng = config, rng
        self.lost = 0
        self.delays = config.delay_s > 0 or config.jitter_s > 0     # whether a delay line is needed

    def delay_of(self, key: str) -> float | None:
        """For one received message on `key`: None if it is lost, else its delay (s). Learning is never impaired."""
        parsed = keys.parse_uav(key)
        if parsed is None or parsed[2] == "learning":
            return 0.0
        link = self.config
        heard = link.beacon_heard_probability() if parsed[2] == "beacon" else 1.0 - link.loss
        if self.rng.random() >= heard:
            self.lost += 1
            return None
        return max(0.0, link.delay_s + (self.rng.uniform(-link.jitter_s, link.jitter_s) if link.jitter_s else 0.0))
