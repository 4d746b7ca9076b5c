"""In-process runner: the world and the agents called directly, with no network.

A `RunBatch` runs B independent runs of one scenario side by side (one world per run, one policy pair
per UAV), passing each UAV exactly what the distributed runtime carries: its own sensor
observation per phase and its peers' beacons (tracked sets). It is the reference the distributed
modes are checked against, and the fast path for experiments.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from agent.fuzzy_pair import PolicyLabels, PolicyPair
from common.config import Scenario
from common.observation import ALIGN, EMPTY, MOVE
from common.rng import make_rng
from world.beacon_link import beacon_links, beacons_arrived
from world.dynamics import World
from world.sensors import ground_truth, observe

ProgressFn = Callable[[int], None]


@dataclass
class Snapshot:
    """One run's arena at the end of a cycle, for the Figure 2 plot."""

    uav_pos: np.ndarray       # (N, 2)
    target_pos: np.ndarray    # (T, 2)
    target_values: np.ndarray  # (T,)
    aim: np.ndarray           # (N,) target index each camera is aligned with
    tracked: np.ndarray       # (N, T)
    step: int


@dataclass
class History:
    """Per-cycle metrics of B runs of N UAVs."""

    reward: np.ndarray      # (steps, B, N)
    epsilon: np.ndarray     # (steps, B, N)
    q_motion: np.ndarray    # (steps, B, N, 4) after the cycle's updates
    q_sensor: np.ndarray    # (steps, B, N, 4)
    td_motion: np.ndarray   # (steps, B, N)
    td_sensor: np.ndarray   # (steps, B, N)
    truth_reward: np.ndarray  # (steps, B, N) the world's ground-truth reward
    tracked: np.ndarray | None = None  # (steps, B, N, T) what each camera really held, when asked for

    @classmethod
    def empty(cls, steps: int, runs: int, uavs: int, targets: int | None = None) -> History:
        z = lambda *extra: np.zeros((steps, runs, uavs, *extra))  # noqa: E731
        tracked = None if targets is None else np.zeros((steps, runs, uavs, targets), dtype=bool)
        return cls(z(), z(), z(4), z(4), z(), z(), z(), tracked)


class RunBatch:
    """B runs of a scenario: a batched world and the policy pairs of all its UAVs."""

    def __init__(self, scenario: Scenario, labels: PolicyLabels, seeds: Sequence[int],
                 lams: Sequence[float], test: bool = False):
        self.scenario = scenario
        self.runs, self.uavs = len(seeds), scenario.world.n_uavs
        world_role, agent_role = ("test-world", "test-agent") if test else ("world", "agent")
        self.world = World(scenario.world, scenario.model.move_step, [make_rng(s, world_role) for s in seeds])
        agent_rngs = [make_rng(s, agent_role, k) for s in seeds for k in range(1, self.uavs + 1)]
        self.agents = PolicyPair(scenario, labels, np.repeat(np.asarray(lams, dtype=float), self.uavs), agent_rngs)
        self.agents.learning = not test
        self.truth_reward = np.zeros((self.runs, self.uavs))
        self.truth_tracked = np.zeros((self.runs, self.uavs, scenario.world.n_targets), dtype=bool)
        self.link_rngs = beacon_links(scenario, list(seeds), "test" if test else "train")

    def cycle(self) -> np.ndarray:
        """One decision cycle of every UAV of every run; returns the rewards (B, N)."""
        b, n = self.runs, self.uavs
        self.world.begin_cycle()
        destinations = self.agents.decide_move(observe(self.world, MOVE))
        self.world.move(destinations.reshape(b, n, 2))
        aims = self.agents.decide_align(observe(self.world, ALIGN))
        rewards = self.agents.end_cycle(*peer_counts(self.agents, self.scenario, b, n, self.world.state.uav_pos,
                                                        self.link_rngs))
        self.truth_tracked, self.truth_reward = ground_truth(self.world, self.scenario, aims.reshape(b, n))
        return rewards.reshape(b, n)

    def set_q(self, q_motion: np.ndarray, q_sensor: np.ndarray) -> None:
        """Load q-values (B*N, 4) into both rule bases, e.g. a trained policy for testing."""
        self.agents.motion.q = np.array(q_motion, dtype=float)
        self.agents.sensor.q = np.array(q_sensor, dtype=float)

    def snapshot(self, run: int = 0) -> Snapshot:
        n, s = self.uavs, self.world.state
        sl = slice(run * n, (run + 1) * n)
        tracked = self.agents.tracked_targets(self.scenario.world.n_targets)[sl]
        return Snapshot(s.uav_pos[run].copy(), s.target_pos[run].copy(), self.world.target_values.copy(),
                        self.agents.aim[sl].copy(), tracked, s.step)

    def run(self, steps: int, progress: ProgressFn | None = None, every: int = 50,
            keep_tracked: bool = False) -> History:
        """Run `steps` cycles, recording every cycle's metrics (and the tracked sets, if asked)."""
        history = History.empty(steps, self.runs, self.uavs, self.scenario.world.n_targets if keep_tracked else None)
        shape = (self.runs, self.uavs)
        a = self.agents
        for t in range(steps):
            history.reward[t] = self.cycle()
            history.truth_reward[t] = self.truth_reward
            if history.tracked is not None:
                history.tracked[t] = self.truth_tracked
            history.epsilon[t] = a.epsilon.reshape(shape)
            history.q_motion[t] = a.motion.q.reshape(*shape, 4)
            history.q_sensor[t] = a.sensor.q.reshape(*shape, 4)
            history.td_motion[t] = a.motion.last_delta.reshape(shape)
            history.td_sensor[t] = a.sensor.last_delta.reshape(shape)
            if progress and (t + 1) % every == 0:
                progress(every)
        if progress and steps % every:
            progress(steps % every)
        return history


@dataclass
class Outcome:
    """Training and greedy-test results of B runs."""

    train: History
    test_reward: np.ndarray   # (test_steps, B, N) ground truth (the world's reward, true M_n)
    q_motion: np.ndarray      # (B*N, 4) final
    q_sensor: np.ndarray
    epsilon: np.ndarray       # (B*N,) final
    snapshot: Snapshot        # run 0 at the end of training


def peer_counts(agents: PolicyPair, scenario: Scenario, runs: int, uavs: int, uav_pos: np.ndarray,
                link_rngs: list[np.random.Generator] | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """How many peers' beacons, of those reaching each UAV of B runs of N (positions (B, N, 2) at reward time),
    announce each of its target slots (A, K): the tracked sets of every UAV of the same run, less its own. With
    `model.sensor_peers = "announced"` also the same beacons counted by target (A, T), the next align's input;
    None otherwise."""
    b, n, a = runs, uavs, agents
    beacons = a.tracked_targets(scenario.world.n_targets).reshape(b, n, -1)   # (B, N, T)
    ids = np.maximum(a.target_ids, 0)
    run = np.repeat(np.arange(b), n)[:, None]
    arriving = beacons_arriving(scenario, uav_pos, link_rngs)
    by_target = None
    if arriving is True:     # every peer is heard: the team's count less the UAV's own
        team = beacons.sum(axis=1)
        counts = team[run, ids] - a.tracked
        if scenario.model.sensor_peers == "announced":
            by_target = np.repeat(team, n, axis=0) - beacons.reshape(b * n, -1)
    else:
        heard = np.tile(~np.eye(n, dtype=bool), (b, 1)) & arriving                  # (A, N)
        announced = beacons.transpose(0, 2, 1)[run, ids]                              # (A, K, N)
        counts = (announced & heard[:, None, :]).sum(axis=-1)
        if scenario.model.sensor_peers == "announced":
            by_target = np.matmul(heard.reshape(b, n, n).astype(np.int64), beacons.astype(np.int64)).reshape(b * n, -1)
    return np.where(a.target_ids != EMPTY, counts, 0), by_target


def beacons_arriving(scenario: Scenario, uav_pos: np.ndarray, link_rngs: list[np.random.Generator] | None
                     ) -> np.ndarray | bool:
    """Which peer beacons reach each UAV (A, N): the link's loss and communication range; True if all."""
    link, n = scenario.link, uav_pos.shape[1]
    arriving: np.ndarray | bool = True
    if link_rngs is not None:
        arriving = beacons_arrived(scenario, link_rngs, n).reshape(-1, n)
    if np.isfinite(link.comm_range):
        d = np.hypot(uav_pos[:, :, None, 0] - uav_pos[:, None, :, 0], uav_pos[:, :, None, 1] - uav_pos[:, None, :, 1])
        arriving = arriving & (d <= link.comm_range).reshape(-1, n)
    return arriving


def train_and_test(scenario: Scenario, labels: PolicyLabels, seeds: Sequence[int], lams: Sequence[float],
                   train_steps: int, test_steps: int, progress: ProgressFn | None = None) -> Outcome:
    """Train B runs for `train_steps` cycles, then test each final policy greedily on fresh placements."""
    team = RunBatch(scenario, labels, seeds, lams)
    history = team.run(train_steps, progress)
    snapshot = team.snapshot(0)
    test_reward = evaluate(scenario, labels, seeds, team.agents.motion.q, team.agents.sensor.q, test_steps, progress)
    return Outcome(history, test_reward, team.agents.motion.q.copy(), team.agents.sensor.q.copy(),
                   team.agents.epsilon.copy(), snapshot)


def evaluate(scenario: Scenario, labels: PolicyLabels, seeds: Sequence[int], q_motion: np.ndarray | None,
             q_sensor: np.ndarray | None, steps: int, progress: ProgressFn | None = None) -> np.ndarray:
    """Greedy test (learning off, epsilon 0, fresh placements) of given q-values, or all-zero ones: the world's
    ground-truth reward (steps, B, N), which equals the agents' own when no beacon is lost."""
    return evaluate_history(scenario, labels, seeds, q_motion, q_sensor, steps, progress).truth_reward


def evaluate_history(scenario: Scenario, labels: PolicyLabels, seeds: Sequence[int], q_motion: np.ndarray | None,
                     q_sensor: np.ndarray | None, steps: int, progress: ProgressFn | None = None,
                     keep_tracked: bool = False) -> History:
    """`evaluate`'s greedy test, with its whole history."""
    return greedy_team(scenario, labels, seeds, q_motion, q_sensor).run(steps, progress, keep_tracked=keep_tracked)


def greedy_team(scenario: Scenario, labels: PolicyLabels, seeds: Sequence[int], q_motion: np.ndarray | None,
                q_sensor: np.ndarray | None) -> RunBatch:
    """The team of a greedy test (learning off, epsilon 0, the test placements) with given q-values or all-zero
    ones."""
    team = RunBatch(scenario, labels, seeds, [0.0] * len(seeds), test=True)
    if q_motion is not None and q_sensor is not None:
        team.set_q(q_motion, q_sensor)
    return team
