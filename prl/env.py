"""The public environment API: the prl world as a PettingZoo `ParallelEnv` (the class lives with the world,
in world/env.py).

    from prl.env import parallel_env
    env = parallel_env("paper", overrides={"world.n_uavs": 5}, max_cycles=500, render_mode=None)
    observations, infos = env.reset(seed=0)
"""

from world.env import InvalidActionError, UavParallelEnv, agent_name, parallel_env

__all__ = ["InvalidActionError", "UavParallelEnv", "agent_name", "parallel_env"]
