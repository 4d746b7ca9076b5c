"""`prl sweep`: Table 1 measurements over a grid of scenario fields, on local worker processes or a Dask cluster.

Each cell of the grid (the product of the `--grid` lists) is one Table 1 measurement: the before-learning column
and one column per lambda, `runs` runs each, computed by `prl experiment table1`'s own task (`run_task`). The unit
of work is a batch of runs of one column of one cell; run i of every cell is seeded `run.seed + i`, so results
do not depend on the backend, the worker count or the batching. Every finished cell is written at once (one file
per cell, atomically) under `cells/`, keyed by its grid values; it records the resolved scenario's fingerprint,
so a rerun skips finished cells, and a folder whose cell of the same values was made from another scenario, other
lambdas or another run count is refused (exit 2, naming the cell and what differs).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from common.config import Scenario, apply_overrides, parse_override, resolve_field, scenario_differences
from common.errors import PrlError, ScenarioError
from prl.experiments.table1 import Task, column_key, run_task, table_rows
from prl.experiments.workers import Backend, run_pool

BATCH_RUNS = 15             # runs per unit of work (the model batches them)


class SweepMismatchError(PrlError):
    """The output folder holds a cell of the same grid values made from something else."""


@dataclass(frozen=True)
class Cell:
    values: tuple[tuple[str, Any], ...]      # (section.field, value) in grid order
    scenario: Scenario

    @property
    def label(self) -> str:
        return ", ".join(f"{field}={value}" for field, value in self.values)

    @property
    def key(self) -> str:
        text = json.dumps([[f, v] for f, v in self.values], sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def parse_grid(specs: list[str]) -> list[tuple[str, list[Any]]]:
    """`FIELD=V1,V2,...` specs as (section.field, values); each value read as TOML, else as a string."""
    grid: list[tuple[str, list[Any]]] = []
    for spec in specs:
        name, sep, raw = spec.partition("=")
        if not sep or not raw.strip():
            raise ScenarioError(f"--grid {spec}: expected FIELD=V1,V2,...")
        field = resolve_field(name.strip())
        if field in (f for f, _ in grid):
            raise ScenarioError(f"--grid {spec}: {field} is in the grid twice")
        grid.append((field, [parse_override(f"{field}={v.strip()}")[1] for v in raw.split(",")]))
    return grid


def plan_cells(base: Scenario, grid: list[tuple[str, list[Any]]]) -> list[Cell]:
    """Every cell of the grid, each value checked against its field before anything runs."""
    cells = []
    for combo in itertools.product(*(values for _, values in grid)):
        values = tuple((field, value) for (field, _), value in zip(grid, combo))
        try:
            scenario = apply_overrides(base, dict(values))
        except ScenarioError as exc:
            raise ScenarioError(f"cell {', '.join(f'{f}={v}' for f, v in values)}: {exc}") from None
        cells.append(Cell(values, scenario))
    return cells


@dataclass(frozen=True)
class Unit:
    """A batch of runs of one column (lam None: before learning) of one cell."""

    cell: int
    lam: float | None
    seeds: tuple[int, ...]


def units_of(cells: list[Cell], lambdas: list[float], runs: int, batch: int) -> list[Unit]:
    units = []
    for i, cell in enumerate(cells):
        seeds = [cell.scenario.run.seed + r for r in range(runs)]
        for lam in [None, *lambdas]:
            for start in range(0, runs, batch):
                units.append(Unit(i, lam, tuple(seeds[start:start + batch])))
    return units


def compute_unit(scenario: Scenario, unit: Unit) -> np.ndarray:
    """The test reward of each run of a unit (runs in a worker, local or Dask)."""
    r = scenario.run
    return run_task(scenario, Task(unit.lam, list(unit.seeds), r.train_steps, r.test_steps, False)).test_reward


# -- the sweep --------------------------------------------------------------------------------------
@dataclass
class SweepSpec:
    grid: list[tuple[str, list[Any]]]
    lambdas: list[float]
    runs: int
    batch: int = BATCH_RUNS


def cell_record(cell: Cell, spec: SweepSpec, results: dict[str, list[float]], wall_s: float) -> dict[str, Any]:
    """A finished cell's file. `wall_s` runs from the submission of this sweep's work to the cell's last unit
    (units of many cells share the workers, so it is not the cell's own compute time)."""
    return {"values": [[f, v] for f, v in cell.values], "fingerprint": cell.scenario.fingerprint,
            "canonical": cell.scenario.canonical_toml(), "lambdas": spec.lambdas, "runs": spec.runs,
            "results": results, "wall_s": wall_s}


def check_folder(cells: list[Cell], spec: SweepSpec, folder: Path) -> dict[int, dict[str, Any]]:
    """The finished cells the folder holds for this sweep (by cell index); SweepMismatchError for a cell of the
    same values made from another scenario, other lambdas or another run count."""
    done = {}
    for i, cell in enumerate(cells):
        path = folder / f"{cell.key}.json"
        if not path.is_file():
            continue
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise SweepMismatchError(f"{path}: unreadable cell file ({exc}); remove it to recompute the cell") from None
        problems = []
        if record.get("fingerprint") != cell.scenario.fingerprint:
            problems += scenario_differences(cell.scenario, record.get("canonical", ""), "the folder") or [
                "another scenario fingerprint"]
        if record.get("lambdas") != spec.lambdas:
            problems.append(f"lambdas {spec.lambdas} here, {record.get('lambdas')} in the folder")
        if record.get("runs") != spec.runs:
            problems.append(f"runs {spec.runs} here, {record.get('runs')} in the folder")
        if problems:
            raise SweepMismatchError(f"cell {cell.label}: the folder's result ({path}) was made differently: "
                                     + "; ".join(problems) + " (use another --out)")
        done[i] = record
    return done


def _write_atomic(path: Path, data: dict[str, Any]) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    os.replace(tmp, path)


def run_sweep(cells: list[Cell], spec: SweepSpec, out: Path, backend: Backend,
              on_runs: Callable[[int], None] | None = None, say: Callable[[str], None] = print,
              on_cell: Callable[[int, int, str], None] | None = None) -> list[dict[str, Any]]:
    """Compute every cell not yet in `out/cells`, writing each as soon as it is complete; the records of all
    cells in grid order. on_cell(done, total, label) follows the cells as they finish; `backend` is closed at the
    end."""
    folder = out / "cells"
    folder.mkdir(parents=True, exist_ok=True)
    records = check_folder(cells, spec, folder)
    if records:
        say(f"sweep: {len(records)} of {len(cells)} cells already done in {folder}: skipped")
    todo = [u for u in units_of(cells, spec.lambdas, spec.runs, spec.batch) if u.cell not in records]
    pending = {i: sum(1 for u in todo if u.cell == i) for i in range(len(cells)) if i not in records}
    partial: dict[int, dict[str, dict[int, float]]] = {i: {} for i in pending}
    started = {i: time.monotonic() for i in pending}

    def on_result(i: int, rewards: np.ndarray) -> None:
        unit = todo[i]
        column = "before" if unit.lam is None else column_key(unit.lam)
        partial[unit.cell].setdefault(column, {}).update(zip(unit.seeds, rewards.tolist()))
        pending[unit.cell] -= 1
        if pending[unit.cell] == 0:
            cell = cells[unit.cell]
            results = {c: [by_seed[s] for s in sorted(by_seed)] for c, by_seed in partial[unit.cell].items()}
            record = cell_record(cell, spec, results, time.monotonic() - started[unit.cell])
            _write_atomic(folder / f"{cell.key}.json", record)    # a finished cell is on disk at once
            records[unit.cell] = record
            say(f"sweep: cell {len(records)}/{len(cells)} done: {cell.label} ({record['wall_s']:.1f} s)")
            if on_cell:
                on_cell(len(records), len(cells), cell.label)
        if on_runs:
            on_runs(len(unit.seeds))

    try:
        run_pool(compute_unit, [(cells[u.cell].scenario, u) for u in todo], backend, 0, on_result=on_result)
    finally:
        backend.close()
    return [records[i] for i in range(len(cells))]


def default_batch(runs: int, units_wanted: int) -> int:
    """Runs per unit so that there are at least `units_wanted` units per column, at most BATCH_RUNS."""
    return max(1, min(BATCH_RUNS, math.ceil(runs / max(1, units_wanted))))


# -- outputs ----------------------------------------------------------------------------------------
def tidy_rows(records: list[dict[str, Any]], spec: SweepSpec) -> list[dict[str, Any]]:
    """One row per cell and policy: every grid field, the mean and CI, the ratio to before and its CI."""
    rows = []
    for record in records:
        res = record["results"]
        after = {column_key(lam): np.array(res[column_key(lam)]) for lam in spec.lambdas}
        for row in table_rows(np.array(res["before"]), after):
            e, ratio = row["estimate"], row["ratio"]
            rows.append({**{f: v for f, v in record["values"]}, "policy": row["column"], "mean": e.mean,
                         "ci95_low": e.low, "ci95_high": e.high,
                         "ratio": 1.0 if ratio is None else ratio.mean,
                         "ratio_ci95_low": 1.0 if ratio is None else ratio.low,
                         "ratio_ci95_high": 1.0 if ratio is None else ratio.high,
                         "runs": len(res["before"]), "cell_wall_s": record["wall_s"]})
    return rows


def write_outputs(records: list[dict[str, Any]], spec: SweepSpec, base: Scenario, out: Path,
                  elapsed_s: float, backend: str) -> None:
    import csv

    from prl.experiments import plots
    rows = tidy_rows(records, spec)
    fields = [f for f, _ in spec.grid]
    with (out / "sweep.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    data = {"scenario": base.name, "grid": [[f, v] for f, v in spec.grid], "lambdas": spec.lambdas,
            "runs": spec.runs, "elapsed_s": elapsed_s, "backend": backend,
            "cells": [{k: r[k] for k in ("values", "fingerprint", "results", "wall_s")} for r in records]}
    (out / "sweep.json").write_text(json.dumps(data, indent=1) + "\n")
    head = f"| {' | '.join(fields)} | policy | mean [95% CI] | ratio to before [95% CI] |"
    lines = [f"Sweep of `{base.name}` over {', '.join(fields)}: {len(records)} cells, {spec.runs} runs per column, "
             f"{base.run.train_steps} training and {base.run.test_steps} test cycles; {elapsed_s:.0f} s on {backend}.",
             "", head, "|" + "---|" * (len(fields) + 3)]
    for r in rows:
        lines.append(f"| {' | '.join(str(r[f]) for f in fields)} | {r['policy']} | {r['mean']:.3f} "
                     f"[{r['ci95_low']:.3f}, {r['ci95_high']:.3f}] | {r['ratio']:.2f}× [{r['ratio_ci95_low']:.2f}, "
                     f"{r['ratio_ci95_high']:.2f}] |")
    (out / "sweep.md").write_text("\n".join(lines) + "\n")
    if len(fields) == 1:
        plots.plot_sweep_line(rows, fields[0], spec.lambdas, out / "sweep.png", f"{base.name}: ratio to before")
    elif len(fields) == 2:
        plots.plot_sweep_heatmap(rows, fields, spec.lambdas, out / "sweep_heatmap.png",
                                 f"{base.name}: ratio to before")
