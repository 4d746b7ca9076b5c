"""The public environment API: the prl world as a PettingZoo `ParallelEnv` (the class lives with the world,
in world/env.py), and its AEC view.

    from prl.env import parallel_env
    env = parallel_env("paper", overrides={"world.n_uavs": 5}, cycles=500, render_mode=None)
    observations, infos = env.reset(seed=0)

An episode lasts `max_cycles` steps (PettingZoo's meaning: every agent acts once per step; a paper cycle is two
steps, move then align) or `cycles` paper cycles; by default the scenario's `run.train_steps` cycles.
"""

from __future__ import annotations

from typing import Any

from pettingzoo.utils.conversions import parallel_to_aec
from pettingzoo.utils.env import AECEnv

from common.config import Scenario, resolve_field
from common.scope import Runner
from world import env as world_env
from world import vector_env as world_vector_env
from world.env import InvalidActionError, UavParallelEnv, agent_name
from world.vector_env import UavVectorEnv

__all__ = ["InvalidActionError", "UavParallelEnv", "UavVectorEnv", "agent_name", "env", "parallel_env", "vector_env"]


def parallel_env(scenario: str | Scenario = "paper", overrides: dict[str, Any] | None = None,
                 max_cycles: int | None = None, render_mode: str | None = None, strict: bool = False,
                 cycles: int | None = None, flat: bool = False) -> UavParallelEnv:
    """The environment of a built-in scenario name or scenario file, with `section.field` overrides as `--set`
    gives them. A broken scenario or override, or one the in-process world cannot honour (the distributed
    runtime's and the calibration's fields, as for `prl train`), raises ScenarioError naming it. `flat`: each
    observation is the float32 vector alone (a Box space, for SuperSuit's observation wrappers), its action mask
    in `infos[agent]["action_mask"]`."""
    Runner.ENV.refuse_ignored({resolve_field(k): v for k, v in (overrides or {}).items()})
    return world_env.parallel_env(scenario, overrides, max_cycles, render_mode, strict, cycles, flat)


def env(scenario: str | Scenario = "paper", overrides: dict[str, Any] | None = None, max_cycles: int | None = None,
        render_mode: str | None = None, strict: bool = False, cycles: int | None = None, flat: bool = False) -> AECEnv:
    """The same environment as PettingZoo's AEC (agent-by-agent) API."""
    return parallel_to_aec(parallel_env(scenario, overrides, max_cycles, render_mode, strict, cycles, flat))


def vector_env(scenario: str | Scenario = "paper", num_envs: int = 1, seed: int | None = None,
               overrides: dict[str, Any] | None = None, max_cycles: int | None = None, cycles: int | None = None,
               strict: bool = False) -> UavVectorEnv:
    """`num_envs` worlds stepped in one call, arrays (num_envs, N, ...) in and out (world/vector_env.py); env b is
    seeded `seed` + b and equals a `parallel_env` reset with that seed, bit for bit. Overrides as `parallel_env`."""
    Runner.ENV.refuse_ignored({resolve_field(k): v for k, v in (overrides or {}).items()})
    return world_vector_env.vector_env(scenario, num_envs, seed, overrides, max_cycles, cycles, strict)
