"""A Foxglove WebSocket server that shows a vehicle's Zenoh topics live.

It speaks the Foxglove WebSocket protocol (``foxglove.websocket.v1``, and the same protocol
under the name ``foxglove.sdk.v1`` that newer Foxglove clients offer first): a ``serverInfo``
and an ``advertise`` of every topic on connect, ``subscribe`` / ``unsubscribe`` from the
client, and binary ``messageData`` frames (opcode 1, subscription id, log time, payload).

Every topic is advertised up front, on loopback, as a ``json`` channel whose schema is the
topic's JSON Schema under its type name (``auv.NavState``, ``foxglove.SceneUpdate``, ...), so
Foxglove's panels treat the foxglove.* types as its own. Channel names are the MCAP topics
(``nav/state``), so one layout serves both a live view and a recorded file. A message's
Foxglove log time is its stamp, so plots line up with those of the file.

In ``hil up`` the bridge is a Zenoh subscriber inside the orchestrator process rather than a
process of its own: its callback only hands the bytes to the server's event loop, which queues
them per client and drops (and counts) what a slow client cannot take, so it costs the clock
loop little, needs no extra session or router hop, and starts and stops with the run.
"""

from __future__ import annotations

import asyncio
import json
import logging
import struct
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field

import zenoh
from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed

from runtime import keys
from runtime.codec import parse_attachment, peek_header

DEFAULT_PORT = 8765
BACKLOG = 65536
"""Messages queued per client before newer ones are dropped (a lockstep run is fast)."""
SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
"""The names the protocol goes by; the client's first choice among them is taken."""
MESSAGE_DATA = 0x01

log = logging.getLogger("hil.foxglove")


@dataclass(eq=False)
class _Client:
    """One connected client: its subscriptions (channel id -> subscription id) and queue."""

    connection: ServerConnection
    queue: asyncio.Queue = field(default_factory=lambda: asyncio.Queue(BACKLOG))
    subscriptions: dict[int, int] = field(default_factory=dict)
    dropped: int = 0


class FoxgloveBridge:
    """One server, one channel per topic; ``publish`` is safe from Zenoh callback threads."""

    def __init__(
        self,
        schemas: Mapping[str, tuple[str, bytes]],
        port: int = DEFAULT_PORT,
        host: str = "127.0.0.1",
        name: str = "auv-hil",
    ) -> None:
        self.name = name
        self.channels: dict[str, dict] = {
            topic: {
                "id": cid,
                "topic": topic,
                "encoding": "json",
                "schemaName": type_name,
                "schema": schema.decode(),
                "schemaEncoding": "jsonschema",
            }
            for cid, (topic, (type_name, schema)) in enumerate(sorted(schemas.items()), start=1)
        }
        self.dropped = 0
        self._clients: set[_Client] = set()
        self._subscriber: zenoh.Subscriber | None = None
        self._loop = asyncio.new_event_loop()
        self._server: Server | None = None
        started = threading.Event()
        failure: list[BaseException] = []
        self._thread = threading.Thread(
            target=self._serve, args=(host, port, started, failure), name="foxglove", daemon=True
        )
        self._thread.start()
        started.wait(10.0)
        if failure or self._server is None:
            raise OSError(f"Foxglove server on {host}:{port} did not start: {failure}")
        self.port = self._server.sockets[0].getsockname()[1]

    # --- the event loop thread ---
    def _serve(self, host: str, port: int, started: threading.Event, failure: list) -> None:
        async def start() -> Server:
            return await serve(
                self._session,
                host,
                port,
                subprotocols=SUBPROTOCOLS,
                compression=None,
                max_size=2**20,
            )

        asyncio.set_event_loop(self._loop)
        try:
            self._server = self._loop.run_until_complete(start())
        except OSError as error:
            failure.append(error)
            started.set()
            return
        started.set()
        self._loop.run_forever()

    async def _session(self, connection: ServerConnection) -> None:
        client = _Client(connection)
        await connection.send(json.dumps({
            "op": "serverInfo", "name": self.name, "capabilities": [],
            "supportedEncodings": [], "metadata": {}, "sessionId": str(id(self)),
        }))  # fmt: skip
        await connection.send(
            json.dumps({"op": "advertise", "channels": list(self.channels.values())})
        )
        self._clients.add(client)
        sender = asyncio.ensure_future(self._send(client))
        try:
            async for text in connection:
                self._command(client, text)
        except ConnectionClosed:
            pass
        finally:
            self._clients.discard(client)
            sender.cancel()

    def _command(self, client: _Client, text: str | bytes) -> None:
        """Handle ``subscribe`` / ``unsubscribe``; anything else is logged and ignored."""
        try:
            op = json.loads(text)
            if op["op"] == "subscribe":
                for sub in op["subscriptions"]:
                    client.subscriptions[int(sub["channelId"])] = int(sub["id"])
            elif op["op"] == "unsubscribe":
                gone = {int(i) for i in op["subscriptionIds"]}
                client.subscriptions = {
                    c: s for c, s in client.subscriptions.items() if s not in gone
                }
            else:
                log.info("ignored client operation %r", op["op"])
        except (ValueError, KeyError, TypeError) as error:
            log.warning("ignored a malformed client message: %s", error)

    async def _send(self, client: _Client) -> None:
        while True:
            frame = await client.queue.get()
            try:
                await client.connection.send(frame)
            except ConnectionClosed:
                return

    def _fan_out(self, cid: int, stamp_ns: int, data: bytes) -> None:
        for client in self._clients:
            sub = client.subscriptions.get(cid)
            if sub is None:
                continue
            try:
                client.queue.put_nowait(struct.pack("<BIQ", MESSAGE_DATA, sub, stamp_ns) + data)
            except asyncio.QueueFull:
                client.dropped += 1

    # --- any thread ---
    def publish(self, topic: str, data: bytes, stamp_ns: int | None) -> None:
        """Send one JSON payload on ``topic`` (unknown topics are counted and dropped)."""
        channel = self.channels.get(topic)
        if channel is None:
            self.dropped += 1
            return
        self._loop.call_soon_threadsafe(self._fan_out, channel["id"], stamp_ns or 0, data)

    def attach(self, session: zenoh.Session, vehicle: str) -> None:
        """Forward every data topic of ``vehicle`` seen on ``session``."""
        prefix = len(keys.data(vehicle, ""))

        def on_sample(sample: zenoh.Sample) -> None:
            extra = sample.attachment
            data = sample.payload.to_bytes()
            header = parse_attachment(extra.to_bytes() if extra is not None else None)
            header = header or peek_header(data)
            self.publish(str(sample.key_expr)[prefix:], data, header[0] if header else None)

        self._subscriber = session.declare_subscriber(keys.all_data(vehicle), on_sample)

    def close(self) -> None:
        """Stop forwarding, close every connection and stop the server."""
        if self._subscriber is not None:
            self._subscriber.undeclare()
            self._subscriber = None

        async def shutdown() -> None:
            if self._server is not None:
                self._server.close()
                await self._server.wait_closed()
            self._loop.stop()

        if self._loop.is_running():
            asyncio.run_coroutine_threadsafe(shutdown(), self._loop)
            self._thread.join(timeout=5.0)
        dropped = sum(c.dropped for c in self._clients)
        if dropped:
            log.warning("Foxglove clients too slow: %d messages dropped", dropped)


def stack_schemas(types: Mapping[str, str], registry: object) -> dict[str, tuple[str, bytes]]:
    """Topic -> (type, schema text) for ``types`` (topic -> type name) from a codec Registry."""
    out = {}
    for topic, type_name in types.items():
        kind = registry.get(type_name)  # type: ignore[attr-defined]
        out[topic] = (type_name, kind.schema_text)
    return out
