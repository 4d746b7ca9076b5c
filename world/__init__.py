"""The simulator: physics, targets and every UAV's sensors and actuators (stands in for Player/Stage).

Pure numpy except `world/node.py`, which serves it over `common.node` (never zenoh directly; tests/test_layers.py).
"""
