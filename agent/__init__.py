"""One UAV's brain: two fuzzy rule bases, the TD(lambda) learner and the policy pair that co-evolves.

Pure numpy except `agent/node.py`, which drives the pair with messages through `common.node` (never zenoh
directly; tests/test_layers.py).
"""
