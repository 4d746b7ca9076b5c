"""Why nodes name the keys a wildcard subscription will bring (`Node.subscribe(..., expected=...)`): a zenoh client
routes each sample on a key it has not declared by matching it against every key it knows, so a node that
publishes on N sibling keys (the world on every UAV's sensors, a host on its UAVs' commands) pays O(N) per sample
received. This receiver declares N sibling publishers, optionally the N keys it will receive, and one wildcard
FIFO subscription; it drains BURSTS bursts of N samples and writes its CPU per sample as JSON.

`python -m prl.bench.siblings ENDPOINT PREFIX N BURSTS declared|undeclared OUT.json`
"""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path

import zenoh

from common.zenoh_config import load_config
from common.zenoh_session import declare_blocking_publisher, open_session
from prl.bench.cpu import drain_timed

RECEIVE_TIMEOUT_S = 30.0


def main(endpoint: str, prefix: str, n: int, bursts: int, declared: bool, out: Path) -> int:
    session = open_session(load_config("client", connect=[endpoint]), "siblings", threading.Event())
    siblings = [declare_blocking_publisher(session, f"{prefix}/uav/{k}/cmd") for k in range(n)]
    names = [session.declare_keyexpr(f"{prefix}/uav/{k}/sensors") for k in range(n)] if declared else []
    subscriber = session.declare_subscriber(f"{prefix}/uav/*/sensors", zenoh.handlers.FifoChannel(n * bursts + 16))
    token = session.liveliness().declare_token(f"{prefix}/alive")
    got, cpu = drain_timed(subscriber.handler, n * bursts, RECEIVE_TIMEOUT_S)
    out.write_text(json.dumps({"received": got, "cpu_us_per_sample": 1e6 * cpu / max(1, got - 1),
                               "siblings": len(siblings), "declared": len(names)}))
    token.undeclare()
    subscriber.undeclare()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4]), sys.argv[5] == "declared",
                  Path(sys.argv[6])))
