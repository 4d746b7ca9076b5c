"""A bounded flood of valid Learning messages for the recorder benchmark: COUNT messages as fast as
BLOCK congestion control lets them go, round-robin over the UAVs' learning keys, then final stats."""

from __future__ import annotations

import sys
import threading

import numpy as np

from common import keys
from common.config import load_scenario
from common.messages import Learning, Limits
from common.node import Node
from common.zenoh_config import load_config
from common.zenoh_session import ZenohTransport, open_session


def main(endpoint: str, run: str, count: int) -> int:
    scenario = load_scenario()
    session = open_session(load_config("client", connect=[endpoint]), "flood", threading.Event())
    node = Node(ZenohTransport(session), run, "agent", 1, Limits.of(scenario))
    q = np.array([1.0, 2.0, 3.0, 4.0])
    key = keys.learning(run, 1)
    for i in range(count):
        node.publish(key, Learning, i, i * 1.2, mode="train", reward=1.5, epsilon=0.5, q_sensor=q, q_motion=q,
                     td_sensor=0.1, td_motion=-0.1)
    node.publish_stats("done", count, count * 1.2, 0.0, 0.0)
    print("SENT", count, flush=True)
    node.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], int(sys.argv[3])))
