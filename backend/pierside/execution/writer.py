"""One execution's store writes: in order, off the event loop, retried until they land.

The executive hands over events and snapshots as they come (`put`); one task per execution
writes them in a worker thread, one write at a time, so two writes of one execution are never
out of order and the loop never waits on the store. What piles up while a write runs (or while
the store refuses) is merged into the next write: the events in order, the latest snapshot, in
one transaction, so a snapshot is never stored without the events before it. A failing write is
logged and retried with a growing pause; it never reaches the executive's loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections import deque
from typing import Any

from ..store.base import ExecutionRecord, Store

log = logging.getLogger("pierside.execution")

RETRY_FIRST_S = 0.2
RETRY_MAX_S = 5.0


class ExecutionWriter:
    def __init__(self, store: Store, execution_id: str) -> None:
        self.store = store
        self.execution_id = execution_id
        self._jobs: deque[tuple[list[dict[str, Any]], ExecutionRecord | None]] = deque()
        self._wake = asyncio.Event()
        self._idle = asyncio.Event()
        self._idle.set()
        self.failures = 0  # writes that failed (and were retried), for tests and logs
        self._task = asyncio.get_running_loop().create_task(self._run(), name=f"writer-{execution_id}")

    def put(self, events: list[dict[str, Any]], snapshot: ExecutionRecord | None = None) -> None:
        if not events and snapshot is None:
            return
        self._jobs.append((events, snapshot))
        self._idle.clear()
        self._wake.set()

    async def flush(self, timeout_s: float | None = None) -> bool:
        """Wait until everything handed over so far is stored; False when `timeout_s` passed first."""
        try:
            await asyncio.wait_for(self._idle.wait(), timeout_s)
        except TimeoutError:
            return False
        return True

    async def close(self, timeout_s: float = 10.0) -> None:
        """Write what is pending (waiting at most `timeout_s`), then stop."""
        if not await self.flush(timeout_s):
            log.error("execution %s: %d store write(s) still pending at shutdown", self.execution_id,
                      len(self._jobs))
        self._task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._task

    def _take(self) -> tuple[list[dict[str, Any]], ExecutionRecord | None]:
        events: list[dict[str, Any]] = []
        snapshot = None
        while self._jobs:
            evs, snap = self._jobs.popleft()
            events.extend(evs)
            snapshot = snap or snapshot
        return events, snapshot

    def _write(self, events: list[dict[str, Any]], snapshot: ExecutionRecord | None) -> None:
        if snapshot is not None:
            self.store.save_execution(snapshot, events)
        else:
            self.store.append_events(self.execution_id, events)

    async def _run(self) -> None:
        while True:
            await self._wake.wait()
            self._wake.clear()
            while self._jobs:
                events, snapshot = self._take()
                pause = RETRY_FIRST_S
                while True:
                    try:
                        await asyncio.to_thread(self._write, events, snapshot)
                        break
                    except Exception:  # a store down, a full disk: retried, never the executive's problem
                        self.failures += 1
                        log.exception("execution %s: a store write failed; retrying in %.1f s",
                                      self.execution_id, pause)
                        await asyncio.sleep(pause)
                        pause = min(RETRY_MAX_S, pause * 2)
                        more_events, newer = self._take()  # fold in what came meanwhile, in order
                        events.extend(more_events)
                        snapshot = newer or snapshot
            self._idle.set()
