"""Orchestration, as feature packages; each names its public modules in `PUBLIC` (what other packages may import;
tests/unit/test_layers.py enforces it and the directions between packages):

- `prl.env`: the public environment API (the world as a PettingZoo ParallelEnv).
- `prl.cli`: the `prl` command line, parsing and printing only; nothing imports it.
- `prl.mission`: `prl up`, the supervised distributed mission.
- `prl.recording`: the recorder, recordings read, inspected, plotted, replayed and their losses counted.
- `prl.experiments`: the in-process runner, training, calibration, the paper's experiments, sweeps.
- `prl.runtime`: what every process does alike: lifecycle, launching, the router, the console.
- `prl.bench`: the benchmarks.
"""

__version__ = "0.1.0"
