"""Contracts and pure code shared by the world, the agents and the orchestration layer; and the zenoh edge.

The layer rule (tests/test_layers.py): the model (agent.fuzzy, agent.learner, agent.policy, world.dynamics,
world.sensors, common.geometry, common.config) imports no zenoh, msgpack or mcap, and `common/bus.py` is the
only module that imports zenoh (besides the benchmarks that measure it raw, prl/bench/).
"""
