"""Contracts and pure code shared by the world, the agents and the orchestration layer."""
