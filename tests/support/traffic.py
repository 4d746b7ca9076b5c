"""A test's own traffic on a mission's bus: what it hears, decoded, and the hostile messages it puts."""

from __future__ import annotations

import time

from common.messages import MessageError


def collect(session, key_expr, cls, limits, into, lock):
    def on_sample(sample):
        try:
            msg = cls.decode(sample.payload.to_bytes(), limits)
        except MessageError:
            return
        with lock:
            into.append((str(sample.key_expr), msg))
    return session.declare_subscriber(key_expr, on_sample)


def flood(session, world, keys_, payloads, seconds: float, most: int) -> int:
    """Put `payloads` in turn on every key of `keys_` while the world runs: bounded to `seconds` and `most`
    messages. Returns how many were put."""
    sent, deadline = 0, time.monotonic() + seconds
    while world.poll() is None and time.monotonic() < deadline and sent < most:
        for key in keys_:
            session.put(key, payloads[sent % len(payloads)])
            sent += 1
    return sent
