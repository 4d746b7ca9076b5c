"""`prl bench core`: in-process UAV-decisions per second (one decision = one UAV's move + align + learn).

Measures the per-UAV path (one run, the shape an agent node computes) and the batched path (many
runs side by side) in the same process, then one run of each scaled scenario (the whole team in one
process, as its cycles per second), and fits how the cost per decision grows with the team size.
"""

from __future__ import annotations

import time

import numpy as np

from agent.labels import load_labels
from common.config import Scenario, load_scenario
from prl.bench.report import report
from prl.experiments.runner import RunBatch
from prl.runtime.console import progress_bar


def decisions_per_second(scenario: Scenario, runs: int, seconds: float) -> float:
    """Cycles of `runs` runs for about `seconds` (at least 3 cycles); returns UAV-decisions per second."""
    labels = load_labels(scenario)
    team = RunBatch(scenario, labels, list(range(runs)), [scenario.learning.td_lambda] * runs)
    team.cycle()  # warm up
    cycles, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds or cycles < 3:
        team.cycle()
        cycles += 1
    return cycles * runs * scenario.world.n_uavs / elapsed


SCALED = ("team10", "team30", "team300", "team1000")


def bench_core(scenario: Scenario, seconds: float = 2.0, batch: int = 64, scaled: tuple[str, ...] = SCALED
               ) -> dict[str, float]:
    """Measure and print the figures; returns them keyed by name with units.

    Besides the given scenario (one run, and `batch` runs side by side), one run of each `scaled`
    scenario (the whole team in one process), and the log-log slope of cost per decision against team size.
    """
    teams = [load_scenario(name) for name in scaled]
    with progress_bar(2 + len(teams), "bench core") as advance:
        single = decisions_per_second(scenario, 1, seconds)
        advance(1)
        batched = decisions_per_second(scenario, batch, seconds)
        advance(1)
        figures = {f"{scenario.name}_single_run_decisions_per_s": single,
                   f"{scenario.name}_batch{batch}_decisions_per_s": batched,
                   "batched_over_single_ratio": batched / single}
        sizes, costs, ranges = [scenario.world.n_uavs], [1.0 / single], {}
        for team in teams:
            rate = decisions_per_second(team, 1, seconds)
            w = team.world
            figures[f"{team.name}_{w.n_uavs}x{w.n_targets}_decisions_per_s"] = rate
            figures[f"{team.name}_{w.n_uavs}x{w.n_targets}_cycles_per_s"] = rate / w.n_uavs
            sizes.append(w.n_uavs)
            costs.append(1.0 / rate)
            ranges[team.name] = {"sensing_range": w.sensing_range, "camera_range": w.camera_range}
            advance(1)
    if len(sizes) > 1:
        figures["cost_per_decision_loglog_slope"] = float(np.polyfit(np.log(sizes), np.log(costs), 1)[0])
    report("core", f"prl bench core: {scenario.name} ({scenario.world.n_uavs} UAVs, {scenario.world.n_targets} "
                   "targets), one core", figures,
           {"scenario": scenario.name, "seconds": seconds, "batch": batch, "scaled_ranges": ranges})
    return figures
