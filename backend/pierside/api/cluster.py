"""One server among several on one PostgreSQL database (PIERSIDE_CLUSTER=1): its parts.

- the bus fans out through the database (`fanout.PgFanout`): a WebSocket here sees what another
  server's executions and the workers' solves publish;
- its solves are jobs for `pierside worker`s (`solve_jobs.JobPool`), so this server keeps no
  solve slots of its own;
- its executions are leased (`execution.leased.LeasedExecutionManager`, `store.leases.Leases`).
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass

from procrastinate import App

from ..execution.leased import LEASE_S
from ..store import Store
from ..store.leases import Leases
from ..store.postgres import PostgresStore
from .bus import EventBus
from .fanout import PgFanout, new_origin
from .solve_jobs import JobPool, ensure_schema, make_app


@dataclass
class Cluster:
    origin: str
    fanout: PgFanout
    jobs: App
    pool: JobPool
    leases: Leases

    async def close(self) -> None:
        await self.pool.close()
        with contextlib.suppress(Exception):
            await self.jobs.close_async()
        await self.fanout.close()


async def join(store: Store, bus: EventBus, url: str, max_queue: int) -> Cluster:
    if not isinstance(store, PostgresStore):
        raise SystemExit("PIERSIDE_CLUSTER needs the PostgreSQL store")
    origin = new_origin("server")
    await asyncio.to_thread(ensure_schema, url)
    fanout = PgFanout(url, origin, on_message=bus.deliver)
    await fanout.start()
    bus.relay = fanout.publish
    jobs = make_app(url)
    await jobs.open_async()
    pool = JobPool(jobs, store, bus, max_queue)
    await pool.start()
    return Cluster(origin, fanout, jobs, pool, Leases(store, origin, LEASE_S))
