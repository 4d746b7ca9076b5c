"""msgspec's validation errors told in our words: which field (with its index), what was expected, what came.

msgspec checks messages (`common.codec`) and scenario sections (`common.config`) against types compiled from
their declarations; its errors read "Expected `float` <= 2.0 - at `$.destination[1]`". `explain` turns one into
the field path, the reason and the value found there, for an error that names all three.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

_AT = re.compile(r"^(?P<reason>.*?)(?: - at `\$(?P<path>[^`]*)`)?$", re.DOTALL)
_STEP = re.compile(r"\.(\w+)|\[(\d+)\]")
_NAMED = re.compile(r"field (\S+)$")
SHORT = 60          # characters of a value shown in an error


@dataclass(frozen=True)
class Refusal:
    """One validation error: the path to the field (names and indexes; empty: the whole map), the reason as
    msgspec states it without its back-ticks (lower-cased first letter), and the value found there."""

    path: tuple[str | int, ...]
    reason: str
    value: Any

    def where(self, prefix: str) -> str:
        """`prefix` and the path: `Command.destination[1]`."""
        return prefix + "".join(f".{s}" if isinstance(s, str) else f"[{s}]" for s in self.path)

    def got(self, choices: tuple[str, ...] = ()) -> str:
        """The reason and the value: `expected float <= 2.0, got 2.5`; `expected int, got float 1.5`; with the
        field's `choices`, `not an allowed value, got 'x' (expected one of a, b)`."""
        among = f" (expected one of {', '.join(choices)})" if choices else ""
        if self.reason.startswith("invalid enum value"):    # msgspec's words for a value not among the choices
            return f"not an allowed value, got {short(self.value)}{among}"
        joint = " " if ", got " in self.reason else ", got "
        return f"{self.reason}{joint}{short(self.value)}{among}"

    @property
    def field(self) -> str | None:
        """The field a whole-map error names (`object missing required field aim`), if any."""
        match = _NAMED.search(self.reason)
        return match.group(1) if match else None


def explain(text: str, data: Any) -> Refusal:
    """The Refusal msgspec's error `text` states about `data`, the decoded input (plain Python values)."""
    match = _AT.match(text)
    reason, path = (match.group("reason"), match.group("path")) if match else (text, None)
    reason = reason.replace("`", "")
    reason = reason[:1].lower() + reason[1:]
    if path is None:
        return Refusal((), reason, data)
    steps: tuple[str | int, ...] = tuple(name if name else int(index) for name, index in _STEP.findall(path))
    return Refusal(steps, reason, _value_at(data, steps))


def _value_at(data: Any, steps: tuple[str | int, ...]) -> Any:
    value = data
    for step in steps:
        try:
            value = value[step]
        except (KeyError, IndexError, TypeError):
            return "?"
    return value


def short(value: Any) -> str:
    try:
        text = repr(value)
    except RecursionError:                                  # a hostile value nested too deep to print
        return "(nested too deep to show)"
    return text if len(text) <= SHORT else text[:SHORT - 3] + "..."
