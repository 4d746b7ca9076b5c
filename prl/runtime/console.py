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
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

PLAIN_INTERVAL_S = 5.0

stderr = Console(stderr=True)


class Advance(Protocol):
    def __call__(self, amount: int) -> None: ...

    def describe(self, text: str) -> None:
        """Show `text` as the bar's description from now on (e.g. what is being worked on)."""


class _RichAdvance:
    def __init__(self, progress: Progress, task: TaskID):
        self.progress, self.task = progress, task

    def __call__(self, amount: int) -> None:
        self.progress.advance(self.task, amount)

    def describe(self, text: str) -> None:
        self.progress.update(self.task, description=text)


class _PlainAdvance:
    """Plain lines on a redirected stream: one every PLAIN_INTERVAL_S and one at the end."""

    def __init__(self, total: int, description: str):
        self.total, self.description = total, description
        self.done, self.last = 0, time.monotonic()

    def __call__(self, amount: int) -> None:
        before = self.done
        self.done += amount
        now = time.monotonic()
        finished = self.done >= self.total > before
        if finished or (now - self.last >= PLAIN_INTERVAL_S and self.done < self.total):
            self.last = now
            print(f"{self.description}: {self.done}/{self.total} ({100 * self.done / max(self.total, 1):.0f}%)",
                  file=sys.stderr, flush=True)

    def describe(self, text: str) -> None:
        self.description = text


@contextmanager
def progress_bar(total: int, description: str) -> Iterator[Advance]:
    """Yield a function that advances the display by `amount` of `total` units of work (and can `describe`)."""
    if stderr.is_terminal:
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TimeElapsedColumn(), TimeRemainingColumn())
        with Progress(*columns, console=stderr, transient=False) as progress:
            yield _RichAdvance(progress, progress.add_task(description, total=total))
        return
    yield _PlainAdvance(total, description)
