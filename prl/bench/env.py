"""`prl bench env`: the environment's speed for a trainer, and each built-in policy's decisions per second.

- steps/s of one `prl.env` parallel env (random valid actions; a step is one phase of every UAV), of as many envs as
  cores in worker processes (their sum: how a vectorised trainer scales), of `prl.env.vector_env` at B = 64, 256
  and 1024 on one core (UAV-steps/s, and over one env in the same run), and PettingZoo's own
  `performance_benchmark` on the AEC view (agent turns/s);
- decisions/s of random, greedy and fuzzy (one decision: one UAV's move or align): the policy alone on a whole
  team's decision, and in an agent host of the whole team flying a lockstep mission on the in-memory bus (the
  host's machinery, and the world it talks to, included).
"""

from __future__ import annotations

import contextlib
import io
import logging
import multiprocessing as mp
import re
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from agent.fuzzy_pair import PolicyPair
from agent.labels import load_labels
from agent.node import run_host
from agent.policies import make_policy
from common.config import Scenario, load_scenario
from common.rng import make_rng
from common.transport import MemoryHub, MemoryTransport
from prl.bench.report import report
from prl.env import env as aec_env
from prl.env import parallel_env, vector_env
from prl.runtime.console import progress_bar
from world.node import run_world, world_node

POLICIES = ("random", "greedy", "fuzzy")


def env_steps_per_s(scenario: str, seconds: float, seed: int = 0) -> float:
    """Parallel steps per second of one env with uniformly random valid actions (episodes restart as they end)."""
    env = parallel_env(scenario, cycles=200)
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    steps, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds or steps < 10:
        actions = {a: int(rng.choice(np.flatnonzero(o["action_mask"]))) for a, o in obs.items()}
        obs, _, _, _, _ = env.step(actions)
        if not env.agents:
            obs, _ = env.reset(seed=seed)
        steps += 1
    return steps / elapsed


VECTOR_SIZES = (64, 256, 1024)


def vector_uav_steps_per_s(scenario: str, num_envs: int, seconds: float, seed: int = 0) -> float:
    """UAV-steps per second of a vector env of `num_envs` worlds with random valid actions (drawn in numpy from
    the masks, outside the timing: the env's own cost), episodes autoreset."""
    vec = vector_env(scenario, num_envs=num_envs, cycles=200)
    rng = np.random.default_rng(seed)
    _, infos = vec.reset(seed=seed)
    steps, busy = 0, 0.0
    while busy < seconds or steps < 4:
        masks = infos["action_mask"]
        actions = (rng.random(masks.shape) * masks).argmax(axis=2)      # a uniform valid action per UAV
        start = time.perf_counter()
        _, _, _, _, infos = vec.step(actions)
        busy += time.perf_counter() - start
        steps += 1
    return steps * num_envs * vec.n / busy


def pettingzoo_turns_per_s(scenario: str) -> float:
    """PettingZoo's `performance_benchmark` on the AEC view (it runs 5 s and prints); its turns per second."""
    from pettingzoo.test import performance_benchmark

    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        performance_benchmark(aec_env(scenario, cycles=200))
    found = re.search(r"([\d.eE+-]+) turns per second", printed.getvalue())
    return float(found.group(1)) if found else float("nan")


def _decision_rate(policy: str, scenario: Scenario, seconds: float) -> float:
    """Decisions per second of `policy` alone, deciding for the whole team at once (as a host of all its UAVs)."""
    env = parallel_env(scenario, cycles=10_000)
    env.reset(seed=0)
    n = env.n
    if policy == "fuzzy":
        pair = PolicyPair(scenario, load_labels(scenario), np.full(n, 0.5), [make_rng(0, "agent", k) for k in
                                                                             range(1, n + 1)])
        decide = lambda d: pair.decide_move(d.sensed) if d.phase == "move" else pair.decide_align(d.sensed)  # noqa: E731
    else:
        made = make_policy(policy, scenario)
        decide = made.act
    decisions = [env.decision()]
    env.step({a: 0 for a in env.agents})
    decisions.append(env.decision())
    count, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds or count < 4:
        decide(decisions[count % 2])
        count += 1
    return count * n / elapsed


def _host_rate(policy: str, scenario: Scenario, cycles: int) -> float:
    """Decisions per second of one host of the whole team flying `policy` in a lockstep mission on the memory bus."""
    s = scenario.replace(**{"run.clock": "lockstep", "run.train_steps": cycles, "run.test_steps": 0,
                            "run.policies": policy})
    hub, stop, log = MemoryHub(), threading.Event(), logging.getLogger("prl.bench.env")
    uavs = list(range(1, s.world.n_uavs + 1))
    made = None if policy == "fuzzy" else make_policy(policy, s)
    with tempfile.TemporaryDirectory() as folder:
        def world() -> None:
            with world_node(MemoryTransport(hub), s, "bench") as node:
                run_world(s, node, stop, log, Path(folder), None, None)

        threads = [threading.Thread(target=world),
                   threading.Thread(target=run_host, args=(s, MemoryTransport(hub), "bench", uavs, load_labels(s),
                                                           dict.fromkeys(uavs), {}, stop, log, 0.0, made))]
        start = time.perf_counter()
        for t in threads:
            t.start()
        for t in threads:
            t.join(600)
        elapsed = time.perf_counter() - start
    return 2 * cycles * len(uavs) / elapsed


def _steps_in_worker(args: tuple[str, float, int]) -> float:
    return env_steps_per_s(*args)


def bench_env(scenario: str = "paper", seconds: float = 2.0, team: str = "team30", cycles: int = 100,
              workers: int | None = None) -> dict[str, float]:
    load_scenario(scenario)                  # a wrong name is refused before anything runs
    workers = workers or mp.cpu_count()
    big = load_scenario(team)
    figures: dict[str, float] = {}
    with progress_bar(3 + len(VECTOR_SIZES) + 2 * len(POLICIES), f"bench env: {scenario}, policies on {team}") as advance:
        one = env_steps_per_s(scenario, seconds)
        figures[f"{scenario}_env_steps_per_s"] = one
        figures[f"{scenario}_env_uav_steps_per_s"] = one * load_scenario(scenario).world.n_uavs
        advance(1)
        with mp.get_context("spawn").Pool(workers) as pool:
            rates = pool.map(_steps_in_worker, [(scenario, seconds, seed) for seed in range(workers)])
        figures[f"{scenario}_{workers}_envs_in_processes_steps_per_s"] = float(sum(rates))
        figures[f"{scenario}_{workers}_envs_over_one"] = float(sum(rates)) / one
        advance(1)
        for size in VECTOR_SIZES:
            rate = vector_uav_steps_per_s(scenario, size, seconds)
            figures[f"{scenario}_vector{size}_uav_steps_per_s"] = rate
            figures[f"{scenario}_vector{size}_over_one_env"] = rate / figures[f"{scenario}_env_uav_steps_per_s"]
            advance(1)
        turns = pettingzoo_turns_per_s(scenario)
        figures[f"{scenario}_pettingzoo_aec_turns_per_s"] = turns
        figures[f"{scenario}_aec_turns_over_parallel_uav_steps"] = turns / figures[f"{scenario}_env_uav_steps_per_s"]
        advance(1)
        for policy in POLICIES:
            figures[f"{team}_{policy}_decisions_per_s"] = _decision_rate(policy, big, seconds)
            advance(1)
            figures[f"{team}_{policy}_in_host_decisions_per_s"] = _host_rate(policy, big, cycles)
            advance(1)
    report("env", f"prl bench env: {scenario} env steps; policies on {team} ({big.world.n_uavs} UAVs)", figures,
           {"scenario": scenario, "seconds": seconds, "team": team, "cycles": cycles, "workers": workers})
    return figures
