"""Progress display: a rich progress bar on a terminal, plain periodic lines when output is redirected."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Protocol

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

PLAIN_INTERVAL_S = 5.0

stderr = Console(stderr=True)


class Advance(Protocol):
    def __call__(self, amount: int) -> None: ...


@contextmanager
def progress_bar(total: int, description: str) -> Iterator[Advance]:
    """Yield a function that advances the display by `amount` of `total` units of work."""
    if stderr.is_terminal:
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), TimeRemainingColumn())
        with Progress(*columns, console=stderr, transient=False) as progress:
            task = progress.add_task(description, total=total)
            yield lambda amount: progress.advance(task, amount)
        return
    state = {"done": 0, "last": time.monotonic()}

    def advance(amount: int) -> None:
        before = state["done"]
        state["done"] += amount
        now = time.monotonic()
        finished = state["done"] >= total > before
        if finished or (now - state["last"] >= PLAIN_INTERVAL_S and state["done"] < total):
            state["last"] = now
            print(f"{description}: {state['done']}/{total} ({100 * state['done'] / max(total, 1):.0f}%)",
                  file=sys.stderr, flush=True)

    yield advance
