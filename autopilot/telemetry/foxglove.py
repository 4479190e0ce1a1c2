"""A Foxglove WebSocket server (protocol ``foxglove.websocket.v1``) for the live view.

The subset of the protocol Foxglove needs for a live data source
(https://github.com/foxglove/ws-protocol/blob/main/docs/spec.md):

- on connect the server sends ``serverInfo`` (capability ``time``: the vehicle's clock drives
  the player) and ``advertise`` (every channel of :mod:`autopilot.telemetry.channels`, JSON
  messages with their JSON Schema);
- the client sends ``subscribe`` / ``unsubscribe`` (text frames);
- the server sends each message of a subscribed channel as a binary *message data* frame
  (opcode 0x01, uint32 subscription id, uint64 log time in ns, then the JSON payload; little
  endian) and the vehicle's time as *time* frames (opcode 0x02, uint64 ns).

It runs on its own asyncio loop in a daemon thread, built on the ``websockets`` package.
:meth:`FoxgloveServer.publish` is thread-safe and never blocks: it hands the messages to that loop,
where each client has a bounded queue; a slow client loses messages (counted in ``dropped``)
rather than slowing anyone. Loopback (127.0.0.1) by default; the port may be 0 (any free one,
read ``address`` after ``start``).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import struct
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from websockets.asyncio.server import Server, ServerConnection, serve
from websockets.exceptions import ConnectionClosed
from websockets.typing import Subprotocol

from autopilot.telemetry.channels import (
    CHANNELS,
    JSON_SCHEMA_ENCODING,
    MESSAGE_ENCODING,
    Channel,
    ChannelMessage,
)

log = logging.getLogger(__name__)

SUBPROTOCOL = "foxglove.websocket.v1"
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
OP_MESSAGE_DATA = 0x01
OP_TIME = 0x02
_MESSAGE_HEADER = struct.Struct("<BIQ")
_TIME = struct.Struct("<BQ")
CLIENT_QUEUE = 4096
"""Frames queued per client before new ones are dropped (about 3 s of every channel at 100 Hz)."""


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (or ``:PORT``, ``HOST``) -> (host, port); defaults 127.0.0.1 and 8765."""
    host, sep, port = text.strip().rpartition(":")
    if not sep:
        host, port = port, str(DEFAULT_PORT)
    host = host.strip("[]") or DEFAULT_HOST
    try:
        value = int(port)
    except ValueError as exc:
        raise ValueError(f"foxglove address {text!r}: expected HOST:PORT") from exc
    if not 0 <= value <= 65535:
        raise ValueError(f"foxglove address {text!r}: port out of range")
    return host, value


@dataclass
class _Client:
    conn: ServerConnection
    queue: asyncio.Queue[bytes | str]
    subscriptions: dict[int, int] = field(default_factory=dict)  # subscription id -> channel id


class FoxgloveServer:
    """Serves ``channels`` to Foxglove clients; ``publish`` from any thread."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *,
                 channels: Sequence[Channel] = CHANNELS, name: str = "uuv-autopilot") -> None:
        self.host, self.port, self.name = host, port, name
        self.channels = tuple(channels)
        self._channel_ids = {c.topic: i + 1 for i, c in enumerate(self.channels)}
        self._advertise = json.dumps({"op": "advertise", "channels": [
            {"id": self._channel_ids[c.topic], "topic": c.topic, "encoding": MESSAGE_ENCODING,
             "schemaName": c.schema, "schema": c.schema_bytes().decode(),
             "schemaEncoding": JSON_SCHEMA_ENCODING} for c in self.channels]})
        self._clients: list[_Client] = []
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: Server | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._stopped: asyncio.Event | None = None
        self._error: BaseException | None = None
        self.address: tuple[str, int] | None = None
        self.sent = 0
        self.dropped = 0
        self.connections = 0

    # -- lifecycle (caller's thread) -------------------------------------------------------------
    def start(self, timeout: float = 5.0) -> tuple[str, int]:
        """Bind and serve; returns the bound (host, port). OSError if it cannot bind."""
        self._thread = threading.Thread(target=self._main, name="foxglove-ws", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise OSError(f"foxglove server on {self.host}:{self.port} did not start in {timeout} s")
        if self._error is not None:
            raise OSError(f"foxglove server on {self.host}:{self.port}: {self._error}") from self._error
        assert self.address is not None
        return self.address

    def close(self, timeout: float = 5.0) -> None:
        """Close every connection and stop the thread (idempotent)."""
        loop, stopped = self._loop, self._stopped
        if loop is not None and stopped is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(stopped.set)
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    @property
    def clients(self) -> int:
        return len(self._clients)

    # -- publishing (any thread) -----------------------------------------------------------------
    def publish(self, msgs: Sequence[ChannelMessage], time_ns: int | None = None) -> None:
        """Send ``msgs`` to the clients subscribed to their topics, and the vehicle time
        ``time_ns`` (ns) when given; never blocks."""
        loop = self._loop
        if loop is None or not self._clients or loop.is_closed():
            return
        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile
            loop.call_soon_threadsafe(self._dispatch, list(msgs), time_ns)

    # -- the server's loop -----------------------------------------------------------------------
    def _main(self) -> None:
        try:
            asyncio.run(self._serve())
        except BaseException as exc:  # reported by start() if it happens before binding
            self._error = exc
            self._ready.set()
            if not isinstance(exc, OSError):
                log.error("foxglove server stopped: %s", exc)

    async def _serve(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._stopped = asyncio.Event()
        async with serve(self._handle, self.host, self.port, subprotocols=[Subprotocol(SUBPROTOCOL)],
                         compression=None, max_size=1 << 20) as server:
            self._server = server
            sock = next(iter(server.sockets))
            host, port = sock.getsockname()[:2]
            self.address = (str(host), int(port))
            self._ready.set()
            log.debug("foxglove websocket on ws://%s:%d", host, port)
            await self._stopped.wait()
            server.close()
            await server.wait_closed()

    def _dispatch(self, msgs: list[ChannelMessage], time_ns: int | None) -> None:
        for client in list(self._clients):
            if time_ns is not None:
                self._put(client, _TIME.pack(OP_TIME, time_ns))
            if not client.subscriptions:
                continue
            by_channel: dict[int, list[int]] = {}
            for sub, ch in client.subscriptions.items():
                by_channel.setdefault(ch, []).append(sub)
            for m in msgs:
                for sub in by_channel.get(self._channel_ids.get(m.topic, -1), ()):
                    self._put(client, _MESSAGE_HEADER.pack(OP_MESSAGE_DATA, sub, m.time_ns) + m.data)

    def _put(self, client: _Client, frame: bytes | str) -> None:
        try:
            client.queue.put_nowait(frame)
        except asyncio.QueueFull:
            self.dropped += 1

    async def _handle(self, conn: ServerConnection) -> None:
        if conn.subprotocol != SUBPROTOCOL:
            await conn.close(1002, f"expected subprotocol {SUBPROTOCOL}")
            return
        client = _Client(conn, asyncio.Queue(CLIENT_QUEUE))
        self.connections += 1
        await conn.send(json.dumps({"op": "serverInfo", "name": self.name, "capabilities": ["time"],
                                    "supportedEncodings": [], "metadata": {},
                                    "sessionId": str(id(self))}))
        await conn.send(self._advertise)
        self._clients.append(client)
        sender = asyncio.create_task(self._sender(client))
        try:
            async for frame in conn:
                if isinstance(frame, str):
                    self._on_text(client, frame)
        except ConnectionClosed:
            pass
        finally:
            self._clients.remove(client)
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await sender

    async def _sender(self, client: _Client) -> None:
        with contextlib.suppress(ConnectionClosed):
            while True:
                frame = await client.queue.get()
                await client.conn.send(frame)
                self.sent += 1

    def _on_text(self, client: _Client, text: str) -> None:
        try:
            msg: Any = json.loads(text)
            op = msg.get("op")
            if op == "subscribe":
                known = set(self._channel_ids.values())
                for sub in msg.get("subscriptions", []):
                    if int(sub["channelId"]) in known:
                        client.subscriptions[int(sub["id"])] = int(sub["channelId"])
            elif op == "unsubscribe":
                for sub_id in msg.get("subscriptionIds", []):
                    client.subscriptions.pop(int(sub_id), None)
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            log.debug("foxglove client sent a bad request: %s", exc)
