"""In-process publish/subscribe between producers (solver pool, simulator) and WebSockets.

Topics are strings (`execution:<id>`, `progress:<mission id>`); messages are the wire form
(`models.execution.wire`) of the `models.execution` message models, so what a subscriber gets is
sent as it is. A slow subscriber loses its oldest messages rather than slowing the producer: a
console that lags sees fewer frames.

With several servers on one PostgreSQL database, `relay` is set (`fanout.PgFanout.publish`): what
is published here is also sent to the others, and what they send comes in through `deliver`.
"""

from __future__ import annotations

import asyncio
from collections import defaultdict
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager, suppress
from typing import Any

QUEUE_SIZE = 256


class EventBus:
    def __init__(self) -> None:
        self._subs: dict[str, set[asyncio.Queue[dict[str, Any]]]] = defaultdict(set)
        self._loop: asyncio.AbstractEventLoop | None = None
        # the other servers' share of what is published here (None: this process alone)
        self.relay: Callable[[str, dict[str, Any]], None] | None = None

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        self._loop = loop

    def publish(self, topic: str, message: dict[str, Any]) -> None:
        """Call from the event loop's thread."""
        self.deliver(topic, message)
        if self.relay is not None:
            self.relay(topic, message)

    def deliver(self, topic: str, message: dict[str, Any]) -> None:
        """To this process's subscribers only (what another server published comes in here)."""
        for q in list(self._subs.get(topic, ())):
            if q.full():
                with suppress(asyncio.QueueEmpty):
                    q.get_nowait()
            q.put_nowait(message)

    def publish_threadsafe(self, topic: str, message: dict[str, Any]) -> None:
        """Call from any thread (worker threads, the solver pool's reader)."""
        if self._loop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self.publish, topic, message)

    @asynccontextmanager
    async def subscribe(self, topic: str) -> AsyncIterator[asyncio.Queue[dict[str, Any]]]:
        q: asyncio.Queue[dict[str, Any]] = asyncio.Queue(QUEUE_SIZE)
        self._subs[topic].add(q)
        try:
            yield q
        finally:
            self._subs[topic].discard(q)
            if not self._subs[topic]:
                self._subs.pop(topic, None)
