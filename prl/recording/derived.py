"""The recording's derived channels: what the recorder writes besides the messages themselves, each one function
registered for the message type it derives from (`@derived(WorldState, "foxglove.SceneUpdate")`).

A derived channel gets the message's key, the decoded message, its log time and the scenario, and returns the
messages to write, each as its topic and content (none: write nothing). Its schema is a JSON schema given at registration, or,
for a `foxglove.*` name, the official Foxglove schema shipped in prl/foxglove_schemas.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from common.config import Scenario
from common.messages import LearningBundle, Message, WorldState
from prl.recording.scene import frame_transform, scene_update

Derive = Callable[[str, Any, int, Scenario], "list[tuple[str, dict[str, Any]]]"]


@dataclass(frozen=True)
class DerivedChannel:
    source: type[Message]
    schema_name: str
    schema: dict[str, Any] | None      # None: the Foxglove schema of that name
    derive: Derive


CHANNELS: list[DerivedChannel] = []


def derived(source: type[Message], schema_name: str, schema: dict[str, Any] | None = None) -> Callable[[Derive], Derive]:
    """Register the decorated function as a derived channel of `source` messages."""
    def register(derive: Derive) -> Derive:
        CHANNELS.append(DerivedChannel(source, schema_name, schema, derive))
        return derive
    return register


def derived_from(message: Message | type[Message]) -> list[DerivedChannel]:
    """The channels derived from a message of this type, or from messages of this class (subclasses included)."""
    cls = message if isinstance(message, type) else type(message)
    found = _BY_TYPE.get(cls)
    if found is None or found[0] != len(CHANNELS):      # a channel registered since: look again
        found = _BY_TYPE[cls] = (len(CHANNELS), [c for c in CHANNELS if issubclass(cls, c.source)])
    return found[1]


_BY_TYPE: dict[type, tuple[int, list[DerivedChannel]]] = {}


def derived_schema(name: str) -> dict[str, Any] | None:
    """The JSON schema a derived channel registered under `name`, or None."""
    return next((c.schema for c in CHANNELS if c.schema_name == name and c.schema is not None), None)


@derived(WorldState, "foxglove.SceneUpdate")
def scene(key: str, msg: WorldState, log_time: int, scenario: Scenario) -> list[tuple[str, dict[str, Any]]]:
    """/scene: the arena, UAVs, camera cones, targets and rays (the paper's Figure 2, live)."""
    return [("/scene", scene_update(msg, scenario, log_time))]


@derived(WorldState, "foxglove.FrameTransform")
def world_frame(key: str, msg: WorldState, log_time: int, scenario: Scenario) -> list[tuple[str, dict[str, Any]]]:
    """/tf: the world -> arena frame."""
    return [("/tf", frame_transform(log_time))]


PLOT_FIELDS = ("reward", "epsilon", *(f"sensor_q{i}" for i in range(1, 5)), *(f"motion_q{i}" for i in range(1, 5)),
               "td_sensor", "td_motion")
PLOT_SCHEMA = {"type": "object", "title": "prl.LearningPlot", "required": ["uav", "step", "mode", *PLOT_FIELDS],
               "properties": {"uav": {"type": "integer"}, "step": {"type": "integer"}, "mode": {"type": "string"},
                              **{f: {"type": "number"} for f in PLOT_FIELDS}}}


@derived(LearningBundle, "prl.LearningPlot", PLOT_SCHEMA)
def learning_plot(key: str, msg: LearningBundle, log_time: int, scenario: Scenario
                  ) -> list[tuple[str, dict[str, Any]]]:
    """/plot/uav/K of a lone agent's Learning: one named field per plotted value (Foxglove plots a JSON array as one
    series). An agent host's UAVs are plotted from its bundle itself, through a message path that picks one row
    (`.rows[:]{uav==K}.reward`, docs/recording.md): a channel per UAV would cost the recorder a write per UAV and
    cycle."""
    if len(msg.rows) != 1:
        return []
    row = msg.rows[0]
    values = {"reward": row.reward, "epsilon": row.epsilon, "td_sensor": row.td_sensor, "td_motion": row.td_motion,
              **{f"sensor_q{i + 1}": float(row.q_sensor[i]) for i in range(4)},
              **{f"motion_q{i + 1}": float(row.q_motion[i]) for i in range(4)}}
    return [(f"/plot/uav/{row.uav}", {"uav": row.uav, "step": msg.step, "mode": row.mode, **values})]
