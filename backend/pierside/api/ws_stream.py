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
    once_per_seq: bool = False,
) -> None:
    """`first` runs after subscribing, so nothing published in between is missed. `once_per_seq`:
    a numbered message (`seq`) at or below one already sent is not sent again (an execution resumed
    from its snapshot, after a restart or on another server, says its last messages again, the same)."""
    sent_seq = 0
    async with bus.subscribe(topic) as q:

        async def send(m: dict[str, Any]) -> None:
            nonlocal sent_seq
            seq = m.get("seq")
            if once_per_seq and isinstance(seq, int):
                if seq <= sent_seq:
                    return
                sent_seq = seq
            await ws.send_json(m)

        async def pump() -> None:
            for m in await first() if first else ():
                await send(m)
                if last(m):
                    return
            while True:
                m = await q.get()
                await send(m)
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
