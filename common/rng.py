"""Explicit random generators derived from the scenario seed: one per role and id, no global state."""

import numpy as np

ROLES = {"world": 1, "agent": 2, "test-world": 3, "test-agent": 4, "calibration": 5, "link": 6, "test-link": 7}


def make_rng(seed: int, role: str, index: int = 0) -> np.random.Generator:
    """The generator of `role` number `index` (e.g. agent 2) in the run with `seed`."""
    return np.random.default_rng(np.random.SeedSequence([seed, ROLES[role], index]))
