"""Orchestration: the command line, the in-process runner, calibration, experiments and benchmarks."""

__version__ = "0.1.0"
