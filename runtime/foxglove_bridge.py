"""A Foxglove WebSocket server (foxglove-sdk) that shows a vehicle's Zenoh topics live.

Every topic is advertised up front, on loopback, as a ``json`` channel whose schema is the
topic's JSON Schema under its type name (``auv.NavState``, ``foxglove.SceneUpdate``, ...), so
Foxglove's panels treat the foxglove.* types as its own. Channel names are the MCAP topics
(``nav/state``), so one layout serves both a live view and a recorded file. A message's
Foxglove log time is its stamp, so plots line up with those of the file.

In ``hil up`` the bridge is a Zenoh subscriber inside the orchestrator process rather than a
process of its own: its callback only hands the received bytes to the SDK (which queues them
per client in Rust and drops the oldest when a client is slow), so it costs the clock loop
little, needs no extra session or router hop, and starts and stops with the run.
"""

from __future__ import annotations

from collections.abc import Mapping

import foxglove
import zenoh

from runtime import keys
from runtime.codec import parse_attachment, peek_header

DEFAULT_PORT = 8765
BACKLOG = 65536
"""Messages buffered per client before the oldest are dropped (a lockstep run is fast)."""


class FoxgloveBridge:
    """One server, one channel per topic; ``publish`` is safe from Zenoh callback threads."""

    def __init__(
        self,
        schemas: Mapping[str, tuple[str, bytes]],
        port: int = DEFAULT_PORT,
        host: str = "127.0.0.1",
        name: str = "auv-hil",
    ) -> None:
        self.context = foxglove.Context()
        self.channels: dict[str, foxglove.Channel] = {}
        for topic, (type_name, schema) in sorted(schemas.items()):
            self.channels[topic] = foxglove.Channel(
                topic,
                schema=foxglove.Schema(name=type_name, encoding="jsonschema", data=schema),
                message_encoding="json",
                context=self.context,
            )
        self.server = foxglove.start_server(
            name=name,
            host=host,
            port=port,
            context=self.context,
            message_backlog_size=BACKLOG,
        )
        self.port = self.server.port
        self.dropped = 0
        self._vehicle = ""
        self._subscriber: zenoh.Subscriber | None = None

    def publish(self, topic: str, data: bytes, stamp_ns: int | None) -> None:
        """Send one JSON payload on ``topic`` (unknown topics are counted and dropped)."""
        channel = self.channels.get(topic)
        if channel is None:
            self.dropped += 1
            return
        channel.log(data, log_time=stamp_ns)

    def attach(self, session: zenoh.Session, vehicle: str) -> None:
        """Forward every data topic of ``vehicle`` seen on ``session``."""
        prefix = len(keys.data(vehicle, ""))
        self._vehicle = vehicle

        def on_sample(sample: zenoh.Sample) -> None:
            extra = sample.attachment
            data = sample.payload.to_bytes()
            header = parse_attachment(extra.to_bytes() if extra is not None else None)
            header = header or peek_header(data)
            self.publish(str(sample.key_expr)[prefix:], data, header[0] if header else None)

        self._subscriber = session.declare_subscriber(keys.all_data(vehicle), on_sample)

    def close(self) -> None:
        """Stop forwarding and stop the server."""
        if self._subscriber is not None:
            self._subscriber.undeclare()
            self._subscriber = None
        self.server.stop()


def stack_schemas(types: Mapping[str, str], registry: object) -> dict[str, tuple[str, bytes]]:
    """Topic -> (type, schema text) for ``types`` (topic -> type name) from a codec Registry."""
    out = {}
    for topic, type_name in types.items():
        kind = registry.get(type_name)  # type: ignore[attr-defined]
        out[topic] = (type_name, kind.schema_text)
    return out
