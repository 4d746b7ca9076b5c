"""TD(lambda) Q-learning of the consequents q1..q4 of one rule base, batched over A UAVs.

    delta = r + gamma * max_a' Q(s', a') - Q(s, a)
    e     <- gamma * lambda * e + phi(s, a)      (accumulating traces, docs/model.md)
    e     <- max(gamma * lambda * e, phi(s, a))  (replacing traces, the scenario option)
    q     <- q + alpha * delta * e
Traces are reset when the world re-randomises (a new episode).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from agent.fuzzy import N_RULES, rule_output

STATE = ("q", "trace", "last_phi", "pending", "episode", "last_delta")
"""The per-UAV arrays of a TDLambda (leading axis A)."""


@dataclass
class TDLambda:
    """q-values, traces and the last decision's features of one rule base for A UAVs."""

    size: int
    replacing: bool = False                   # replacing instead of accumulating traces
    q: np.ndarray = field(init=False)
    trace: np.ndarray = field(init=False)
    last_phi: np.ndarray = field(init=False)
    pending: np.ndarray = field(init=False)   # (A,) a decision awaits its TD update
    episode: np.ndarray = field(init=False)   # (A,) episode of the last decision
    last_delta: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.q = np.zeros((self.size, N_RULES))
        self.trace = np.zeros((self.size, N_RULES))
        self.last_phi = np.zeros((self.size, N_RULES))
        self.pending = np.zeros(self.size, dtype=bool)
        self.episode = np.full(self.size, -1, dtype=np.int64)
        self.last_delta = np.zeros(self.size)

    def take(self, rows: np.ndarray) -> TDLambda:
        """A copy of the learners of `rows` (a batch of those UAVs alone)."""
        sub = TDLambda(len(rows), self.replacing)
        for name in STATE:
            setattr(sub, name, getattr(self, name)[rows])
        return sub

    def put(self, rows: np.ndarray, sub: TDLambda) -> None:
        """Write back the learners `take(rows)` returned, after they have been used."""
        for name in STATE:
            getattr(self, name)[rows] = getattr(sub, name)

    def values(self, phi: np.ndarray) -> np.ndarray:
        """Q of every candidate (A, C, 4) -> (A, C)."""
        return rule_output(phi, self.q[:, None, :])

    def update(self, reward: np.ndarray, next_max: np.ndarray, alpha: float, gamma: float,
               lam: np.ndarray) -> np.ndarray:
        """Apply the TD(lambda) update for the pending decision of every UAV that has one; returns delta."""
        delta = reward + gamma * next_max - rule_output(self.last_phi, self.q)
        delta = np.where(self.pending, delta, 0.0)
        decayed = gamma * lam[:, None] * self.trace
        trace = np.maximum(decayed, self.last_phi) if self.replacing else decayed + self.last_phi
        self.trace = np.where(self.pending[:, None], trace, self.trace)
        self.q = self.q + alpha * delta[:, None] * self.trace
        self.last_delta = delta
        return delta

    def reset_traces(self, where: np.ndarray) -> None:
        """Zero the traces of the UAVs where `where` (A,) is True."""
        self.trace = np.where(where[:, None], 0.0, self.trace)

    def remember(self, phi: np.ndarray, episode: np.ndarray) -> None:
        """Keep the features (A, 4) of the decision just taken until the next decision's TD update."""
        self.last_phi = phi
        self.episode = episode.copy()
        self.pending = np.ones(self.size, dtype=bool)
