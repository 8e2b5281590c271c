"""Forward a bus topic to a WebSocket until the client leaves or a message ends the stream."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from typing import Any

from fastapi import WebSocket, WebSocketDisconnect

from .bus import EventBus


async def _drain(ws: WebSocket) -> None:
    # clients send nothing we need; reading is how we learn they left
    try:
        while True:
            msg = await ws.receive()
            if msg.get("type") == "websocket.disconnect":
                return
    except (WebSocketDisconnect, RuntimeError):
        return


async def stream_topic(
    ws: WebSocket,
    bus: EventBus,
    topic: str,
    *,
    first: Callable[[], Awaitable[list[dict[str, Any]]]] | None = None,
    last: Callable[[dict[str, Any]], bool] = lambda m: False,
) -> None:
    """`first` runs after subscribing, so nothing published in between is missed."""
    async with bus.subscribe(topic) as q:

        async def pump() -> None:
            for m in await first() if first else ():
                await ws.send_json(m)
                if last(m):
                    return
            while True:
                m = await q.get()
                await ws.send_json(m)
                if last(m):
                    return

        reader, sender = asyncio.create_task(_drain(ws)), asyncio.create_task(pump())
        try:
            await asyncio.wait({reader, sender}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for t in (reader, sender):
                t.cancel()
            await asyncio.gather(reader, sender, return_exceptions=True)
    if sender.done() and not sender.cancelled() and sender.exception() is None:
        with contextlib.suppress(RuntimeError):
            await ws.close()
