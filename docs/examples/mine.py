"""An outside policy, end to end: train a small learner on `prl.env`, save it, fly it as distributed agents with
`prl up --policy 1-3=examples.mine:Policy --policy-state FILE` (recorded), and print its reward beside the random,
greedy and fuzzy teams flown the same way.

    PYTHONPATH=docs .venv/bin/python docs/examples/mine.py            # about 40 s on 2 cores

The learner knows only the environment's documented API: the observation vector (own x, y; the phase; per target
slot dx, dy, value, sensed; per peer slot dx, dy, charge, sensed), the action mask (8 moves, one action per
target slot, then aiming at nothing) and the move geometry (move i flies `model.move_step` at angle 2 pi i / 8 from +x). It is a linear Q
on two features of each action, learned as a contextual bandit from the reward of the cycle (normalised LMS):

- align on slot j: how attractive the target is, value / (distance + 0.1), and how many peers sense it nearby;
- move i: the attractiveness of the best target seen from where the move lands.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

N_MOVES = 8
ANGLES = 2 * np.pi * np.arange(N_MOVES) / N_MOVES


class Policy:
    """Linear Q per phase on (attractiveness, crowding, 1); epsilon-greedy while learning."""

    def __init__(self, epsilon: float = 0.1, alpha: float = 0.05, seed: int = 0, move_step: float = 0.1):
        self.epsilon, self.alpha, self.move_step = epsilon, alpha, move_step
        self.weights = {"move": np.array([1.0, 0.0, 0.0]), "align": np.array([1.0, 0.0, 0.0])}
        self.rng = np.random.default_rng(seed)
        self.chosen: dict[int, dict[str, np.ndarray]] = {}      # per UAV, the features of its last actions
        self.learning = True

    # -- the policy interface -------------------------------------------------------------------------
    def reset(self, uavs: list[int], seed: int, mode: str) -> None:
        self.learning = mode == "train"

    def act(self, decision) -> np.ndarray:
        obs, mask = np.asarray(decision.observation, dtype=float), np.asarray(decision.action_mask)
        k = mask.shape[1] - N_MOVES - 1            # the K target slots; the last action aims at nothing
        phase = "move" if obs[0, 2] == 0 else "align"
        targets = obs[:, 3:3 + 4 * k].reshape(len(obs), k, 4)
        peers = obs[:, 3 + 4 * k:].reshape(len(obs), -1, 4)
        features = self._move_features(targets) if phase == "move" else self._align_features(targets, peers)
        valid = (mask[:, :N_MOVES] if phase == "move" else mask[:, N_MOVES:N_MOVES + k]).astype(bool)
        q = np.where(valid, features @ self.weights[phase], -np.inf)
        choice = q.argmax(axis=1)
        if self.learning:
            explore = self.rng.random(len(q)) < self.epsilon
            for b in np.flatnonzero(explore & valid.any(axis=1)):
                choice[b] = self.rng.choice(np.flatnonzero(valid[b]))
        for b, uav in enumerate(np.asarray(decision.uavs).tolist()):
            self.chosen.setdefault(uav, {})[phase] = features[b, choice[b]]
        if phase == "move":
            return choice
        return np.where(valid.any(axis=1), choice + N_MOVES, N_MOVES + k)      # nothing sensed: aim at nothing

    def learn(self, uavs: list[int], rewards: np.ndarray) -> None:
        if not self.learning:
            return
        for uav, r in zip(uavs, np.asarray(rewards, dtype=float).tolist()):
            for phase, phi in self.chosen.get(uav, {}).items():
                error = r - phi @ self.weights[phase]        # normalised least mean squares: stable at any scale
                self.weights[phase] += self.alpha * error * phi / (1.0 + phi @ phi)

    def state(self) -> dict:
        return {"weights": {p: w.tolist() for p, w in self.weights.items()}, "move_step": self.move_step}

    def load(self, state: dict) -> None:
        self.weights = {p: np.array(w, dtype=float) for p, w in state["weights"].items()}
        self.move_step = float(state["move_step"])

    # -- features of the observation ------------------------------------------------------------------
    @staticmethod
    def _attraction(dx: np.ndarray, dy: np.ndarray, value: np.ndarray, sensed: np.ndarray) -> np.ndarray:
        return np.where(sensed > 0, value / (np.hypot(dx, dy) + 0.1), 0.0)

    def _align_features(self, targets: np.ndarray, peers: np.ndarray) -> np.ndarray:
        dx, dy, value, sensed = (targets[..., i] for i in range(4))
        gap = np.hypot(targets[:, :, None, 0] - peers[:, None, :, 0], targets[:, :, None, 1] - peers[:, None, :, 1])
        crowd = ((gap < 0.3) & (peers[:, None, :, 3] > 0)).sum(axis=2)
        return np.stack([self._attraction(dx, dy, value, sensed), crowd, np.ones_like(dx)], axis=-1)

    def _move_features(self, targets: np.ndarray) -> np.ndarray:
        step = self.move_step * np.stack([np.cos(ANGLES), np.sin(ANGLES)], axis=-1)          # (8, 2)
        dx = targets[:, None, :, 0] - step[None, :, None, 0]
        dy = targets[:, None, :, 1] - step[None, :, None, 1]
        best = self._attraction(dx, dy, targets[:, None, :, 2], targets[:, None, :, 3]).max(axis=2)
        return np.stack([best, np.zeros_like(best), np.ones_like(best)], axis=-1)


def train(scenario: str, cycles: int, episodes: int, seed: int) -> Policy:
    """Train through prl.env as any PettingZoo learner would, then return the policy."""
    from prl.env import parallel_env

    env = parallel_env(scenario, cycles=cycles)
    policy = Policy(seed=seed, move_step=env.scenario.model.move_step)
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        policy.reset(list(range(1, env.n + 1)), seed + episode, "train")
        while env.agents:
            decision = env.decision()
            actions = policy.act(decision)
            _, rewards, _, _, _ = env.step({a: int(actions[i]) for i, a in enumerate(env.possible_agents)})
            if decision.phase == "align":
                policy.learn(list(range(1, env.n + 1)), np.array([rewards[a] for a in env.possible_agents]))
    return policy


def fly(policy: str, out: Path, steps: int, test_steps: int, state: Path | None, record: bool) -> dict:
    """One lockstep mission of the paper's team flown by `policy`; its summary.json."""
    docs = str(Path(__file__).resolve().parent.parent)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (docs, os.environ.get("PYTHONPATH")) if p)}
    argv = [sys.executable, "-m", "prl.cli", "up", "paper", "--clock", "lockstep", "--steps", str(steps),
            "--set", f"run.test_steps={test_steps}", "--policy", policy, "--out", str(out),
            *(["--policy-state", str(state)] if state else []), *([] if record else ["--no-record"])]
    done = subprocess.run(argv, capture_output=True, text=True, env=env, timeout=1800)
    if done.returncode != 0:
        raise SystemExit(f"prl up --policy {policy} exited {done.returncode}:\n{done.stderr[-3000:]}")
    return json.loads((out / "summary.json").read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=20, help="training episodes through prl.env")
    parser.add_argument("--cycles", type=int, default=300, help="paper cycles per training episode")
    parser.add_argument("--steps", type=int, default=600, help="training cycles of each mission")
    parser.add_argument("--test-steps", type=int, default=200, help="greedy test cycles of each mission")
    parser.add_argument("--out", default="logs/examples/mine", help="output folder")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    policy = train("paper", args.cycles, args.episodes, seed=0)
    state = out / "mine.policy.json"
    state.write_text(json.dumps(policy.state(), indent=1) + "\n")
    print(f"trained on prl.env ({args.episodes} episodes of {args.cycles} cycles); state in {state}")
    rows = []
    for name, spec in (("mine (trained on prl.env)", "1-3=examples.mine:Policy"), ("random", "random"),
                       ("greedy", "greedy"), ("fuzzy (the paper's learner)", "fuzzy")):
        summary = fly(spec, out / spec.split("=")[-1].split(":")[-1].lower(), args.steps, args.test_steps,
                      state if "examples" in spec else None, record="examples" in spec)
        rows.append((name, summary["avg_reward_train"], summary["avg_reward_test"], sum(summary["policy_errors"].values())))
    print(f"\npaper team, lockstep over zenoh, {args.steps} training and {args.test_steps} test cycles:\n")
    print("| policy | reward per UAV-cycle, training | test | policy errors |\n|---|---|---|---|")
    for name, train_r, test_r, errors in rows:
        print(f"| {name} | {train_r:.3f} | {test_r:.3f} | {errors} |")
    print(f"\nthe outside policy's mission and recording: {out / 'policy'}")


if __name__ == "__main__":
    main()
