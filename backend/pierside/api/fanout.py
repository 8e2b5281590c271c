"""The event bus across processes: what one server (or worker) publishes reaches every server's
WebSockets, through PostgreSQL's LISTEN/NOTIFY on one channel.

Each process has an origin id; it sends what it publishes locally (`EventBus.relay`) and hands
what others sent to its own bus (`EventBus.deliver`), skipping its own. Messages are sent in
order, batched into one transaction per turn of the sender (NOTIFYs of one transaction are
delivered together, in order). A NOTIFY payload holds less than 8000 bytes: a larger message
(a `done` with a long discrepancy table, the state of many vehicles) goes as numbered base64
pieces in the same transaction and is put together on arrival.

Delivery is as good as the connections: a listener whose connection broke reconnects and misses
what was sent meanwhile (a console re-reads an execution's events over REST; a solve's waiter
also polls the store). The sender drops its oldest messages past SEND_QUEUE rather than grow.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import itertools
import json
import logging
import os
import uuid
from collections import deque
from collections.abc import Callable
from typing import Any

import psycopg

log = logging.getLogger("pierside.fanout")

CHANNEL = "pierside_bus"
MAX_PAYLOAD = 7800  # bytes: PostgreSQL's limit is 8000, less what the wrapper takes
PIECE_CHARS = 6000  # base64 characters of a large message per NOTIFY
SEND_QUEUE = 10_000
RECONNECT_S = 1.0
ASSEMBLY_KEEP = 256  # large messages being put together at once, at most


def new_origin(kind: str) -> str:
    return f"{kind}-{os.uname().nodename}-{os.getpid()}-{uuid.uuid4().hex[:6]}"


def payloads(origin: str, serial: int, topic: str, message: dict[str, Any]) -> list[str]:
    """The NOTIFY payloads of one message: one, or its numbered pieces."""
    whole = json.dumps({"o": origin, "t": topic, "m": message}, separators=(",", ":"), ensure_ascii=False)
    if len(whole.encode()) <= MAX_PAYLOAD:
        return [whole]
    text = base64.b64encode(whole.encode()).decode("ascii")
    pieces = [text[i:i + PIECE_CHARS] for i in range(0, len(text), PIECE_CHARS)]
    return [json.dumps({"o": origin, "s": serial, "i": i, "n": len(pieces), "p": p}, separators=(",", ":"))
            for i, p in enumerate(pieces)]


class Assembler:
    """Puts large messages back together; gives (origin, topic, message) for each whole one."""

    def __init__(self) -> None:
        self._parts: dict[tuple[str, int], list[str | None]] = {}

    def feed(self, payload: str) -> tuple[str, str, dict[str, Any]] | None:
        d = json.loads(payload)
        if "t" in d:
            return d["o"], d["t"], d["m"]
        key = (d["o"], int(d["s"]))
        parts = self._parts.setdefault(key, [None] * int(d["n"]))
        parts[int(d["i"])] = d["p"]
        if any(p is None for p in parts):
            while len(self._parts) > ASSEMBLY_KEEP:  # pieces whose rest never came (a sender died)
                self._parts.pop(next(iter(self._parts)))
            return None
        del self._parts[key]
        whole = json.loads(base64.b64decode("".join(p or "" for p in parts)))
        return whole["o"], whole["t"], whole["m"]


class PgFanout:
    """Sends this process's bus messages to the channel and (with `on_message`) listens to it."""

    def __init__(self, url: str, origin: str,
                 on_message: Callable[[str, dict[str, Any]], None] | None = None) -> None:
        self.url = url
        self.origin = origin
        self.on_message = on_message
        self._out: deque[tuple[str, dict[str, Any]]] = deque(maxlen=SEND_QUEUE)
        self._wake = asyncio.Event()
        self._serial = itertools.count(1)
        self._tasks: list[asyncio.Task[None]] = []
        self._listening = asyncio.Event()
        self._sending = False
        self.sent = 0
        self.received = 0

    async def start(self, timeout_s: float = 10.0) -> None:
        self._tasks.append(asyncio.create_task(self._send_loop(), name="fanout-send"))
        if self.on_message is not None:
            self._tasks.append(asyncio.create_task(self._listen_loop(), name="fanout-listen"))
            # what is published after start() reaches this process: the LISTEN is in place
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._listening.wait(), timeout_s)

    def publish(self, topic: str, message: dict[str, Any]) -> None:
        """From the event loop's thread: queued for the sender."""
        self._out.append((topic, message))
        self._wake.set()

    async def flush(self, timeout_s: float = 5.0) -> None:
        """Wait until what was published so far is sent (or `timeout_s` passed)."""
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while (self._out or self._sending) and loop.time() < end:
            await asyncio.sleep(0.01)

    async def close(self) -> None:
        await self.flush(2.0)
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        self._tasks.clear()

    async def _send_loop(self) -> None:
        conn: psycopg.AsyncConnection | None = None
        while True:
            await self._wake.wait()
            self._wake.clear()
            while self._out:
                batch = [self._out.popleft() for _ in range(min(len(self._out), 200))]
                self._sending = True
                try:
                    if conn is None or conn.closed:
                        conn = await psycopg.AsyncConnection.connect(self.url, autocommit=True,
                                                                     application_name="pierside-fanout")
                    rows = [(CHANNEL, p) for topic, msg in batch
                            for p in payloads(self.origin, next(self._serial), topic, msg)]
                    async with conn.transaction(), conn.cursor() as cur:
                        await cur.executemany("SELECT pg_notify(%s, %s)", rows)
                    self.sent += len(batch)
                except (psycopg.Error, OSError) as e:
                    log.warning("fan-out: sending failed (%s); retrying in %.1f s", e, RECONNECT_S)
                    for item in reversed(batch):  # kept, in order, for the next try
                        self._out.appendleft(item)
                    if conn is not None:
                        with contextlib.suppress(Exception):
                            await conn.close()
                    conn = None
                    await asyncio.sleep(RECONNECT_S)
                finally:
                    self._sending = False

    async def _listen_loop(self) -> None:
        assert self.on_message is not None
        assembler = Assembler()
        while True:
            try:
                async with await psycopg.AsyncConnection.connect(
                        self.url, autocommit=True, application_name="pierside-fanout-listen") as conn:
                    await conn.execute(f"LISTEN {CHANNEL}")
                    self._listening.set()
                    async for n in conn.notifies():
                        try:
                            got = assembler.feed(n.payload)
                        except (ValueError, KeyError, TypeError):
                            log.warning("fan-out: a payload that is not ours on %s", CHANNEL)
                            continue
                        if got is None or got[0] == self.origin:
                            continue
                        self.received += 1
                        self.on_message(got[1], got[2])
            except asyncio.CancelledError:
                raise
            except (psycopg.Error, OSError) as e:
                log.warning("fan-out: listening failed (%s); reconnecting in %.1f s", e, RECONNECT_S)
                await asyncio.sleep(RECONNECT_S)
