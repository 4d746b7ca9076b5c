"""Live view: the recorder's channels served over the Foxglove WebSocket protocol (foxglove-sdk),
bound to 127.0.0.1 unless told otherwise, so Foxglove can watch a running mission."""

from __future__ import annotations

import json
from typing import Any

import foxglove


class LiveView:
    """A Foxglove WebSocket server with one channel per recorded topic."""

    def __init__(self, host: str, port: int):
        self.server = foxglove.start_server(name="prl", host=host, port=port)
        self.channels: dict[str, Any] = {}

    def log(self, topic: str, schema: bytes, content: dict[str, Any], log_time: int) -> None:
        channel = self.channels.get(topic)
        if channel is None:
            channel = foxglove.Channel(topic, schema=json.loads(schema), message_encoding="json")
            self.channels[topic] = channel
        channel.log(content, log_time=log_time)

    def stop(self) -> None:
        self.server.stop()
