"""A UAV's learned rule bases on disk: JSON, q-values at full float precision, loadable by an agent.

A checkpoint carries its identity: the UAV, the run, the seed, lambda, the cycle and the fingerprint of the
resolved scenario (with that scenario's canonical TOML, so a mismatch can name the fields that differ).
`check_fits` refuses one that does not belong to the mission loading it. Besides the rule bases it holds
what the next cycle needs to go on exactly as if nothing had stopped: the phase (train or test), the
generator's state, the last reward and each learner's pending decision (its features and episode).
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from common.config import Scenario, scenario_problems
from common.errors import CheckpointError

FORMAT = "prl-checkpoint"
VERSION = 2
VECTORS = ("q_motion", "q_sensor", "trace_motion", "trace_sensor")
PENDING = ("pending_motion", "pending_sensor")     # empty: no decision awaits its update


@dataclass(frozen=True)
class Checkpoint:
    """Everything an agent needs to carry on learning where it stopped, and whose learning it is."""

    uav: int
    run: str
    scenario: str
    fingerprint: str
    scenario_toml: str
    seed: int
    td_lambda: float
    step: int
    epsilon: float
    q_motion: tuple[float, ...]
    q_sensor: tuple[float, ...]
    trace_motion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    trace_sensor: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    mode: str = "train"                 # the phase it was saved in
    next_step: int = -1                 # the world cycle it goes on with (-1: not saved by a running agent)
    rng_state: dict | None = None       # the decision generator's state (of the test phase's one in "test")
    last_reward: float = 0.0
    pending_motion: tuple[float, ...] = ()
    pending_sensor: tuple[float, ...] = ()
    episode_motion: int = -1
    episode_sensor: int = -1
    announced: tuple[int, ...] = ()     # by target: the last beacons heard (model.sensor_peers "announced"), or none

    @classmethod
    def of(cls, scenario: Scenario, uav: int, run: str, step: int, epsilon: float, q_motion: tuple[float, ...],
           q_sensor: tuple[float, ...], trace_motion: tuple[float, ...] = (0.0,) * 4,
           trace_sensor: tuple[float, ...] = (0.0,) * 4, **state: Any) -> Checkpoint:
        """UAV `uav`'s checkpoint in `run` of `scenario`, with the identity taken from them; `state`: the
        fields that carry a cycle on (mode, next_step, rng_state, last_reward, pending_*, episode_*, announced)."""
        return cls(uav=uav, run=run, scenario=scenario.name, fingerprint=scenario.fingerprint,
                   scenario_toml=scenario.canonical_toml(), seed=scenario.run.seed,
                   td_lambda=scenario.learning.td_lambda, step=step, epsilon=epsilon,
                   q_motion=tuple(map(float, q_motion)), q_sensor=tuple(map(float, q_sensor)),
                   trace_motion=tuple(map(float, trace_motion)), trace_sensor=tuple(map(float, trace_sensor)),
                   **state)


def checkpoint_name(uav: int) -> str:
    return f"uav-{uav}.ckpt.json"


def previous_path(path: Path) -> Path:
    """Where `save_checkpoint(..., keep_previous=True)` keeps the checkpoint it replaced."""
    return path.with_name(path.name + ".prev")


def save_checkpoint(checkpoint: Checkpoint, path: Path, keep_previous: bool = False) -> None:
    """Write atomically (temp file, then rename), so a crash never leaves half a checkpoint; with `keep_previous`,
    the one it replaces is kept beside it (previous_path), also atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if keep_previous and path.is_file():
        kept = previous_path(path).with_suffix(".tmp")
        shutil.copyfile(path, kept)
        os.replace(kept, previous_path(path))
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps({"format": FORMAT, "version": VERSION, **asdict(checkpoint)}, indent=2) + "\n")
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> Checkpoint:
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: cannot read checkpoint: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or data.get("version") != VERSION:
        raise CheckpointError(f"{path}: not a {FORMAT} version {VERSION} file")
    unknown = sorted(set(data) - set(Checkpoint.__dataclass_fields__) - {"format", "version"})
    if unknown:
        raise CheckpointError(f"{path}: unknown checkpoint field {', '.join(map(repr, unknown))}")
    try:
        fields = {k: data[k] for k in Checkpoint.__dataclass_fields__ if k in data}
        for name in VECTORS + PENDING:
            if name in fields:
                fields[name] = tuple(float(x) for x in fields[name])
        if "announced" in fields:
            fields["announced"] = tuple(int(x) for x in fields["announced"])
        ckpt = Checkpoint(**fields)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: malformed checkpoint: {exc}") from None
    if any(len(getattr(ckpt, name)) != 4 for name in VECTORS) or any(len(getattr(ckpt, n)) not in (0, 4)
                                                                      for n in PENDING):
        raise CheckpointError(f"{path}: q-values, traces and pending features must have 4 entries each")
    if ckpt.mode not in ("train", "test") or not (ckpt.rng_state is None or isinstance(ckpt.rng_state, dict)):
        raise CheckpointError(f"{path}: malformed checkpoint: mode {ckpt.mode!r}, rng_state {type(ckpt.rng_state)}")
    return ckpt


def check_fits(ckpt: Checkpoint, path: Path, scenario: Scenario, uav: int, run: str) -> None:
    """Refuse (CheckpointError naming every field with both values) a checkpoint of another UAV, run or
    scenario than the one loading it."""
    name = Path(path).name
    problems = [f"{what} {here!r} here, {there!r} in the checkpoint"
                for what, here, there in (("uav", uav, ckpt.uav), ("run", run, ckpt.run))
                if here != there]
    problems += [f"scenario {d}" for d in scenario_problems(scenario, ckpt.fingerprint, ckpt.scenario_toml,
                                                            "the checkpoint")]
    if problems:
        raise CheckpointError(f"{name}: does not fit this mission: " + "; ".join(problems) + f" ({path})")
