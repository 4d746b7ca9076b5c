"""The summary.json contract, written alike by `prl train` (in-process) and `prl up` (the distributed mission)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from common import provenance


def summary_dict(seed: int, lam: float, train_steps: int, avg_train: float, avg_test: float,
                 q_motion: np.ndarray | Sequence[np.ndarray], q_sensor: np.ndarray | Sequence[np.ndarray],
                 **extra: Any) -> dict[str, Any]:
    """The summary.json contract: floats at full precision, q-values keyed by UAV id ("1", "2", ...)."""
    return {
        "seed": int(seed), "lambda": float(lam), "train_steps": int(train_steps),
        "avg_reward_train": float(avg_train), "avg_reward_test": float(avg_test),
        "q": {str(k + 1): {"sensor": [float(x) for x in q_sensor[k]], "motion": [float(x) for x in q_motion[k]]}
              for k in range(len(q_motion))},
        "machine": provenance.machine(),      # why last bits may differ from another machine's summary
        **extra,
    }
