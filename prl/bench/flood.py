"""A bounded flood of valid learning bundles (one row each, as a lone agent 1 sends them) for the recorder
benchmark: COUNT messages as fast as BLOCK congestion control lets them go, then final stats."""

from __future__ import annotations

import sys
import threading

from common import keys
from common.config import load_scenario
from common.messages import LearningBundle, Limits
from common.node import Node
from common.zenoh_config import load_config
from common.zenoh_session import ZenohTransport, open_session


def main(endpoint: str, run: str, count: int) -> int:
    scenario = load_scenario()
    session = open_session(load_config("client", connect=[endpoint]), "flood", threading.Event())
    node = Node(ZenohTransport(session), run, "agent", 1, Limits.of(scenario))
    q = [1.0, 2.0, 3.0, 4.0]
    key, row = keys.learning(run, 1), LearningBundle.row(1, ("train", 1.5, 0.5, q, q, 0.1, -0.1))
    for i in range(count):
        node.publish_plain(key, LearningBundle, i, i * 1.2, {"rows": [row]})
    node.publish_stats("done", count, count * 1.2, 0.0, 0.0)
    print("SENT", count, flush=True)
    node.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], int(sys.argv[3])))
