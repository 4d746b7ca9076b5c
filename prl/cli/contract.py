"""`prl messages`: the wire contract as the code declares it — every topic of the table in common/keys.py, and
every message type's fields (a bundle's rows' too) with their kind, shape, range, unit and doc from
common/messages.py."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table

from common import keys
from common.messages import MESSAGE_TYPES, Message, Spec

SHAPE_LETTERS = {"N": "N (UAVs)", "T": "T (targets)", "n": "n <= N", "t": "t <= T", "p": "p <= N * T"}
KIND_WORDS = {"rows": "rows, UAV ids strictly increasing"}


def describe(spec: Spec) -> tuple[str, str, str]:
    """(kind, shape, range) of a field in words."""
    shape = " x ".join(SHAPE_LETTERS.get(d, str(d)) if isinstance(d, str) else str(d) for d in spec.shape) or "scalar"
    if spec.choices:
        bounds = " | ".join(spec.choices)
    elif spec.lo is None and spec.hi is None:
        bounds = "finite" if spec.kind == "float" else ""
    else:
        names = {"arena": "arena side", "T-1": "T-1", "N-1": "N-1", "N": "N"}
        lo, hi = (names.get(b, b) if isinstance(b, str) else b for b in (spec.lo, spec.hi))
        bounds = f"[{'' if lo is None else lo}, {'' if hi is None else hi}]"
    return KIND_WORDS.get(spec.kind, spec.kind) + (", ids strictly increasing" if spec.increasing else ""), shape, bounds


def print_contract(console: Console) -> None:
    topics = Table(title="topics (prl/{run}/...)")
    for h in ("key", "message", "publisher", "what"):
        topics.add_column(h)
    for t in keys.TOPICS:
        topics.add_row("/".join(t.pattern), t.message or "-", t.publisher, t.doc)
    console.print(topics)
    groups = [("header of every message", Message.specs())]
    groups += [(f"{cls.TYPE}: {' '.join((cls.__doc__ or '').split())}", cls.own_specs()) for cls in MESSAGE_TYPES]
    for title, specs in groups:
        table = Table(title=title)
        for h in ("field", "kind", "shape", "range", "unit", "what"):
            table.add_column(h)
        for name, spec in specs.items():
            table.add_row(name, *describe(spec), spec.unit, spec.doc)
            for field, row_spec in spec.row:         # a bundle's rows: each row's fields
                table.add_row(f"{name}[].{field}", *describe(row_spec), row_spec.unit, row_spec.doc)
        console.print(table)
