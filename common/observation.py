"""What a UAV senses in one phase of a cycle, batched over UAVs (leading axis A).

This is exactly what the world's sensor message carries to one agent; the in-process runner
stacks the observations of many UAVs (of many runs) along the leading axis. A UAV senses the
targets and peers within the scenario's `sensing_range` (all of them when it is unlimited), so
each row lists them in slots: `*_ids` gives the index (id - 1) of what is in a slot, -1 an empty
slot. Rows are padded to the widest UAV; an empty slot contributes exactly nothing, wherever it is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import chain

import numpy as np

MOVE, ALIGN = "move", "align"
EMPTY = -1


@dataclass(frozen=True)
class Observation:
    """One phase's sensing of A UAVs: M peer slots and K target slots per UAV."""

    phase: str
    step: int                 # cycle index t (0-based)
    episode: np.ndarray       # (A,) re-randomisation count; a change resets the TD traces
    own_pos: np.ndarray       # (A, 2) GPS position of the sensing UAV
    uav_ids: np.ndarray       # (A, M) index of the peer in each slot, EMPTY if none (never the UAV itself)
    uav_pos: np.ndarray       # (A, M, 2) peer positions (any finite value in an empty slot)
    target_ids: np.ndarray    # (A, K) index of the target in each slot, EMPTY if none
    target_pos: np.ndarray    # (A, K, 2) target positions
    target_values: np.ndarray  # (A, K) target values (the camera's colour segmentation), 0 in an empty slot

    @property
    def size(self) -> int:
        return self.own_pos.shape[0]

    @property
    def uav_seen(self) -> np.ndarray:
        """(A, M) the slot holds a sensed peer."""
        return self.uav_ids != EMPTY

    @property
    def target_seen(self) -> np.ndarray:
        """(A, K) the slot holds a sensed target."""
        return self.target_ids != EMPTY


def slot_counts(target_ids: np.ndarray, announced: np.ndarray) -> np.ndarray:
    """Per target slot (A, K), how many heard peers announce its target, from the counts by target index (A, T)."""
    counts = np.take_along_axis(announced, np.maximum(target_ids, 0), axis=1)
    return np.where(target_ids != EMPTY, counts, 0)


def single(phase: str, step: int, episode: int, own_pos: np.ndarray, uav_ids: np.ndarray, uav_pos: np.ndarray,
           target_ids: np.ndarray, target_pos: np.ndarray, target_values: np.ndarray) -> Observation:
    """One UAV's observation (A = 1) from its sensed lists; an empty list becomes one empty slot."""
    uav_ids, uav_pos = _at_least_one(uav_ids, uav_pos, own_pos)
    target_ids, target_pos, target_values = _at_least_one(target_ids, target_pos, own_pos, target_values)
    return Observation(phase, step, np.array([episode]), own_pos[None], uav_ids[None], uav_pos[None],
                       target_ids[None], target_pos[None], target_values[None])


def sensed(phase: str, step: int, episode: np.ndarray, own_pos: np.ndarray, uav_ids: list[Sequence[int]],
           uav_pos: list[Sequence[Sequence[float]]], target_ids: list[Sequence[int]],
           target_pos: list[Sequence[Sequence[float]]], target_values: list[Sequence[float]]) -> Observation:
    """A batch of UAVs' observations from their sensed lists (row a: the a-th list of each): the `single`s of its
    rows padded to the widest with empty slots (at 0) and stacked, bit for bit, in a few array calls for the whole
    batch instead of a few per UAV."""
    peers, peer_pos = _slots(uav_ids, uav_pos, own_pos)
    targets, at, (values,) = _slots(target_ids, target_pos, own_pos, target_values)
    return Observation(phase, step, episode, own_pos, peers, peer_pos, targets, at, values)


def _slots(ids: list[Sequence[int]], pos: list[Sequence[Sequence[float]]], own_pos: np.ndarray,
           *values: list[Sequence[float]]) -> tuple:
    """Lists per row (lists or arrays) as padded slots: ids (A, W), positions (A, W, 2), values (A, W); W the
    longest list, at least 1. A row's empty list is one empty slot at its own position (`single`); padding slots are
    at 0. Flattened in C (chain, fromiter): no array is built per row."""
    lengths = np.fromiter(map(len, ids), dtype=np.int64, count=len(ids))
    rows, total = len(ids), int(lengths.sum())
    width = max(1, int(lengths.max(initial=0)))
    filled = np.repeat(np.arange(rows), lengths)
    col = np.arange(total) - np.repeat(np.cumsum(lengths) - lengths, lengths)
    out_ids = np.full((rows, width), EMPTY, dtype=np.int64)
    out_pos = np.zeros((rows, width, 2))
    out_values = [np.zeros((rows, width)) for _ in values]
    if total:
        out_ids[filled, col] = np.fromiter(chain.from_iterable(ids), dtype=np.int64, count=total)
        out_pos[filled, col] = np.fromiter(chain.from_iterable(chain.from_iterable(pos)), dtype=np.float64,
                                           count=2 * total).reshape(total, 2)
        for out, given in zip(out_values, values):
            out[filled, col] = np.fromiter(chain.from_iterable(given), dtype=np.float64, count=total)
    empty = lengths == 0
    out_pos[empty, 0] = own_pos[empty]
    return (out_ids, out_pos, out_values) if values else (out_ids, out_pos)


def _at_least_one(ids: np.ndarray, pos: np.ndarray, own_pos: np.ndarray, *values: np.ndarray) -> tuple[np.ndarray, ...]:
    if len(ids):
        return (ids, pos, *values)
    return (np.array([EMPTY]), own_pos[None].copy(), *(np.zeros(1) for _ in values))


def by_index(held: np.ndarray, ids: np.ndarray, width: int) -> np.ndarray:
    """Slot flags (A, K) as flags by index (A, width): row a, column ids[a, k] is set where held[a, k] is
    (held slots are never empty)."""
    out = np.zeros((held.shape[0], width), dtype=bool)
    rows = np.nonzero(held)
    out[rows[0], ids[rows]] = True
    return out
