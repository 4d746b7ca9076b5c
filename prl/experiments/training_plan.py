"""How long and how wide `prl train-policy`'s search is (prl/experiments/train_policy.py), apart from the search so
that the command line reads its defaults without importing the environment."""

from __future__ import annotations

from dataclasses import dataclass

from common.config import Scenario
from common.errors import PrlError

MAX_ROW_CYCLES = 2_000_000_000   # population x envs x UAVs x cycles x generations a run may ask for (about an hour)


@dataclass(frozen=True)
class TrainingPlan:
    """How long and how wide the search is; `check` refuses a plan that does not fit the scenario."""

    generations: int = 40
    population: int = 24
    elite: int = 6
    envs: int = 16
    cycles: int = 100
    seed: int = 0
    spread: float = 0.5          # the first generation's standard deviation of every weight
    min_spread: float = 0.02     # the spread never falls below this, so the search keeps looking

    def check(self, scenario: Scenario) -> None:
        for name in ("generations", "population", "elite", "envs", "cycles"):
            if getattr(self, name) < 1:
                raise PrlError(f"--{name} {getattr(self, name)}: must be at least 1")
        if self.elite > self.population:
            raise PrlError(f"--elite {self.elite}: more than the population ({self.population})")
        work = self.generations * self.population * self.envs * self.cycles * scenario.world.n_uavs
        if work > MAX_ROW_CYCLES:
            raise PrlError(f"{work:,} UAV-cycles (generations x population x envs x cycles x {scenario.world.n_uavs} "
                           f"UAVs): more than {MAX_ROW_CYCLES:,}, about an hour here; ask for less")
