"""The executive on several servers sharing one PostgreSQL database: each execution is driven by
the one server holding its lease (`store.leases`).

- starting an execution takes its lease; the server renews its leases every RENEW_S (one
  statement for all of them), each for LEASE_S;
- every TAKEOVER_S each server looks for running executions whose lease lapsed (their server died,
  or lost the database for longer than a lease) and takes them: resumed from their last snapshot
  exactly as after a restart (`ExecutionManager._resume`: the simulator from its saved state,
  the messages stored after the snapshot dropped and said again the same; real vehicles followed
  again from their telemetry), so the stored events are those of a run nobody killed;
- a server that cannot renew for longer than a lease, or finds a lease taken from it, stops
  driving those executions at once, without writing: the new owner's writes are the only ones;
- shutting down leaves a snapshot of each (as on one server) and gives the leases up, so another
  server goes on with them within a second instead of a lease.

A restarted server resumes nothing at start: what it drove before is taken over by whichever
server sees its lease lapse first (itself included).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from typing import Any

from ..models.execution import ExecutionView
from ..store.leases import Leases
from .manager import ExecutionManager

log = logging.getLogger("pierside.execution")

LEASE_S = 5.0
RENEW_S = 1.0
TAKEOVER_S = 1.0


class LeasedExecutionManager(ExecutionManager):
    def __init__(self, *, leases: Leases, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.leases = leases
        self._keeper: asyncio.Task[None] | None = None
        self._renewed_at = time.monotonic()
        self._held: set[str] = set()  # leases claimed (an execution being started is not yet in it)
        self.taken_over: list[str] = []  # executions this server took from another (logs, tests)

    async def startup(self) -> int:
        await asyncio.to_thread(self.learner.load, self.store)
        self._renewed_at = time.monotonic()
        self._keeper = asyncio.create_task(self._keep(), name="execution-leases")
        return 0

    async def shutdown(self) -> None:
        if self._keeper is not None:
            self._keeper.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._keeper
        await super().shutdown()  # the snapshots first: whoever takes over resumes from them
        with contextlib.suppress(Exception):
            await asyncio.to_thread(self.leases.release)

    async def start(self, *args: Any, **kwargs: Any) -> ExecutionView:
        view = await super().start(*args, **kwargs)
        if await asyncio.to_thread(self.leases.claim, view.id):
            self._held.add(view.id)
        else:
            log.error("execution %s: its lease is held elsewhere; not driven here", view.id)
            await self._drop(view.id)
        return view

    async def _drop(self, execution_id: str) -> None:
        """Stop driving an execution whose lease is gone, writing nothing more."""
        self._held.discard(execution_id)
        run = self.runs.pop(execution_id, None)
        if run is None:
            return
        if run.task is not None and not run.task.done():
            run.task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await run.task
        run.pending.clear()
        await run.writer.close(timeout_s=0.0)
        log.warning("execution %s: lease lost; no longer driven here", execution_id)

    async def _keep(self) -> None:
        next_takeover = 0.0
        while True:
            await asyncio.sleep(RENEW_S)
            try:
                held = await asyncio.to_thread(self.leases.renew)
                self._renewed_at = time.monotonic()
                for eid in self._held - held:
                    await self._drop(eid)
            except Exception as e:  # the database away: the leases lapse unless renewed in time
                log.warning("execution leases: renewal failed (%s)", e)
                if time.monotonic() - self._renewed_at > LEASE_S - RENEW_S:
                    for eid in list(self._held):
                        await self._drop(eid)
                continue
            if time.monotonic() >= next_takeover:
                next_takeover = time.monotonic() + TAKEOVER_S
                with contextlib.suppress(Exception):
                    await self._take_over()

    async def _take_over(self) -> None:
        for eid in await asyncio.to_thread(self.leases.lapsed):
            if eid in self.runs or not await asyncio.to_thread(self.leases.claim, eid):
                continue
            self._held.add(eid)
            rec = await asyncio.to_thread(self.store.get_execution, eid)
            if rec is None or rec.status != "running":
                continue
            try:
                await self._resume(rec)
                self.taken_over.append(eid)
                log.warning("execution %s: taken over (its server's lease lapsed)", eid)
            except (KeyError, ValueError) as e:
                await self._interrupt(rec, f"interrupted: the execution could not go on after its server "
                                           f"stopped ({e})")
