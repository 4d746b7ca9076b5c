"""The receive path: a node waiting on its FIFO wakes at once for a message, keeps its deadline without one (a
local ring, never later than RING_CAP_S), and drops bad input there as before; on zenoh and on the in-memory bus."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
import zenoh

from common import keys
from common.inbox import RING_CAP_S
from common.messages import Command, Limits
from common.node import Node
from common.transport import MemoryHub, MemoryTransport
from common.zenoh_session import ZenohTransport

RUN = "r1"


def isolated_session():
    """The transport of a zenoh peer that listens and connects nowhere (scouting off): local puts reach local subscribers only."""
    config = zenoh.Config()
    for key, value in (("mode", "peer"), ("scouting/multicast/enabled", False), ("scouting/gossip/enabled", False),
                       ("listen/endpoints", []), ("connect/endpoints", [])):
        config.insert_json5(key, json.dumps(value))
    return ZenohTransport(zenoh.open(config))


@pytest.fixture(params=["zenoh", "memory"])
def node(request):
    transport = isolated_session() if request.param == "zenoh" else MemoryTransport(MemoryHub())
    node = Node(transport, RUN, "world", 0, Limits(3, 6, 2.0))
    node.subscribe(keys.all_uavs(RUN, "cmd"), Command)
    yield node
    node.close(linger=False)


def command(seq: int) -> bytes:
    return Command(run=RUN, sender="agent-2", step=1, seq=seq, sim_time=1.2, wall_time=time.time(), phase="move",
                   destination=np.array([1.0, 1.0]), aim=-1).encode()


def bounded(call, limit_s: float):
    """`call()` on a thread of its own, so a wait that never returns fails the test instead of hanging it."""
    out: list = []
    worker = threading.Thread(target=lambda: out.append(call()), daemon=True)
    started = time.monotonic()
    worker.start()
    worker.join(limit_s)
    assert out, f"still waiting after {limit_s} s"
    return out[0], time.monotonic() - started


def test_a_waiting_node_wakes_at_once_for_a_message_and_at_its_deadline_without_one(node):
    item, waited = bounded(lambda: node.next(0.1), 2.0)
    assert item is None and 0.09 <= waited < 0.5              # its own deadline
    item, waited = bounded(lambda: node.next(30.0), 2.0)      # a long wait returns by the cap: stops are seen
    assert item is None and waited < RING_CAP_S + 0.3
    pub = node.transport.publisher(keys.cmd(RUN, 2))
    sent_at: list[float] = []

    def send_later() -> None:
        time.sleep(0.05)
        sent_at.append(time.monotonic())
        pub.put(command(0))

    threading.Thread(target=send_later).start()
    item = None
    deadline = time.monotonic() + 5.0
    while item is None and time.monotonic() < deadline:
        item = node.next(5.0)
    assert item is not None and item.message.seq == 0 and item.key == keys.cmd(RUN, 2)
    assert time.monotonic() - sent_at[0] < 0.1               # woken by the message, not by a timer


def test_bad_input_on_a_fifo_is_dropped_and_counted_and_the_rest_delivered_in_order(node):
    pub = node.transport.publisher(keys.cmd(RUN, 2))
    for payload in [command(0), b"\x00junk", command(1), command(2)[:-3], command(3)]:
        pub.put(payload)
    got = []
    while (item := node.next(0.5)) is not None:
        got.append(item.message.seq)
    assert got == [0, 1, 3] and node.dropped == 2 and node.msgs_in == 3


def test_a_closed_inbox_never_blocks(node):
    node.inbox.close()
    item, waited = bounded(lambda: node.next(5.0), 2.0)
    assert item is None and waited < 0.1


def test_a_subscription_that_names_its_expected_keys_still_takes_every_key_and_undeclares_them():
    transport = isolated_session()
    node = Node(transport, RUN, "world", 0, Limits(3, 6, 2.0))
    try:
        node.subscribe(keys.all_uavs(RUN, "cmd"), Command, expected=[keys.cmd(RUN, 1), keys.cmd(RUN, 2)])
        for k, seq in ((2, 0), (3, 1), (1, 2)):      # UAV 3 was not named: it is received all the same
            node.transport.publisher(keys.cmd(RUN, k)).put(
                Command(run=RUN, sender=f"agent-{k}", step=1, seq=seq, sim_time=1.2, wall_time=time.time(),
                        phase="move", destination=np.array([1.0, 1.0]), aim=-1).encode())
        got = []
        while (item := node.next(0.5)) is not None:
            got.append((item.key, item.message.seq))
        assert got == [(keys.cmd(RUN, 2), 0), (keys.cmd(RUN, 3), 1), (keys.cmd(RUN, 1), 2)]
    finally:
        node.close(linger=False)


def test_a_sample_on_a_key_that_is_none_of_ours_is_dropped_and_counted(node):
    """A publisher on prl/r1/uav/abc/cmd matches the wildcard subscription but names no UAV: dropped and counted,
    never handed on (a handler taking its UAV from the key once crashed on it)."""
    node.transport.publisher("prl/r1/uav/abc/cmd").put(command(0))
    deadline = time.monotonic() + 2
    while node.dropped == 0 and time.monotonic() < deadline:
        assert node.next(0.05) is None
    assert node.dropped == 1 and node.msgs_in == 0
