"""Which scenario fields each way of running a scenario honours. Overriding a field the runner cannot honour is
refused (ScenarioError naming it), never silently ignored; each command names its runner, so a misspelt one fails
at import, not by turning a refusal off."""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

from common.config import LearningConfig, LinkConfig
from common.errors import ScenarioError

DISTRIBUTED_ONLY = ("run.clock", "run.time_scale", "run.lockstep_timeout_s", "run.start_timeout_s",
                    "run.checkpoint_every", "run.policies", "link.delay_s", "link.jitter_s")
CALIBRATION_ONLY = ("model.calibration_low_pct", "model.calibration_high_pct", "model.calibration_runs",
                    "model.calibration_steps", "model.calibration_policy", "model.calibration_rounds")
LEARNING = tuple(f"learning.{f.name}" for f in dataclasses.fields(LearningConfig))
LINK = tuple(f"link.{f.name}" for f in dataclasses.fields(LinkConfig))
IN_PROCESS = DISTRIBUTED_ONLY + CALIBRATION_ONLY
LAMBDA_COLUMNS = IN_PROCESS + ("learning.td_lambda",)     # runs whose columns set lambda themselves


class Runner(enum.Enum):
    """A way of running a scenario: who it is (for the refusal) and the fields it cannot honour."""

    TRAIN = ("`prl train`", IN_PROCESS)
    TABLE1 = ("`prl experiment table1`", LAMBDA_COLUMNS)
    SWEEP = ("`prl sweep`", LAMBDA_COLUMNS)
    BASELINES = ("`prl experiment baselines`", LAMBDA_COLUMNS)
    BENCH_CORE = ("`prl bench core`", IN_PROCESS + ("run.seed", "run.train_steps", "run.test_steps"))
    # random-policy rollouts with no learning, for model.calibration_steps cycles, written to --out:
    CALIBRATE = ("`prl calibrate`", DISTRIBUTED_ONLY + LEARNING + LINK + ("run.train_steps", "run.test_steps",
                                                                        "model.calibration_file"))
    CALIBRATE_LEARNED = ("`prl calibrate` (learned policy)", DISTRIBUTED_ONLY + ("run.test_steps",
                                                                                  "model.calibration_file"))
    CALIBRATION_STUDY = ("`prl experiment calibration`", LAMBDA_COLUMNS + ("learning.traces", "model.calibration_file"))
    MISSION = ("`prl up`, `prl world`, `prl agent` and `prl record`", CALIBRATION_ONLY)
    ENV = ("prl.env.parallel_env", IN_PROCESS)           # the in-process world, as prl train
    # the linear policy's search on the vector env: no fuzzy learner, its own seeds and lengths
    TRAIN_POLICY = ("`prl train-policy`", IN_PROCESS + LEARNING + ("model.calibration_file", "run.seed",
                                                                   "run.train_steps", "run.test_steps"))

    def __init__(self, who: str, ignored: tuple[str, ...]):
        self.who, self.ignored = who, ignored

    def refuse_ignored(self, overrides: dict[str, Any]) -> None:
        """ScenarioError naming the fields (by `section.field`) among `overrides` this runner cannot honour."""
        refused = [f for f in overrides if f in self.ignored]
        if refused:
            one = len(refused) == 1
            raise ScenarioError(f"{', '.join(refused)}: {self.who} cannot honour {'this field' if one else 'these fields'}"
                                f"; leave {'it' if one else 'them'} out")
