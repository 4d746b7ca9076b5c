"""`prl router`: a zenoh router in its own process (the Python package in router mode, no zenohd).

It listens only on the endpoints given (default tcp/127.0.0.1:7447), connects to other machines'
routers when told, never scouts or gossips, and runs until SIGINT/SIGTERM.
"""

from __future__ import annotations

import logging
import threading
from pathlib import Path

from common.zenoh_config import load_config
from common.zenoh_session import open_session


def main(listen: list[str], connect: list[str], stop: threading.Event, log: logging.Logger, certs: Path | None = None) -> int:
    config = load_config("router", listen=listen, connect=connect, certs=certs)
    session = open_session(config, "router", stop, attempts=1)
    log.info("router listening on %s%s", ", ".join(listen), f", linked to {', '.join(connect)}" if connect else "")
    print(f"READY {' '.join(listen)}", flush=True)
    try:
        while not stop.wait(0.2):
            pass
    finally:
        session.close()
    return 0
