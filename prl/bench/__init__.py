"""Benchmarks (`prl bench ...`): figures printed as tables, measured as ratios in the same run."""

PUBLIC = ("core", "distributed", "teams", "bundle", "record", "sweep", "env")
