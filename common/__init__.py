"""Contracts and pure code shared by the world, the agents and the orchestration layer; and the zenoh edge.

The layer rule (tests/test_layers.py): the model (agent.fuzzy, agent.learner, agent.fuzzy_pair, world.dynamics,
world.sensors, common.geometry, common.config) imports no zenoh, msgpack or mcap, and `common/zenoh_config.py` and
`common/zenoh_session.py` are the only modules that import zenoh (besides the benchmarks that measure it raw,
prl/bench/).
"""
