"""A zenoh echo process for the benchmarks: every sample on `{prefix}/ping` comes back on `{prefix}/pong`;
samples on `{prefix}/sink` are counted, and a sample on `{prefix}/count` is answered on pong with that count
and this process's CPU seconds so far."""

from __future__ import annotations

import sys
import threading
import time

import zenoh

from common.zenoh_config import load_config
from common.zenoh_session import direct, open_session
from prl.runtime.lifecycle import stop_on_signals


def main(endpoint: str, prefix: str, stop: threading.Event) -> int:
    session = open_session(load_config("client", connect=[endpoint]), "echo", stop)
    pub = session.declare_publisher(f"{prefix}/pong", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    sub = session.declare_subscriber(f"{prefix}/ping", direct(lambda sample: pub.put(sample.payload)))
    received = [0]
    sink = session.declare_subscriber(f"{prefix}/sink", lambda _: received.__setitem__(0, received[0] + 1))
    count = session.declare_subscriber(f"{prefix}/count",
                                       lambda _: pub.put(f"{received[0]} {time.process_time()}".encode()))
    token = session.liveliness().declare_token(f"{prefix}/alive")     # readiness: everything is declared
    try:
        stop.wait(600)
    finally:
        for entity in (token, count, sink, sub, pub):
            entity.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], stop_on_signals()))
