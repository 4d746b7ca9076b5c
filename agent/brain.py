"""What a host's UAVs decide with, as a strategy: the `Brain` protocol, and what a brain may use of its host.

An agent host (agent/node.py) keeps the loop, the inbox, the beacons, liveliness and stats; its brain makes each
step of a cycle for the hosted UAVs ready together and publishes the result as the host's bundles (a row each). Two brains:
the paper's fuzzy learner with its checkpoints (agent/fuzzy_brain.py) and any policy of the policy interface
(agent/policy_brain.py). A brain decides from the UAVs' own sensor messages and the beacons that reached them.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from agent.beacons import BeaconBook
from common.config import Scenario
from common.messages import Bundle
from common.node import Node
from common.observation import Observation, sensed, single
from common.transport import Publisher

SensorStruct = Any
"""One UAV's checked Sensors as a host receives it: a row of a SensorsBundle (fields as lists, `step` and
`sim_time` set)."""
Batch = list[tuple[int, SensorStruct]]
"""Hosted UAVs (by row) ready for the same step, each with its sensor message: what the host decides together."""


class HostedUav(Protocol):
    """What a brain reads and updates of one hosted UAV."""

    k: int                          # its id
    node: Node                      # its own liveliness token, link model and counters
    checkpoint: Path | None         # where its checkpoint goes (None: none)
    mode: str                       # "train" or "test"
    cycles: int                     # training cycles it finished
    next_step: int                  # the world cycle after the last one it finished
    last_step: int                  # the newest cycle it sensed
    moved_at: int | None            # the cycle whose move it decided and has not closed yet
    reward: float                   # its latest reward


class BrainHost(Protocol):
    """What a brain uses of its host."""

    scenario: Scenario
    log: logging.Logger
    run_id: str
    book: BeaconBook                # peers' beacons: the newest cycle heard of each, per hosted UAV

    @property
    def uavs(self) -> Sequence[HostedUav]: ...

    @property
    def policy_errors(self) -> np.ndarray: ...     # (rows,) decisions each row's policy failed

    def bundles(self, cls: type[Bundle], rows: Sequence[tuple[int, SensorStruct, Sequence[Any]]]
                ) -> list[tuple[Publisher, bytes]]:
        """The host's bundles of `cls` for `rows` ((hosted row, the sensor row it answers, its own values)), for
        `common.node.put_all`."""


class Brain(Protocol):
    """The steps of a cycle for the hosted UAVs of a batch, and what happens between cycles."""

    def enter_mode(self, row: int, mode: str, step: int) -> None:
        """Row `row` starts phase `mode` ("test" after "train") at cycle `step`."""

    def rewind(self, row: int, step: int) -> None:
        """The world went back to cycle `step` (it was restarted): carry on from there as well as the brain can."""

    def decide_move(self, batch: Batch) -> None:
        """Choose and publish each row's move (Command)."""

    def decide_align(self, batch: Batch) -> None:
        """Choose and publish each row's camera target (Command) and its beacon (Beacon)."""

    def finish_cycle(self, batch: Batch, counted: np.ndarray) -> None:
        """Each row's reward from the beacons of the peers `counted` ((len(batch), n + 1) marks), learn from it,
        and update the row's cycles, next_step and reward."""

    def save(self, row: int) -> None:
        """Save row `row`'s checkpoint, if the brain keeps one (called between its cycles)."""


def observations(msgs: list[SensorStruct], phase: str, ks: list[int]) -> Observation:
    """The Observation (A = len(msgs)) that the sensor messages (checked structs: lists) of UAVs `ks` carry, one row
    each (a listing of a UAV itself is ignored)."""
    peer_ids, peer_pos = [m.uav_ids for m in msgs], [m.uav_pos for m in msgs]
    for j, (m, k) in enumerate(zip(msgs, ks)):
        if k - 1 in m.uav_ids:
            kept = [(i, p) for i, p in zip(m.uav_ids, m.uav_pos) if i != k - 1]
            peer_ids[j], peer_pos[j] = [i for i, _ in kept], [p for _, p in kept]
    if len(msgs) == 1:                 # a lone agent: its lists as they are, without the batch's array calls
        m = msgs[0]
        return single(phase, m.step, m.episode, np.array(m.own_pos), np.array(peer_ids[0], dtype=np.int64),
                      np.array(peer_pos[0], dtype=np.float64).reshape(-1, 2), np.array(m.target_ids, dtype=np.int64),
                      np.array(m.target_pos, dtype=np.float64).reshape(-1, 2),
                      np.array(m.target_values, dtype=np.float64))
    return sensed(phase, msgs[0].step, np.array([m.episode for m in msgs]), np.array([m.own_pos for m in msgs]),
                  peer_ids, peer_pos, [m.target_ids for m in msgs], [m.target_pos for m in msgs],
                  [m.target_values for m in msgs])
