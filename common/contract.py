"""The vocabulary of the message contract: a field's spec (kind, shape, range), the run's limits that resolve it,
the schema version and the one error a refused message raises. `common.messages` declares the messages with it;
`common.codec` compiles those declarations into the codec and the JSON schemas."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from common.errors import PrlError

VERSION = 7
READABLE_VERSIONS = (4, 5, 6, 7)   # recordings of these are read (v4's Sensors carried the team as N booleans; v6's
                                   # NodeStats count policy errors; v7 bundles a process's UAV messages)
MAX_MESSAGE_BYTES = 1 << 20
MAX_KEY_LEN = 256               # characters of a string field
MAX_COUNTS = 4096               # keys of a `counts` map


class MessageError(PrlError):
    """A message that is malformed, truncated, of another version or out of range."""


@dataclass(frozen=True)
class Limits:
    """What a run's messages must fit: team size, target count and arena side."""

    n_uavs: int
    n_targets: int
    arena_side: float

    @classmethod
    def of(cls, scenario: Any) -> Limits:
        w = scenario.world
        return cls(w.n_uavs, w.n_targets, w.arena_side)

    def size(self, letter: str) -> int:
        """The size a shape letter stands for: "N" UAVs, "T" targets, "N*T" UAV-target pairs."""
        return {"N": self.n_uavs, "T": self.n_targets, "N*T": self.n_uavs * self.n_targets}[letter]


VARIABLE = {"n": "N", "a": "N", "t": "T", "p": "N*T"}
"""Variable length letters and the fixed size that bounds them."""


@dataclass(frozen=True)
class Spec:
    """How one field is typed, shaped and bounded.

    `shape` entries: an int, "N" (UAVs) or "T" (targets), or a variable length "n" or "a" (at most N), "t" (at
    most T) or "p" (at most N * T: UAV-target pairs) that every field of the message using the same letter must
    share.
    """

    kind: str                       # "int", "float", "bool", "str", "counts" (map str -> int), "rows" (a bundle's)
    shape: tuple[int | str, ...] = ()
    lo: float | str | None = None   # a number, or a name Limits resolves: "arena", "T-1", "N-1"
    hi: float | str | None = None
    choices: tuple[str, ...] = ()
    increasing: bool = False        # a list of ids: strictly increasing (so no id twice)
    row: tuple[tuple[str, Spec], ...] = ()    # kind "rows": each row's fields, `uav` first (ids strictly increasing)
    doc: str = ""
    unit: str = ""

    def bounds(self, limits: Limits) -> tuple[float | None, float | None]:
        resolve = {"arena": limits.arena_side, "T-1": limits.n_targets - 1, "N-1": limits.n_uavs - 1,
                   "N": limits.n_uavs}
        lo = resolve[self.lo] if isinstance(self.lo, str) else self.lo
        hi = resolve[self.hi] if isinstance(self.hi, str) else self.hi
        return lo, hi


INT = Spec("int", lo=0)
POS = Spec("float", (2,), lo=0.0, hi="arena")
FINITE = Spec("float")
NONNEG = Spec("float", lo=0.0)
PHASE = Spec("str", choices=("move", "align"))
MODE = Spec("str", choices=("train", "test"))

VERSION_SPEC = Spec("int", lo=VERSION, hi=VERSION, doc="schema version of the message contract")
UAV = Spec("int", lo=1, hi="N", doc="the UAV the row is about (its id, 1..N)")


def rows_of(fields: dict[str, Spec]) -> Spec:
    """A bundle's rows: one per UAV (at most N, UAV ids strictly increasing), each the UAV's id and `fields`."""
    return Spec("rows", ("n",), row=(("uav", UAV), *fields.items()))


def wire(spec: Spec, doc: str, unit: str = "") -> Any:
    """A message field: its spec (kind, shape, range) with its doc and unit, the one place it is declared."""
    return field(metadata={"spec": replace(spec, doc=doc, unit=unit)})
