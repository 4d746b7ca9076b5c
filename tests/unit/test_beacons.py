"""An agent host's beacon book: the peer counts M_n it gives each hosted UAV are those a lone agent computes from
the beacons it heard itself, whatever each UAV heard (losses, several cycles, radio range)."""

from __future__ import annotations

import numpy as np
import pytest

from agent.beacons import BeaconBook
from common.messages import Beacon
from common.observation import EMPTY


def beacon(k: int, step: int, rng: np.random.Generator, n_targets: int) -> Beacon:
    tracked = np.sort(rng.choice(n_targets, size=rng.integers(0, 4), replace=False))
    return Beacon(run="r", sender=f"agent-{k}", step=step, seq=step, sim_time=0.0, wall_time=0.0,
                  pos=rng.uniform(0, 3, 2), aim=-1, tracked=tracked)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("comm_range", [np.inf, 1.5])
@pytest.mark.parametrize("hosted", [[2, 3, 7, 11], [7]])          # a host, and a lone agent (counted one by one)
def test_counts_equal_each_uav_counting_its_own_beacons(seed, comm_range, hosted):
    rng = np.random.default_rng(seed)
    n, n_targets = 12, 9
    book = BeaconBook(len(hosted), n)
    lone: list[dict[int, Beacon]] = [{} for _ in hosted]          # what each would hold as a lone agent
    for step in range(3):
        for k in range(1, n + 1):
            msg = beacon(k, step, rng, n_targets)
            book.keep(k, msg)
            for i, me in enumerate(hosted):
                if k != me and rng.random() < 0.7:                   # each UAV loses beacons on its own
                    book.hear(i, k, step)
                    lone[i][k] = msg
    rows = np.arange(len(hosted))
    counted = (book.heard >= 1) & (rng.random(book.heard.shape) < 0.8)   # some peers left out, as a clock may
    counted[rows, hosted] = False
    own = rng.uniform(0, 3, (len(hosted), 2))
    every_target = book.announced(rows, counted, own, comm_range, np.tile(np.arange(n_targets), (len(hosted), 1)))
    slots = np.full((len(hosted), 5), EMPTY)             # the targets a UAV senses, ascending, padded
    for i in rows:
        sensed = np.sort(rng.choice(n_targets, size=rng.integers(0, 6), replace=False))
        slots[i, :len(sensed)] = sensed
    in_slots = book.announced(rows, counted, own, comm_range, slots)
    for i in rows:
        expected = np.zeros(n_targets, dtype=np.int64)
        for k, msg in lone[i].items():
            if counted[i, k] and np.hypot(*(msg.pos - own[i])) <= comm_range:
                expected[msg.tracked] += 1
        assert np.array_equal(every_target[i], expected), f"UAV {hosted[i]}"
        assert np.array_equal(in_slots[i], np.where(slots[i] != EMPTY, expected[np.maximum(slots[i], 0)], 0))


def test_a_beacon_sent_again_after_the_world_went_back_is_kept_and_counted():
    """The world restarted from cycle 100 after the team had reached 110: the peers send their beacons of 100 again,
    and those are the ones counted (the first version dropped the oldest cycle kept, i.e. the beacon just received,
    and a killed lockstep world's mission then diverged)."""
    rng = np.random.default_rng(1)
    book = BeaconBook(1, 3)
    for step in range(100, 111):
        book.keep(2, beacon(2, step, rng, 6))
    again = Beacon(run="r", sender="agent-2", step=100, seq=0, sim_time=0.0, wall_time=0.0, pos=np.ones(2), aim=0,
                   tracked=np.array([1, 4]))
    book.forget(0)
    book.keep(2, again)
    book.hear(0, 2, 100)
    counted = book.heard == 100
    counts = book.announced(np.array([0]), counted, np.ones((1, 2)), np.inf, np.array([[0, 1, 2, 3, 4, 5, EMPTY]]))
    assert counts.tolist() == [[0, 1, 0, 0, 1, 0, 0]]
