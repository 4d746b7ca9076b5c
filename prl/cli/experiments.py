"""The in-process experiments: `prl train`, `prl train-policy`, `prl calibrate`, `prl experiment
table1|baselines|calibration` and `prl sweep` (Table 1 over a grid, locally or on a Dask cluster)."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from common.config import load_scenario
from common.errors import ExitCode, ScenarioError
from common.scope import Runner
from prl.cli.args import at_least_one, load, overrides_of, scenario_args, shortcut_args


def add_commands(sub: Any) -> None:
    for add in (add_train, add_train_policy, add_calibrate, add_experiment, add_sweep):
        add(sub)


def add_train(sub: Any) -> None:
    train = sub.add_parser("train", help="one training run, then a greedy test, in-process")
    scenario_args(train)
    shortcut_args(train, "seed", "lam", "steps")
    train.add_argument("--out", help="output folder (default logs/train/SCENARIO-seedN-lambdaL)")
    train.set_defaults(fn=cmd_train)


def cmd_train(args: argparse.Namespace) -> int:
    from prl.experiments.train import run_train
    from prl.runtime.console import progress_bar

    scenario = load(args, Runner.TRAIN)
    r = scenario.run
    out = Path(args.out or f"logs/train/{scenario.name}-seed{r.seed}-lambda{scenario.learning.td_lambda:g}")
    with progress_bar(r.train_steps + r.test_steps, f"train {scenario.name} seed {r.seed}") as advance:
        summary = run_train(scenario, out, advance)
    print(f"average reward: training {summary['avg_reward_train']:.4f}, test {summary['avg_reward_test']:.4f}")
    print(f"wrote {out}/ (summary.json, metrics.csv, checkpoints/, plots)")
    return 0


def add_train_policy(sub: Any) -> None:
    from prl.experiments.training_plan import TrainingPlan

    tp = sub.add_parser("train-policy", help="train the shared linear policy on the vector env (cross-entropy "
                        "method); fly it with --policy agent.linear_policy:LinearPolicy --policy-state FILE")
    scenario_args(tp)
    default = TrainingPlan()
    for name, what in (("generations", "search generations"), ("population", "weight vectors per generation"),
                       ("elite", "best of them the next generation is drawn around"),
                       ("envs", "worlds each weight vector flies, the same for all"),
                       ("cycles", "cycles of each world"), ("search-seed", "the search's own seed")):
        field = name.removeprefix("search-")
        tp.add_argument(f"--{name}", type=int, default=getattr(default, field),
                        help=f"{what} (default {getattr(default, field)})")
    tp.add_argument("--out", help="policy file to write (default logs/train-policy/SCENARIO.policy.json; its "
                    "training curve beside it, .png)")
    tp.set_defaults(fn=cmd_train_policy)


def cmd_train_policy(args: argparse.Namespace) -> int:
    import json

    from prl.experiments.plots import plot_training
    from prl.experiments.train_policy import train_linear
    from prl.experiments.training_plan import TrainingPlan
    from prl.runtime.console import progress_bar

    scenario = load(args, Runner.TRAIN_POLICY)
    plan = TrainingPlan(args.generations, args.population, args.elite, args.envs, args.cycles, args.search_seed)
    plan.check(scenario)
    out = Path(args.out or f"logs/train-policy/{scenario.name}.policy.json")
    with progress_bar(plan.generations, f"train-policy {scenario.name}") as advance:
        def shown(g: int, record: Any) -> None:
            advance(1)
            advance.describe(f"train-policy {scenario.name}: generation {g + 1}, mean {record.mean_reward:.3f}, "
                             f"best {record.best_reward:.3f}")
        policy = train_linear(scenario, plan, shown)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(policy.state(), indent=2) + "\n")
    plot_training(policy.trained["generations"], out.with_suffix(".png"), f"{scenario.name}: shared linear policy")
    last = policy.trained["generations"][-1]
    print(f"trained in {policy.trained['elapsed_s']:.1f} s; last generation: mean {last['mean_reward']:.3f}, elite "
          f"{last['elite_reward']:.3f} reward per UAV-cycle (training worlds)")
    print(f"wrote {out} and {out.with_suffix('.png')}; test it: prl experiment baselines {scenario.name} --trained "
          f"{out}; fly it: prl up {scenario.name} --policy agent.linear_policy:LinearPolicy --policy-state {out}")
    return 0


def add_calibrate(sub: Any) -> None:
    cal = sub.add_parser("calibrate", help="derive the fuzzy labels from random-policy rollouts")
    scenario_args(cal)
    cal.add_argument("--out", help="calibration file to write (default SCENARIO.calibration.json)")
    cal.set_defaults(fn=cmd_calibrate)


def cmd_calibrate(args: argparse.Namespace) -> int:
    from agent.labels import INPUTS
    from prl.experiments.label_calibration import calibrate, calibration_work, save_calibration
    from prl.runtime.console import progress_bar

    overrides = overrides_of(args)
    scenario = load_scenario(args.scenario, overrides)
    m = scenario.model
    (Runner.CALIBRATE if m.calibration_policy == "random" else Runner.CALIBRATE_LEARNED).refuse_ignored(overrides)
    how = "random-policy runs" if m.calibration_policy == "random" else f"runs, {m.calibration_rounds} on-policy rounds"
    with progress_bar(calibration_work(scenario), f"calibrate {scenario.name} ({m.calibration_runs} {how})") as adv:
        result = calibrate(scenario, adv)
    out = Path(args.out or f"{scenario.name}.calibration.json")
    save_calibration(result, scenario, out)
    for policy, names in INPUTS.items():
        labels = getattr(result.labels, policy)
        print(f"{policy} policy ({result.samples[policy]} samples)")
        for i, name in enumerate(names):
            print(f"  {name}: LOW below a = {labels.a[i]:.6g}, HIGH above b = {labels.b[i]:.6g}")
        print("  cumulative firing share: " + ", ".join(
            f"q{r + 1} {100 * s:.1f}%" for r, s in enumerate(result.firing_share[policy])))
    print(f"wrote {out} (point model.calibration_file at it to use it)")
    return 0


def add_experiment(sub: Any) -> None:
    exp = sub.add_parser("experiment", help="the paper's experiments")
    exp_sub = exp.add_subparsers(dest="experiment", required=True)
    for name, what, unit, fn in (
            ("table1", "Table 1: before/after learning for lambda 0, 0.5, 0.9", "column", cmd_table1),
            ("baselines", "the learned teams against random, greedy and oracle teams", "policy", cmd_baselines),
            ("calibration", "the learned teams under each label calibration, against the baselines",
             "arm and lambda", cmd_calibration_study)):
        e = exp_sub.add_parser(name, help=what)
        scenario_args(e)
        e.add_argument("--runs", type=at_least_one, default=30, help=f"runs per {unit} (default 30)")
        shortcut_args(e, "seed", "steps", seed="alias of --set run.seed=N: the first run's seed",
                      steps="alias of --set run.train_steps=N: training cycles per run")
        e.add_argument("--jobs", type=at_least_one, help="local worker processes (default: all cores)")
        e.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask cluster instead of locally"
                       + (" (not for this study: its workers read the calibration files it writes here)"
                          if name == "calibration" else ""))
        e.add_argument("--out", help=f"output folder (default logs/{name}/SCENARIO)")
        if name == "baselines":
            e.add_argument("--trained", action="append", default=[], metavar="FILE", help="a policy file of `prl "
                           "train-policy`, tested beside the others as the row 'linear (FILE's name)' (repeatable)")
        e.set_defaults(fn=fn)


@contextlib.contextmanager
def _on_workers(args: argparse.Namespace, total: Callable[[int], int], description: str
                ) -> Iterator[tuple[Any, Callable[[int, int], None]]]:
    """The workers of --scheduler or --jobs (closed at the end) and a progress bar of total(workers) run-cycles."""
    from prl.experiments.workers import backend_of

    with contextlib.closing(backend_of(args.scheduler, args.jobs)) as backend, \
            _pool_progress(total(backend.workers), description) as on_progress:
        yield backend, on_progress


def cmd_table1(args: argparse.Namespace) -> int:
    from prl.experiments.table1 import timed_table1, total_work

    scenario = load(args, Runner.TABLE1)
    out = Path(args.out or f"logs/table1/{scenario.name}")
    steps = scenario.run.train_steps
    with _on_workers(args, lambda jobs: total_work(scenario, args.runs, steps, jobs), "table1 (run-cycles)") as (
            backend, on_progress):
        _, elapsed = timed_table1(scenario, args.runs, steps, backend, out, on_progress)
        where = backend.describe()
    print((out / "table1.md").read_text())
    print(f"{args.runs} runs x 4 columns in {elapsed:.1f} s on {where}; wrote {out}/")
    return 0


def cmd_baselines(args: argparse.Namespace) -> int:
    from prl.experiments.baselines import load_trained, run_baselines, total_work

    scenario = load(args, Runner.BASELINES)
    trained = {f"linear ({Path(f).name.removesuffix('.json').removesuffix('.policy')})": load_trained(Path(f), scenario)
               for f in args.trained}
    if len(trained) < len(args.trained):
        raise ScenarioError(f"--trained {' '.join(args.trained)}: two files of one name; rename one")
    out = Path(args.out or f"logs/baselines/{scenario.name}")
    with _on_workers(args, lambda _: total_work(scenario, args.runs, len(trained)), "baselines (run-cycles)") as (
            backend, on_progress):
        data = run_baselines(scenario, args.runs, backend, out, on_progress, trained)
        where = backend.describe()
    print((out / "baselines.md").read_text())
    print(f"{args.runs} runs x {len(data['policies'])} policies in {data['elapsed_s']:.1f} s on {where}; wrote {out}/")
    return 0


def cmd_calibration_study(args: argparse.Namespace) -> int:
    from prl.experiments.calibration_study import default_arms, run_calibration_study, total_work

    scenario = load(args, Runner.CALIBRATION_STUDY)
    if args.scheduler:
        raise ScenarioError("--scheduler: `prl experiment calibration` cannot run on Dask: its workers read the "
                            "calibration files it writes on this machine; run it locally (--jobs)")
    out = Path(args.out or f"logs/calibration/{scenario.name}")
    with _on_workers(args, lambda _: total_work(scenario, args.runs, default_arms()),
                     "calibration study (run-cycles)") as (backend, on_progress):
        data = run_calibration_study(scenario, args.runs, backend, out, on_progress=on_progress)
        where = backend.describe()
    print((out / "calibration.md").read_text())
    print(f"{len(data['arms'])} arms x {args.runs} runs in {data['elapsed_s']:.0f} s on {where}; wrote {out}/")
    return 0


@contextlib.contextmanager
def _pool_progress(total: int, description: str) -> Iterator[Callable[[int, int], None]]:
    """A progress bar fed by a worker pool's on_progress(done, total) callback."""
    from prl.runtime.console import progress_bar

    reported = [0]
    with progress_bar(total, description) as advance:
        def on_progress(done: int, _total: int) -> None:
            advance(done - reported[0])
            reported[0] = done
        yield on_progress


def add_sweep(sub: Any) -> None:
    sw = sub.add_parser("sweep", help="Table 1 over a grid of scenario fields, locally or on a Dask cluster")
    scenario_args(sw)
    sw.add_argument("--grid", action="append", required=True, metavar="FIELD=V1,V2,...",
                    help="a scenario field and its values; several --grid make a product")
    sw.add_argument("--lambda", dest="lambdas", default="0,0.5,0.9", help="the lambda columns (default 0,0.5,0.9)")
    sw.add_argument("--runs", type=at_least_one, default=30, help="runs per column and cell (default 30)")
    sw.add_argument("--out", help="output folder (default logs/sweeps/SCENARIO); a rerun skips finished cells")
    sw.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask cluster instead of locally")
    sw.add_argument("--workers", type=at_least_one, help="local worker processes (default: all cores)")
    sw.add_argument("--batch", type=at_least_one, help="runs per unit of work (default 15)")
    sw.set_defaults(fn=cmd_sweep)


def cmd_sweep(args: argparse.Namespace) -> int:
    import time

    from prl.experiments import sweep
    from prl.experiments.workers import backend_of
    from prl.runtime.console import progress_bar, stderr

    base = load(args, Runner.SWEEP)
    grid = sweep.parse_grid(args.grid)
    Runner.SWEEP.refuse_ignored({field: None for field, _ in grid})
    lambdas = _lambdas(args.lambdas)
    cells = sweep.plan_cells(base, grid)          # every value checked before anything runs
    backend = backend_of(args.scheduler, args.workers)
    out = Path(args.out or f"logs/sweeps/{base.name}")
    spec = sweep.SweepSpec(grid, lambdas, args.runs, args.batch or sweep.BATCH_RUNS)
    where = backend.describe()
    stderr.print(f"prl sweep: {len(cells)} cells x {len(lambdas) + 1} columns x {args.runs} runs on {where}; "
                 f"output {out}", soft_wrap=True)
    start = time.perf_counter()
    total = len(cells) * (len(lambdas) + 1) * args.runs
    try:
        with progress_bar(total, f"sweep: cells 0/{len(cells)}") as advance:
            def on_cell(done: int, of: int, label: str) -> None:
                workers = f", {backend.describe()}" if args.scheduler else ""
                advance.describe(f"sweep: cells {done}/{of}, last {label}{workers}")
            records = sweep.run_sweep(cells, spec, out, backend, advance, stderr.print, on_cell)
    except KeyboardInterrupt:
        stderr.print(f"prl sweep: stopped; the finished cells are in {out / 'cells'} and a rerun skips them")
        return ExitCode.INTERRUPTED
    sweep.write_outputs(records, spec, base, out, time.perf_counter() - start, where)
    print((out / "sweep.md").read_text())
    print(f"wrote {out}/ (sweep.md, sweep.csv, sweep.json, plots; cells/)")
    return 0


def _lambdas(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ScenarioError(f"--lambda {text}: expected numbers such as 0,0.5,0.9") from None
    bad = [v for v in values if not 0.0 <= v <= 1.0]
    if bad or len(set(values)) != len(values):
        raise ScenarioError(f"--lambda {text}: each lambda must be in [0, 1], each once")
    return values
