"""The in-process experiments: the model run as batches of whole teams, with no messages.

- `runner`: training and greedy tests of many runs side by side; `train`: `prl train`; `train_policy`: `prl
  train-policy`, the shared linear policy's search on the vector env (`training_plan`: its size); `label_calibration`: the fuzzy
  labels from rollouts; `teams`: the random, greedy, oracle and fuzzy teams through `prl.env`; `metrics` and `intervals`:
  what a team achieves and bootstrap intervals; `plots`: every figure.
- `table1`, `baselines`, `calibration_study`: the paper's Table 1 and our comparisons; `sweep`: Table 1 over a grid;
  `workers`: where they run (local worker processes or a Dask cluster).

It imports neither `prl.mission` nor `prl.recording`.
"""

PUBLIC = ("runner", "train", "train_policy", "training_plan", "label_calibration", "teams", "metrics", "intervals",
          "plots", "table1", "baselines", "calibration_study", "sweep", "workers")
