"""What every node process does the same way: logging to stderr and a stop event set by SIGINT/SIGTERM."""

from __future__ import annotations

import logging
import signal
import sys
import threading


def setup_logging(name: str, level: int = logging.INFO) -> logging.Logger:
    logging.basicConfig(stream=sys.stderr, level=level,
                        format=f"%(asctime)s {name} %(levelname)s %(message)s", datefmt="%H:%M:%S")
    logging.getLogger("zenoh").setLevel(logging.CRITICAL)
    return logging.getLogger(f"prl.{name}")


def stop_on_signals() -> threading.Event:
    """An event set on SIGINT or SIGTERM, so the node's loop ends and closes everything in order."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop
