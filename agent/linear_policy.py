"""A shared linear policy: one weight vector, the same for every UAV, scores each candidate action from what the UAV
senses and what its peers announced, and the UAV takes the best valid one.

Align, per sensed target slot j (`ALIGN_FEATURES`):
- `share`: V_j / max(d_j, d_floor)^p, the reward the UAV would get tracking j alone;
- `split share`: that share over (1 + A_j), A_j the peers announcing j in their last beacons;
- `cone share`: the greedy policy's figure, the split shares summed over the camera cone aimed at j;
- `announced`: A_j itself;
- `nearer peers`: the sensed peers nearer to j than the UAV.
Move, per candidate location c (`MOVE_FEATURES`):
- `cone share`: the best cone share the UAV would have from c (the greedy policy's figure);
- `cone share alone`: the same with no peer announcing anything;
- `crowding`: the sensed peers' potential at c, sum of 1 / max(d, d_floor)^2.
The three share features of a phase are divided by their largest value over the UAV's choices and `crowding` by its
own, so the weights do not depend on the arena's scale. With the weights `GREEDY` the policy chooses exactly what the
greedy policy chooses (agent/policies.py), so training (`prl train-policy`) starts from it.

Flown as any outside policy: `prl up --policy agent.linear_policy:LinearPolicy --policy-state FILE`, FILE a policy
file (`state()`, kind `prl.shared-linear`), which also carries the geometry it was trained on: a mission whose
scenario differs in it is refused (`check_scenario`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from agent.policies import cone_totals, cone_views
from common.config import Scenario
from common.decision import Decision, aim_nothing
from common.geometry import N_MOVES, distances, potential
from common.observation import ALIGN

KIND, VERSION = "prl.shared-linear", 1
ALIGN_FEATURES = ("share", "split share", "cone share", "announced", "nearer peers")
MOVE_FEATURES = ("cone share", "cone share alone", "crowding")
GREEDY = {"align": dict.fromkeys(ALIGN_FEATURES, 0.0) | {"cone share": 1.0},
          "move": dict.fromkeys(MOVE_FEATURES, 0.0) | {"cone share": 1.0}}
GEOMETRY_FIELDS = ("model.d_floor", "model.reward_exponent", "world.camera_fov_deg", "world.camera_range")


def geometry_of(scenario: Scenario) -> dict[str, float | None]:
    """The scenario fields the features depend on (an unlimited camera range as None: JSON has no infinity)."""
    w, m = scenario.world, scenario.model
    return {"model.d_floor": m.d_floor, "model.reward_exponent": m.reward_exponent,
            "world.camera_fov_deg": w.camera_fov_deg,
            "world.camera_range": None if math.isinf(w.camera_range) else w.camera_range}


def _scaled(x: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """x over its largest valid value in each row (rows with nothing positive unchanged); 0 where not valid."""
    x = np.where(valid, x, 0.0)
    top = x.max(axis=-1, keepdims=True)
    return x / np.where(top > 0, top, 1.0)


class Features:
    """The features of a decision, computed once for any number of weight vectors (the trainer scores a whole
    population on one decision)."""

    def __init__(self, geometry: dict[str, float | None]):
        def number(field: str) -> float:      # None: unlimited (only the camera range may be)
            value = geometry[field]
            return math.inf if value is None else float(value)

        self.args = (number("model.d_floor"), number("model.reward_exponent"),
                     math.radians(number("world.camera_fov_deg")) / 2, number("world.camera_range"))

    def align(self, decision: Decision) -> tuple[np.ndarray, np.ndarray]:
        """(B, K, 5) features and (B, K) validity of aiming at each target slot."""
        obs, (d_floor, exponent, half_fov, camera_range) = decision.sensed, self.args
        k = obs.target_ids.shape[1]
        valid = decision.action_mask[:, N_MOVES:N_MOVES + k].astype(bool)
        announced = decision.announced[:, :k].astype(np.float64)
        d = distances(obs.own_pos, obs.target_pos)                                             # (B, K)
        share = _scaled(obs.target_values / np.maximum(d, d_floor) ** exponent, valid)
        views = cone_views(obs.own_pos, obs, half_fov, camera_range)
        cone = cone_totals(views, obs.own_pos, obs, announced, d_floor, exponent)
        peer_d = distances(obs.uav_pos, obs.target_pos[:, None])                               # (B, M, K)
        nearer = ((peer_d < d[:, None]) & obs.uav_seen[..., None]).sum(axis=1)
        features = np.stack([share, share / (1.0 + announced), _scaled(cone, valid), announced,
                             nearer.astype(np.float64)], axis=-1)
        return features, valid

    def move(self, decision: Decision) -> np.ndarray:
        """(B, 8, 3) features of each candidate location."""
        obs, (d_floor, exponent, half_fov, camera_range) = decision.sensed, self.args
        k = obs.target_ids.shape[1]
        every = np.ones((obs.size, N_MOVES), dtype=bool)
        views = cone_views(decision.candidates, obs, half_fov, camera_range)

        def best(announced: np.ndarray) -> np.ndarray:
            top = cone_totals(views, decision.candidates, obs, announced, d_floor, exponent).max(axis=-1)   # (B, 8)
            return _scaled(np.where(np.isfinite(top), top, 0.0), every)

        crowding = potential(decision.candidates, obs.uav_pos, obs.uav_seen.astype(np.float64), d_floor)
        return np.stack([best(decision.announced[:, :k].astype(np.float64)), best(np.zeros(obs.target_ids.shape)),
                         _scaled(crowding, every)], axis=-1)

    def choose(self, decision: Decision, align_w: np.ndarray, move_w: np.ndarray) -> np.ndarray:
        """(B,) the best valid action under weights (5,) and (3,), or one row of weights per UAV, (B, 5) and (B, 3)."""
        if decision.phase == ALIGN:
            features, valid = self.align(decision)
            scores = np.where(valid, _scores(features, align_w), -np.inf)
            nothing = aim_nothing(decision.action_mask.shape[1] - N_MOVES - 1)
            return np.where(valid.any(axis=1), scores.argmax(axis=1) + N_MOVES, nothing)
        return _scores(self.move(decision), move_w).argmax(axis=1)


def _scores(features: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(B, C) the weighted sums of features (B, C, F) under weights (F,) or (B, F)."""
    return features @ weights if weights.ndim == 1 else np.einsum("bcf,bf->bc", features, weights)


class LinearPolicy:
    """The policy interface's shared linear policy (common/decision.py); made with no arguments (as `--policy`
    makes it) it flies only once a policy file is loaded (`load`)."""

    def __init__(self, weights: dict[str, dict[str, float]] | None = None,
                 geometry: dict[str, float | None] | None = None, trained: dict[str, Any] | None = None):
        self._set(weights or GREEDY, geometry, trained or {})

    def _set(self, weights: dict[str, dict[str, float]], geometry: dict[str, float | None] | None,
             trained: dict[str, Any]) -> None:
        self.weights, self.geometry, self.trained = weights, geometry, trained
        self.features = Features(geometry) if geometry is not None else None

    @property
    def align_w(self) -> np.ndarray:
        return np.array([self.weights["align"][f] for f in ALIGN_FEATURES])

    @property
    def move_w(self) -> np.ndarray:
        return np.array([self.weights["move"][f] for f in MOVE_FEATURES])

    def act(self, decision: Decision) -> np.ndarray:
        if self.features is None:
            raise ValueError("LinearPolicy: no geometry (load a policy file first)")
        return self.features.choose(decision, self.align_w, self.move_w)

    def state(self) -> dict[str, Any]:
        return {"kind": KIND, "version": VERSION, "geometry": self.geometry, "align": self.weights["align"],
                "move": self.weights["move"], "trained": self.trained}

    def load(self, state: dict[str, Any]) -> None:
        """Take a policy file's content; ValueError naming the field that does not fit."""
        if not isinstance(state, dict) or state.get("kind") != KIND:
            raise ValueError(f"not a {KIND} policy file (kind {state.get('kind') if isinstance(state, dict) else state!r})")
        if state.get("version") != VERSION:
            raise ValueError(f"version {state.get('version')!r}: this prl reads version {VERSION}")
        geometry = state.get("geometry")
        if not isinstance(geometry, dict) or set(geometry) != set(GEOMETRY_FIELDS):
            raise ValueError(f"geometry: expected the fields {', '.join(GEOMETRY_FIELDS)}")
        for field, value in geometry.items():
            if not (isinstance(value, (int, float)) and math.isfinite(value)) and not (
                    value is None and field == "world.camera_range"):
                raise ValueError(f"geometry.{field}: {value!r} is not a finite number")
        weights = {}
        for phase, names in (("align", ALIGN_FEATURES), ("move", MOVE_FEATURES)):
            given = state.get(phase)
            if not isinstance(given, dict) or set(given) != set(names):
                raise ValueError(f"{phase}: expected the weights {', '.join(names)}")
            bad = [n for n in names if not isinstance(given[n], (int, float)) or not math.isfinite(given[n])]
            if bad:
                raise ValueError(f"{phase}.{bad[0]}: {given[bad[0]]!r} is not a finite number")
            weights[phase] = {n: float(given[n]) for n in names}
        self._set(weights, geometry, state.get("trained") or {})

    def check_scenario(self, scenario: Scenario) -> None:
        """Refuse (ValueError) a mission whose geometry differs from the file's, or a policy with no file loaded
        (it would fly the greedy weights under a trained policy's name)."""
        if self.geometry is None:
            raise ValueError("no policy file loaded: give --policy-state FILE (a `prl train-policy` file)")
        wanted = geometry_of(scenario)
        differ = [f"{f} {self.geometry[f]} (the mission: {wanted[f]})" for f in GEOMETRY_FIELDS
                  if self.geometry[f] != wanted[f]]
        if differ:
            raise ValueError("trained on another geometry: " + "; ".join(differ))
