"""Both Foxglove WebSocket subprotocols on one port: ``SubprotocolRelay`` accepts clients that speak
``foxglove.sdk.v1`` (current Foxglove) or ``foxglove.websocket.v1`` (Lichtblick, older Foxglove, the
open-source ws-protocol clients) and relays every frame, unchanged, to and from the foxglove-sdk server, which
listens on a private loopback port and accepts ``foxglove.sdk.v1`` only (foxglove-sdk 0.30 answers any other
subprotocol with HTTP 400).

Frames pass through untouched because the two subprotocols are the same protocol under two names: Foxglove
renamed ``foxglove.websocket.v1`` to ``foxglove.sdk.v1`` without changing a message (Foxglove's stance in
github.com/orgs/foxglove/discussions/1131, as cited by lichtblick-suite/lichtblick PR #819, which added the new
name to Lichtblick's list beside the old one). Each client gets its own upstream connection, so subscriptions,
backlog and message dropping stay the SDK's. The relay runs an asyncio loop (``websockets``) in a daemon thread.
"""

from __future__ import annotations

import asyncio
import threading

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")  # what clients may speak; the SDK speaks the first


class SubprotocolRelay:
    """Serve ``host``:``port`` (0: any free port; ``port`` tells which once started) with both subprotocols,
    relaying to the foxglove-sdk server at ``upstream`` (``ws://127.0.0.1:PORT``). ``start()`` returns when the
    port listens (an OSError, e.g. the port is taken, is raised there); ``stop()`` closes every connection."""

    def __init__(self, upstream: str, host: str = "127.0.0.1", port: int = 0) -> None:
        self.upstream, self.host, self.port = upstream, host, int(port)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="dcukf-live-relay", daemon=True)
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            raise self._error

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        if self._thread is not None:
            self._thread.join(10)
        self._thread = None

    def _run(self) -> None:
        try:
            asyncio.run(self._serve())
        except BaseException as exc:  # reported by start() when it happens before the port listens
            self._error = exc
            self._ready.set()

    async def _serve(self) -> None:
        from websockets.asyncio.server import serve
        from websockets.typing import Subprotocol

        self._loop = asyncio.get_running_loop()
        self._stop = asyncio.Event()
        async with serve(
            self._client,
            self.host,
            self.port,
            subprotocols=[Subprotocol(p) for p in SUBPROTOCOLS],
            max_size=None,
            compression=None,
        ) as server:
            self.port = int(next(iter(server.sockets)).getsockname()[1])
            self._ready.set()
            await self._stop.wait()
            server.close()

    async def _client(self, client) -> None:
        from websockets.asyncio.client import connect
        from websockets.exceptions import ConnectionClosed
        from websockets.typing import Subprotocol

        async with connect(
            self.upstream, subprotocols=[Subprotocol(SUBPROTOCOLS[0])], max_size=None, compression=None
        ) as up:

            async def pump(source, sink) -> None:
                try:
                    async for frame in source:
                        await sink.send(frame)
                except ConnectionClosed:
                    pass

            tasks = [asyncio.create_task(pump(client, up)), asyncio.create_task(pump(up, client))]
            _, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in pending:
                task.cancel()
