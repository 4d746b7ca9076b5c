"""Scenario files (TOML) loaded into frozen dataclasses, with a doc and a valid range for every field.

A scenario has five sections, `[world]`, `[model]`, `[learning]`, `[run]` and `[link]`. Every field has a
default (the paper's setting or our reconstruction of it, see docs/model.md), so a file only needs the
fields it changes. Errors name the file, the field and what is wrong.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
import sys
import tomllib
import types
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from common.errors import MismatchError, ScenarioError
from common.policy_spec import team_policies
from common.validation import explain

BUILTIN_PACKAGE = "common.scenarios"
DEFAULT_SCENARIO = "paper"


def _f(default: Any, doc: str, lo: float | None = None, hi: float | None = None,
       choices: tuple[str, ...] | None = None, lo_open: bool = False) -> Any:
    """A dataclass field with its documentation and valid range kept in metadata."""
    meta = {"doc": doc, "lo": lo, "hi": hi, "choices": choices, "lo_open": lo_open}
    if isinstance(default, (list, tuple)):
        return field(default=tuple(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class WorldConfig:
    """The simulated arena, UAVs, targets and sensors (what Player/Stage simulated in the paper)."""

    arena_side: float = _f(2.0, "side of the square arena, arena units", 0.0, lo_open=True)
    n_uavs: int = _f(3, "number of UAVs (ids 1..n_uavs)", 1, 10_000)
    uav_radius: float = _f(0.05, "UAV radius, arena units (drawing only: UAVs fly over everything)", 0.0)
    uav_values: tuple[float, ...] = _f((), "potential charge of each UAV for x2/s2; empty = 1 for every UAV", 0.0)
    target_values: tuple[float, ...] = _f((3.0, 3.0, 3.0, 1.0, 1.0, 1.0),
                                          "value of each target (blue = 3, red = 1); its length is the target count", 0.0)
    target_radius: float = _f(0.025, "target radius, arena units (drawing only)", 0.0)
    target_speed_per_s: float = _f(0.02 / 1.2, "wandering speed of a target, arena units per simulated second", 0.0)
    target_turn_sd_rad: float = _f(0.5, "standard deviation of a wandering target's heading change per cycle, rad", 0.0)
    flee_distance: float = _f(0.3, "a target flees from the nearest UAV closer than this, arena units (reconstructed)", 0.0)
    flee_speed_per_s: float = _f(0.06 / 1.2, "fleeing speed of a target, arena units per simulated second", 0.0)
    camera_fov_deg: float = _f(60.0, "full opening angle of the pan camera, degrees", 0.0, 360.0, lo_open=True)
    camera_range: float = _f(math.inf, "camera range, arena units; inf = unlimited", 0.0, lo_open=True)
    sensing_range: float = _f(math.inf, "a UAV senses targets and peers within this distance only: the neighbourhood "
                              "of its potentials and its align candidates; inf = the whole arena (the paper)",
                              0.0, lo_open=True)
    step_s: float = _f(1.2, "simulated seconds per decision cycle", 0.0, lo_open=True)
    substeps: int = _f(4, "integration substeps per cycle", 1, 1000)
    rerandomize_s: float = _f(60.0, "all UAVs and targets are re-placed at random every this many simulated seconds", 0.0, lo_open=True)

    @property
    def n_targets(self) -> int:
        return len(self.target_values)

    @property
    def charges(self) -> tuple[float, ...]:
        """Potential charge of every UAV, by index (UAV id - 1)."""
        return self.uav_values or (1.0,) * self.n_uavs

    @property
    def rerandomize_cycles(self) -> int:
        return max(1, round(self.rerandomize_s / self.step_s))

    @property
    def half_fov_rad(self) -> float:
        return math.radians(self.camera_fov_deg) / 2.0


@dataclass(frozen=True)
class ModelConfig:
    """The reconstructed parts of the method: candidate moves, potentials, reward and fuzzy labels."""

    move_step: float = _f(0.1, "radius of the circle of the 8 candidate locations, arena units (reconstructed)", 0.0, lo_open=True)
    d_floor: float = _f(0.05, "distances below this count as this in potentials and reward (reconstructed)", 0.0, lo_open=True)
    reward_exponent: float = _f(1.0, "exponent p of the distance in the reward (reconstructed; 2 is the alternative)", 0.0)
    calibration_file: str = _f("paper.calibration.json",
                               "label breakpoints from `prl calibrate`; relative to the scenario file, then to the built-ins")
    calibration_low_pct: float = _f(10.0, "percentile of a state variable that becomes its LOW breakpoint a", 0.0, 100.0)
    calibration_high_pct: float = _f(90.0, "percentile of a state variable that becomes its HIGH breakpoint b", 0.0, 100.0)
    calibration_runs: int = _f(16, "runs that `prl calibrate` collects state variables from", 1, 10_000)
    calibration_steps: int = _f(500, "cycles per calibration run", 1, 1_000_000)
    calibration_policy: str = _f("random", "whose states `prl calibrate` takes the percentiles of: random (the paper's "
                                 "random-policy rollouts) or learned (then recalibrated on the trained team's own "
                                 "greedy rollouts, `calibration_rounds` times)", choices=("random", "learned"))
    calibration_rounds: int = _f(0, "on-policy rounds of a learned calibration: train run.train_steps cycles with the "
                                 "last labels, recalibrate on the trained team; 0 for a random one", 0, 10)
    sensor_peers: str = _f("potential", "the sensor rule base's second input s2: potential (the paper's UAV potential "
                           "near the target) or announced (our extension: how many peers' last beacons announce the "
                           "target)", choices=("potential", "announced"))


@dataclass(frozen=True)
class LearningConfig:
    """TD(lambda) fuzzy Q-learning of both rule bases (the paper's stated parameters)."""

    alpha: float = _f(0.75, "learning rate of both policies", 0.0, 1.0)
    gamma: float = _f(0.9, "discount factor", 0.0, 1.0)
    td_lambda: float = _f(0.0, "trace decay lambda of TD(lambda)", 0.0, 1.0)
    traces: str = _f("accumulating", "eligibility traces: accumulating (the paper) or replacing (bounded; our deviation)",
                     choices=("accumulating", "replacing"))
    epsilon_start: float = _f(1.0, "initial exploration probability", 0.0, 1.0)
    epsilon_decay: float = _f(0.998, "exploration probability is multiplied by this every cycle", 0.0, 1.0)


@dataclass(frozen=True)
class RunConfig:
    """How long a run lasts, its seed and how the distributed runtime keeps time."""

    seed: int = _f(0, "seed of every random generator of the run", 0, 2**63 - 1)
    train_steps: int = _f(1500, "training cycles", 0, 100_000_000)
    test_steps: int = _f(500, "greedy test cycles after training (learning off, fresh placements)", 0, 100_000_000)
    clock: str = _f("async", "distributed clock: lockstep (deterministic) or async (scaled real time)",
                    choices=("lockstep", "async"))
    time_scale: float = _f(40.0, "async: simulated seconds per wall-clock second", 0.0, lo_open=True)
    lockstep_timeout_s: float = _f(5.0, "lockstep: wall seconds to wait for a live agent's command or beacon "
                                   "before treating it as silent", 0.0, lo_open=True)
    start_timeout_s: float = _f(30.0, "wall seconds the world waits for all agents before it starts without "
                                "the missing ones", 0.0)
    rejoin_wait_s: float = _f(10.0, "lockstep: wall seconds the world waits, before its next cycle, for an agent "
                              "that was lost mid-mission to rejoin (a healed partition, a restarted agent); 0: "
                              "no wait", 0.0)
    world_silence_s: float = _f(60.0, "wall seconds an agent goes on with nothing from its world (no sensors, no "
                                "status; before the start: no answer) before it reports the world lost and exits 5",
                                0.0, lo_open=True)
    checkpoint_every: int = _f(100, "an agent saves its checkpoint every this many cycles (and on exit)", 1, 10**9)
    policies: str = _f("fuzzy", "the policy flying each UAV in the distributed runtime: fuzzy (the paper's learner), "
                       "random, greedy or module:Class, for the whole team or per UAV as IDS=NAME items joined by ';' "
                       "(e.g. 1-2=fuzzy;3=greedy); UAVs not named fly fuzzy")
    deployment: str = _f("", "the fingerprint of the deployment file of a mission across machines (`prl up --deploy` "
                             "sets it on every machine, so a machine started with another file is refused); empty: "
                             "none")


@dataclass(frozen=True)
class LinkConfig:
    """Radio-link impairment between nodes, applied where each node receives (seeded, reproducible)."""

    loss: float = _f(0.0, "probability that any message on a UAV key (sensors, commands, beacons) is lost", 0.0, 1.0)
    beacon_loss: float = _f(0.0, "additional probability that a beacon is lost", 0.0, 1.0)
    delay_s: float = _f(0.0, "delivery delay of every message on a UAV key, wall seconds", 0.0, 60.0)
    jitter_s: float = _f(0.0, "uniform +- jitter on that delay, wall seconds", 0.0, 60.0)
    comm_range: float = _f(math.inf, "beacons are heard only within this distance, arena units; inf = everywhere",
                           0.0, lo_open=True)

    @property
    def impaired(self) -> bool:
        return self.loss > 0 or self.beacon_loss > 0 or self.delay_s > 0 or self.jitter_s > 0

    def beacon_heard_probability(self) -> float:
        return (1.0 - self.loss) * (1.0 - self.beacon_loss)


SECTIONS: dict[str, type] = {
    "world": WorldConfig, "model": ModelConfig, "learning": LearningConfig, "run": RunConfig, "link": LinkConfig,
}


@dataclass(frozen=True)
class Scenario:
    """A whole scenario: where it came from and its four sections."""

    name: str
    source: str
    world: WorldConfig
    model: ModelConfig
    learning: LearningConfig
    run: RunConfig
    link: LinkConfig = LinkConfig()
    text: str = ""

    def replace(self, **overrides: Any) -> Scenario:
        """A copy with `section.field` overrides applied and validated (e.g. `run.seed=3`)."""
        return apply_overrides(self, overrides)

    def resolved_toml(self) -> str:
        """The effective scenario (file plus overrides) as TOML, every field written out (loadable)."""
        sections = {section: dataclasses.asdict(getattr(self, section)) for section in SECTIONS}
        return f"# scenario {self.name} from {self.source}, every field resolved\n\n" + _as_toml(sections)

    def canonical_toml(self) -> str:
        """The scenario's identity as TOML: every resolved field in a fixed order and form, plus the sha256 of
        the calibration file it uses (its contents, not only its name); equal text means an equal mission setup."""
        return self._canonical_toml

    @functools.cached_property
    def _canonical_toml(self) -> str:
        return _as_toml(self._identity())

    @functools.cached_property
    def fingerprint(self) -> str:
        """The identity of the resolved scenario: sha256 of its canonical TOML (16 hex digits)."""
        return hashlib.sha256(self.canonical_toml().encode()).hexdigest()[:16]

    def field_values(self) -> dict[str, Any]:
        """Every field of the identity as `section.field` -> value (`calibration.file_sha256` included)."""
        return {f"{section}.{key}": value for section, fields in self._identity().items()
                for key, value in fields.items()}

    def _identity(self) -> dict[str, dict[str, Any]]:
        sections = {section: dataclasses.asdict(getattr(self, section)) for section in SECTIONS}
        return {**sections, "calibration": {"file_sha256": self._calibration_sha256}}

    @functools.cached_property
    def _calibration_sha256(self) -> str:
        path = self.calibration_path()
        return hashlib.sha256(path.read_bytes()).hexdigest()[:16] if path is not None else "missing"

    def calibration_path(self) -> Path | None:
        """Where the calibration file is: an absolute path, else beside the scenario file, else among the
        built-ins; None if nowhere."""
        name = self.model.calibration_file
        if Path(name).is_absolute():
            return Path(name) if Path(name).is_file() else None
        if self.directory is not None and (self.directory / name).is_file():
            return self.directory / name
        return builtin_path(name)

    @property
    def directory(self) -> Path | None:
        path = Path(self.source)
        return path.parent if path.is_file() else None


def _as_toml(sections: dict[str, dict[str, Any]]) -> str:
    return "\n".join(f"[{section}]\n" + "".join(f"{key} = {toml_value(value)}\n" for key, value in fields.items())
                     for section, fields in sections.items())


def toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return str(value)


def scenario_differences(here: Scenario, there_toml: str, there: str) -> list[str]:
    """Every field whose resolved value differs between `here` and the canonical TOML `there_toml`, as
    "section.field VALUE here, VALUE in THERE" (unparsable text is one difference)."""
    try:
        data = tomllib.loads(there_toml)
        other = {f"{section}.{key}": value for section, fields in data.items() if isinstance(fields, dict)
                 for key, value in fields.items()}
    except tomllib.TOMLDecodeError as exc:
        return [f"the scenario in {there} is not valid TOML ({exc})"]
    mine = here.field_values()
    diffs = []
    for key in {**mine, **other}:                 # every field of either, in declaration order
        a, b = mine.get(key, "(absent)"), other.get(key, "(absent)")
        if toml_value(a) != toml_value(b):
            diffs.append(f"{key} {toml_value(a)} here, {toml_value(b)} in {there}")
    return diffs


def scenario_problems(here: Scenario, fingerprint: str, there_toml: str, there: str) -> list[str]:
    """What differs between `here` and the scenario fingerprinted `fingerprint` (canonical TOML `there_toml`,
    held by `there`): every differing field with both values; empty when they are the same."""
    if fingerprint == here.fingerprint:
        return []
    return scenario_differences(here, there_toml, there) or [
        f"fingerprint {here.fingerprint} here, {fingerprint} in {there}"]


def check_world_info(here: Scenario, info: dict[str, Any], who: str) -> None:
    """Refuse (MismatchError) to join a mission whose world, by its info reply, runs another scenario."""
    check_same_scenario(here, str(info.get("fingerprint")), str(info.get("canonical", "")), "the world", who)


def check_same_scenario(here: Scenario, fingerprint: str, there_toml: str, there: str, who: str) -> None:
    """Refuse to take part (MismatchError naming every differing field with both values) when the scenario
    fingerprinted `fingerprint` (canonical TOML `there_toml`, held by `there`) is not `here`."""
    problems = scenario_problems(here, fingerprint, there_toml, there)
    if problems:
        raise MismatchError(f"{who}: does not run the scenario of {there}: " + "; ".join(problems))


def builtin_names() -> list[str]:
    """Names of the scenarios that ship inside the package."""
    files = resources.files(BUILTIN_PACKAGE).iterdir()
    return sorted(p.name[:-5] for p in files if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    """The TOML text of a built-in scenario."""
    if name not in builtin_names():
        raise ScenarioError(f"{name}: no such built-in scenario (have: {', '.join(builtin_names())})")
    return resources.files(BUILTIN_PACKAGE).joinpath(f"{name}.toml").read_text()


def builtin_path(filename: str) -> Path | None:
    """Path of a data file shipped beside the built-in scenarios, if it exists."""
    entry = resources.files(BUILTIN_PACKAGE).joinpath(filename)
    return Path(str(entry)) if entry.is_file() else None


def load_scenario(spec: str | None = None, overrides: dict[str, Any] | None = None) -> Scenario:
    """Load a scenario from a file path or a built-in name (default: the paper's) and apply overrides."""
    spec = spec or DEFAULT_SCENARIO
    path = Path(spec)
    if path.suffix == ".toml" or path.exists() or "/" in spec:
        if not path.is_file():
            raise ScenarioError(f"{spec}: scenario file not found")
        text, name, source = path.read_text(), path.stem, str(path)
    else:
        text, name, source = builtin_text(spec), spec, f"{spec} (built-in)"
    return load_scenario_text(text, name, source, overrides)


def load_scenario_text(text: str, name: str, source: str, overrides: dict[str, Any] | None = None) -> Scenario:
    """A scenario from TOML text (e.g. one stored in a recording's metadata)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    scenario = _build(data, name, source, text)
    return apply_overrides(scenario, overrides or {})


def parse_override(assignment: str) -> tuple[str, Any]:
    """Parse a `--set section.field=value` assignment; the value is read as TOML, else as a string."""
    key, sep, raw = assignment.partition("=")
    if not sep or not key.strip():
        raise ScenarioError(f"--set {assignment}: expected field=value")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key.strip(), value


def apply_overrides(scenario: Scenario, overrides: dict[str, Any]) -> Scenario:
    """Apply `section.field` (or a unique bare `field`) overrides, validating each."""
    sections = {name: dataclasses.asdict(getattr(scenario, name)) for name in SECTIONS}
    for key, value in overrides.items():
        section, name = _resolve_key(key, scenario.source)
        sections[section][name] = value
    return _build(sections, scenario.name, scenario.source, scenario.text, origin="--set")


def resolve_field(key: str) -> str:
    """The `section.field` a `--set` key names (a bare field name when it is unique); ScenarioError if none."""
    return ".".join(_resolve_key(key, "--set"))


def _resolve_key(key: str, source: str) -> tuple[str, str]:
    if "." in key:
        section, _, name = key.partition(".")
        if section in SECTIONS and name in _field_names(SECTIONS[section]):
            return section, name
        raise ScenarioError(f"{source}: --set {key}: unknown field")
    owners = [s for s, cls in SECTIONS.items() if key in _field_names(cls)]
    if len(owners) != 1:
        raise ScenarioError(f"{source}: --set {key}: unknown field" if not owners
                            else f"{source}: --set {key}: ambiguous, use one of {[f'{o}.{key}' for o in owners]}")
    return owners[0], key


def _field_names(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls)}


def _build(data: dict[str, Any], name: str, source: str, text: str, origin: str = "") -> Scenario:
    where = f"{source}{' ' + origin if origin else ''}"
    unknown = set(data) - set(SECTIONS)
    if unknown:
        raise ScenarioError(f"{where}: unknown section [{sorted(unknown)[0]}] (known: {', '.join(SECTIONS)})")
    built = {}
    for section, cls in SECTIONS.items():
        values = data.get(section, {})
        if not isinstance(values, dict):
            raise ScenarioError(f"{where}: {section}: must be a table [{section}]")
        built[section] = _build_section(cls, values, section, where)
    scenario = Scenario(name=name, source=source, text=text, **built)
    _check_consistency(scenario, where)
    return scenario


def _build_section(cls: type, values: dict[str, Any], section: str, where: str) -> Any:
    """One section checked by msgspec against its declared fields (`_section_type`); errors name the field."""
    try:
        checked = msgspec.convert(values, _section_type(cls), strict=True)
    except msgspec.ValidationError as exc:
        refusal = explain(str(exc), values)
        if not refusal.path:              # an unknown field
            known = ", ".join(f.name for f in dataclasses.fields(cls))
            raise ScenarioError(f"{where}: {section}.{refusal.field}: unknown field (known: {known})") from None
        choices = next((f.metadata["choices"] for f in dataclasses.fields(cls) if (f.name,) == refusal.path), None)
        raise ScenarioError(f"{refusal.where(f'{where}: {section}')}: {refusal.got(choices or ())}") from None
    return cls(**{name: getattr(checked, name) for name in values})


@functools.cache
def _section_type(cls: type) -> type[msgspec.Struct]:
    """A section's fields as a msgspec Struct: each field's type with its range and choices (`_f`), no other."""
    hints = typing.get_type_hints(cls)
    fields = []
    for f in dataclasses.fields(cls):
        meta = f.metadata
        fields.append((f.name, _field_type(hints[f.name], meta["lo"], meta["hi"], meta["lo_open"], meta["choices"]),
                       f.default))
    return msgspec.defstruct(f"{cls.__name__}Fields", fields, forbid_unknown_fields=True)


def _field_type(hint: Any, lo: float | None, hi: float | None, lo_open: bool, choices: tuple[str, ...] | None) -> Any:
    if typing.get_origin(hint) is tuple:
        return types.GenericAlias(tuple, (_field_type(float, lo, hi, lo_open, None), ...))     # tuple[that, ...]
    if hint is str:
        return Literal[choices] if choices else str
    if hint is bool:
        return bool
    bounds: dict[str, Any] = {"gt" if lo_open else "ge": lo} if lo is not None else {}
    if hint is float and lo is None:
        bounds = {"ge": -sys.float_info.max}       # NaN fails every bound; inf needs an open top
    if hi is not None:
        bounds["le"] = hi
    return Annotated[hint, msgspec.Meta(**bounds)]


def _check_consistency(s: Scenario, where: str) -> None:
    if s.world.n_targets < 1:
        raise ScenarioError(f"{where}: world.target_values: needs at least one target")
    if s.world.uav_values and len(s.world.uav_values) != s.world.n_uavs:
        raise ScenarioError(f"{where}: world.uav_values: has {len(s.world.uav_values)} entries, "
                            f"world.n_uavs is {s.world.n_uavs}")
    if s.world.camera_range > s.world.sensing_range:
        raise ScenarioError(f"{where}: world.camera_range: {s.world.camera_range} is beyond world.sensing_range "
                            f"{s.world.sensing_range}; a camera sees only what the UAV senses")
    longest_quiet = 2 * s.run.lockstep_timeout_s + s.run.rejoin_wait_s
    if s.run.world_silence_s <= longest_quiet:
        raise ScenarioError(f"{where}: run.world_silence_s: {s.run.world_silence_s:g} must exceed two lockstep "
                            f"timeouts and the rejoin wait ({longest_quiet:g} s): a lockstep world may keep an "
                            f"agent waiting that long")
    team_policies(s.run.policies, s.world.n_uavs, f"{where}: run.policies")
    if s.model.calibration_low_pct >= s.model.calibration_high_pct:
        raise ScenarioError(f"{where}: model.calibration_low_pct: must be below model.calibration_high_pct")
    if (s.model.calibration_policy == "learned") != (s.model.calibration_rounds > 0):
        raise ScenarioError(f"{where}: model.calibration_rounds: {s.model.calibration_rounds} does not fit "
                            f"model.calibration_policy {s.model.calibration_policy!r} (learned needs at least one "
                            "round, random none)")


def field_docs() -> list[tuple[str, str, Any]]:
    """(section.field, doc, default) for every scenario field, for docs and `prl scenario fields`."""
    rows = []
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            rows.append((f"{section}.{f.name}", f.metadata["doc"], f.default))
    return rows
