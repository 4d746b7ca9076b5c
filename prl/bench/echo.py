"""A zenoh echo process for the round-trip benchmark: every sample on `{prefix}/ping` comes back on `{prefix}/pong`."""

from __future__ import annotations

import sys
import threading

import zenoh

from common.bus import load_config, open_session
from prl.lifecycle import stop_on_signals


def main(endpoint: str, prefix: str, stop: threading.Event) -> int:
    session = open_session(load_config("client", connect=[endpoint]), "echo", stop)
    pub = session.declare_publisher(f"{prefix}/pong", congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    sub = session.declare_subscriber(f"{prefix}/ping", lambda sample: pub.put(sample.payload))
    print("READY", flush=True)
    try:
        stop.wait(600)
    finally:
        sub.undeclare()
        pub.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], stop_on_signals()))
