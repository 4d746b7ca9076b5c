"""A UAV's learned rule bases on disk: JSON, q-values at full float precision, loadable by an agent."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

from common.errors import CheckpointError

FORMAT = "prl-checkpoint"
VERSION = 1
VECTORS = ("q_motion", "q_sensor", "trace_motion", "trace_sensor")


@dataclass(frozen=True)
class Checkpoint:
    """Everything an agent needs to carry on learning where it stopped."""

    uav: int
    scenario: str
    seed: int
    td_lambda: float
    step: int
    epsilon: float
    q_motion: tuple[float, ...]
    q_sensor: tuple[float, ...]
    trace_motion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    trace_sensor: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)


def checkpoint_name(uav: int) -> str:
    return f"uav-{uav}.ckpt.json"


def save_checkpoint(checkpoint: Checkpoint, path: Path) -> None:
    """Write atomically (temp file, then rename), so a crash never leaves half a checkpoint."""
    path.parent.mkdir(parents=True, exist_ok=True)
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
    try:
        fields = {k: data[k] for k in Checkpoint.__dataclass_fields__ if k in data}
        for name in VECTORS:
            if name in fields:
                fields[name] = tuple(float(x) for x in fields[name])
        ckpt = Checkpoint(**fields)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"{path}: malformed checkpoint: {exc}") from None
    if any(len(getattr(ckpt, name)) != 4 for name in VECTORS):
        raise CheckpointError(f"{path}: q-values and traces must have 4 entries each")
    return ckpt
