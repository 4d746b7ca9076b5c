"""The peers' beacons an agent process's UAVs have heard, and the peer counts M_n they give each of them.

A beacon is decoded once per process and kept once per peer and cycle; what each hosted UAV heard is the cycle of
the last beacon that reached it from each peer (its own link model decides, so UAVs of one process may hear
different beacons, exactly as separate processes would).
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from common.observation import EMPTY

KEEP_CYCLES = 8       # beacons kept per peer (a UAV counts a beacon at most a couple of cycles old)
Beacon = Any
"""A peer's checked Beacon as a host receives it: a row of a BeaconBundle (fields as lists, `step` set)."""


class BeaconBook:
    """For A hosted UAVs of an n-UAV team: `heard` (A, n + 1), the cycle of the last beacon each has heard from
    each peer k (column k; -1: none), and the beacons themselves."""

    def __init__(self, hosted: int, n: int):
        self.heard = np.full((hosted, n + 1), -1, dtype=np.int64)
        self.heard_max = np.full(n + 1, -1, dtype=np.int64)    # per peer, the latest cycle any hosted UAV heard
        self.version = 0                      # counts changes of `heard` (a clock re-checks only after one)
        self._kept: dict[int, dict[int, Beacon]] = {}

    def keep(self, k: int, msg: Beacon) -> None:
        """Keep peer k's beacon (replacing one of the same cycle) and forget its beacons more than KEEP_CYCLES
        older. Beacons of later cycles stay: after the world went back (a restart), they are sent again and replaced
        before anything counts them (counting needs a UAV to have heard that cycle's beacon since)."""
        by_step = self._kept.setdefault(k, {})
        by_step[msg.step] = msg
        for step in [s for s in by_step if s < msg.step - KEEP_CYCLES]:
            del by_step[step]

    def hear(self, rows: slice | int, k: int | list[int], step: int) -> None:
        """The hosted UAVs `rows` heard the beacons of cycle `step` of peer k, or of each peer of a list (kept
        before)."""
        self.heard[rows, k] = step
        self.heard_max[k] = np.maximum(self.heard_max[k], step)
        self.version += 1

    def forget(self, row: int) -> None:
        self.heard[row] = -1
        self.version += 1

    def announced(self, rows: np.ndarray, counted: np.ndarray, own_pos: np.ndarray, comm_range: float,
                  target_ids: np.ndarray) -> np.ndarray:
        """(G, K) how many of the beacons each hosted UAV of `rows` heard announce the target in each of its slots
        `target_ids` (G, K; EMPTY: no target, count 0): those of the peers `counted` (G, n + 1) marks, within
        `comm_range` of its location `own_pos` (G, 2).

        Counted per cycle of the beacons: the counts of every beacon some UAV of `rows` counts, less, for each UAV,
        those of the beacons it does not count (usually only its own), so a host of A UAVs in a team of N does
        O(A N) array work in C and O(A + N) in Python per cycle, and nothing of size A x T. A lone UAV's few beacons
        are counted one by one (`_announced_alone`: the same counts without the array calls, which cost a lone agent
        more than its beacons do)."""
        slots = np.maximum(target_ids, 0)
        if len(rows) == 1:
            alone = self._announced_alone(int(rows[0]), counted[0], own_pos[0], comm_range)
            return np.where(target_ids != EMPTY, [[alone.get(t, 0) for t in slots[0].tolist()]], 0)
        steps = self.heard[rows]
        values = steps[counted]
        lo, hi = (int(values.min()), int(values.max())) if values.size else (0, -1)
        cycles = [lo] if lo == hi else (np.flatnonzero(np.bincount(values - lo)) + lo).tolist()  # distinct, O(A N)
        every = np.zeros(int(slots.max(initial=0)) + 1, dtype=np.int64)     # by target, over the beacons counted
        counts = np.zeros(target_ids.shape, dtype=np.int64)
        kept = self._kept
        for step in cycles:
            chosen = counted if len(cycles) == 1 else counted & (steps == step)
            peers = [k for k in np.flatnonzero(chosen.any(axis=0)).tolist() if step in kept.get(k, ())]
            if not peers:
                continue
            beacons = [kept[k][step] for k in peers]
            hears = chosen[:, peers]
            if np.isfinite(comm_range):
                pos = np.array([b.pos for b in beacons])
                hears &= np.hypot(pos[None, :, 0] - own_pos[:, None, 0], pos[None, :, 1] - own_pos[:, None, 1]) \
                    <= comm_range
            lengths = np.fromiter((len(b.tracked) for b in beacons), dtype=np.int64, count=len(beacons))
            if not lengths.sum():
                continue
            flat = np.fromiter(itertools.chain.from_iterable(b.tracked for b in beacons), dtype=np.int64,
                               count=int(lengths.sum()))
            heard_by_any = hears.any(axis=0)
            announced = flat[np.repeat(heard_by_any, lengths)]
            every += np.bincount(announced[announced < len(every)], minlength=len(every))
            row, peer = np.divmod(np.flatnonzero(~hears & heard_by_any), len(peers))   # counted by some, not it
            if len(row):
                reps = lengths[peer]
                starts = np.cumsum(lengths) - lengths
                within = np.arange(reps.sum()) - np.repeat(np.cumsum(reps) - reps, reps)
                row, target = np.repeat(row, reps), flat[np.repeat(starts[peer], reps) + within]
                at_row, at_slot = np.nonzero(target_ids[row] == target[:, None])   # ids are unique in a row
                np.subtract.at(counts, (row[at_row], at_slot), 1)
        counts += every[slots]
        return np.where(target_ids != EMPTY, counts, 0)

    def announced_in(self, rows: np.ndarray, own: np.ndarray, step: int, own_pos: np.ndarray, comm_range: float,
                     n_targets: int) -> np.ndarray:
        """(G, n_targets) how many peers' beacons of cycle `step` each hosted UAV of `rows` (UAV ids `own`) has heard
        announce each target, within `comm_range` of its location `own_pos` (G, 2): what it knows of its peers'
        last cycle when it decides."""
        peers = [(k, by_step[step]) for k, by_step in sorted(self._kept.items()) if step in by_step]
        counts = np.zeros((len(rows), n_targets), dtype=np.int64)
        if step < 0 or not peers:
            return counts
        ks = np.array([k for k, _ in peers])
        hears = (self.heard[np.ix_(rows, ks)] >= step) & (ks[None] != own[:, None])
        if np.isfinite(comm_range):
            pos = np.array([b.pos for _, b in peers])
            hears &= np.hypot(pos[None, :, 0] - own_pos[:, None, 0], pos[None, :, 1] - own_pos[:, None, 1]) <= comm_range
        announces = np.zeros((len(peers), n_targets), dtype=np.int64)
        for j, (_, b) in enumerate(peers):
            announces[j, np.asarray(b.tracked, dtype=np.int64)] = 1
        return hears.astype(np.int64) @ announces

    def _announced_alone(self, row: int, counted: np.ndarray, own_pos: np.ndarray, comm_range: float,
                         ) -> dict[int, int]:
        """By target: how many of the beacons row heard from the peers `counted` marks announce it."""
        counts: dict[int, int] = {}
        heard = self.heard[row]
        for k in np.flatnonzero(counted).tolist():
            beacon = self._kept.get(k, {}).get(int(heard[k]))
            if beacon is not None and np.hypot(*(beacon.pos - own_pos)) <= comm_range:
                for t in beacon.tracked:
                    counts[t] = counts.get(t, 0) + 1
        return counts
