"""`pierside worker`: solve the plan requests of every server on one PostgreSQL database.

Each of its SLOTS is one Procrastinate worker (concurrency 1, its own heartbeat), so the servers
count the slots alive from the heartbeats alone. A job is solved as a server solves today
(`solver_pool.solve_in_child`: a child process with CPU, memory and output limits, killed at its
deadline, and killed with this process if this process dies); the plan is stored here and its
progress and `done` go out on the bus's fan-out, so the server that took the request (and every
console on any server) sees them. SIGTERM or SIGINT: no new job is taken, the solves running end
(at most their limit) and the slots leave the database.

Needs: PIERSIDE_DATABASE_URL (postgresql://...), the planners (as a server has them); optional
PIERSIDE_WORKER_SLOTS (default 2: one solve per core). No port is opened.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import time
from typing import Any

from procrastinate import App, JobContext
from procrastinate.job_context import AbortReason
from procrastinate.worker import Worker

from .api.fanout import PgFanout, new_origin
from .api.solve_jobs import HEARTBEAT_S, QUEUE, STALE_S, TASK, ensure_schema, error_plan, make_app
from .api.solver_pool import MIN_SOLVE_S, RESPONSE_RESERVE_S, _Running, solve_in_child, warm_up
from .core.deadline import Deadline
from .models.execution import PlanningDone, PlanningProgress, wire
from .models.mission import Mission
from .store import Store, open_store

log = logging.getLogger("pierside.worker")

SHUTDOWN_GRACE_S = 30.0  # a solve running at SIGTERM gets this long to end before it is killed
_QUEUED_FOR = """
SELECT EXTRACT(EPOCH FROM now() - min(at)) AS queued_s FROM procrastinate_events
 WHERE job_id = %(job_id)s AND type = 'deferred'
"""


def register(app: App, store: Store, fanout: PgFanout) -> None:
    """The solve task on this app: what a worker runs for each job."""

    @app.task(name=TASK, queue=QUEUE, pass_context=True)
    async def solve(context: JobContext, *, plan_id: str, mission_id: str, engine: str, time_limit_s: float,
                    used_s: float, mission_json: str) -> str:
        topic = f"progress:{mission_id}"
        row = await app.connector.execute_query_one_async(_QUEUED_FOR, job_id=context.job.id)
        queued_s = float(row["queued_s"] or 0.0) if row else 0.0
        left = float(time_limit_s) - float(used_s) - queued_s
        started = time.monotonic()
        if left - RESPONSE_RESERVE_S < MIN_SOLVE_S:
            doc = error_plan(plan_id, mission_id, engine, "timeout",
                             f"the planner was busy for the whole time limit ({time_limit_s:g} s)", time_limit_s)
            await asyncio.to_thread(store.save_plan, doc)
            fanout.publish(topic, wire(PlanningDone(plan_id=plan_id, status="timeout")))
            await fanout.flush()
            return "timeout"
        loop = asyncio.get_running_loop()

        def on_progress(t_s: float, makespan_s: float) -> None:  # in the solve's reading thread
            msg = wire(PlanningProgress(plan_id=plan_id, engine=engine, t_s=round(t_s, 3),
                                        makespan_s=round(makespan_s, 3)))
            loop.call_soon_threadsafe(fanout.publish, topic, msg)

        running: list[_Running] = []
        solving = asyncio.ensure_future(asyncio.to_thread(
            solve_in_child, Mission.model_validate_json(mission_json), engine=engine, time_limit_s=time_limit_s,
            mission_id=mission_id, plan_id=plan_id, on_progress=on_progress, register=running.append,
            due=Deadline(started + left - RESPONSE_RESERVE_S)))
        stopped_by: AbortReason | None = None
        try:
            out = await asyncio.shield(solving)
        except asyncio.CancelledError:
            # aborted (the operator's cancel) or this worker stopping: the solve's process is killed
            stopped_by = context.abort_reason() or AbortReason.SHUTDOWN
            for r in running:
                r.cancelled = True
                r.proc.kill()
            out = await solving
        doc = out.plan.model_dump(mode="json", by_alias=True)
        if stopped_by is AbortReason.SHUTDOWN and out.plan.status != "solved":
            doc.update(status="error", message="the worker solving it was stopped")
        await asyncio.to_thread(store.save_plan, doc, out.pddl or None)
        log.info("job %s: plan %s %s in %.2f s (queued %.3f s)", context.job.id, plan_id, doc["status"],
                 time.monotonic() - started, queued_s)
        fanout.publish(topic, wire(PlanningDone(plan_id=plan_id, status=doc["status"],
                                                makespan_s=doc.get("makespan_s"))))
        await fanout.flush()
        if stopped_by is not None:
            raise asyncio.CancelledError
        return str(doc["status"])


async def run(url: str, slots: int) -> None:
    await asyncio.to_thread(ensure_schema, url)
    store = await asyncio.to_thread(open_store, ".", url)
    await asyncio.to_thread(warm_up)  # the forkserver, with the planning core imported once
    fanout = PgFanout(url, new_origin("worker"))
    await fanout.start()
    app = make_app(url, max_size=slots + 2)
    register(app, store, fanout)
    workers = [Worker(app, queues=[QUEUE], name=f"pierside-worker-{i}", concurrency=1, wait=True,
                      fetch_job_polling_interval=1.0, abort_job_polling_interval=1.0,
                      update_heartbeat_interval=HEARTBEAT_S, stalled_worker_timeout=STALE_S * 4,
                      shutdown_graceful_timeout=SHUTDOWN_GRACE_S, delete_jobs="successful",
                      install_signal_handlers=False)
               for i in range(slots)]
    loop = asyncio.get_running_loop()

    def stop(*_: Any) -> None:
        log.info("stopping: the solves running end, no new one is taken")
        for w in workers:
            w.stop()

    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop)
    try:
        async with app.open_async():
            print(f"Pierside worker: {slots} slot(s) on queue {QUEUE}", flush=True)
            await asyncio.gather(*(w.run() for w in workers))
    finally:
        await fanout.close()
        with contextlib.suppress(Exception):
            store.close()


def main(slots: int | None = None) -> int:
    url = os.environ.get("PIERSIDE_DATABASE_URL", "")
    if not url.startswith(("postgres://", "postgresql://")):
        raise SystemExit("pierside worker needs PIERSIDE_DATABASE_URL=postgresql://... (the servers' database)")
    n = slots or int(os.environ.get("PIERSIDE_WORKER_SLOTS", "2"))
    if n < 1:
        raise SystemExit("PIERSIDE_WORKER_SLOTS must be at least 1")
    logging.basicConfig(level=os.environ.get("PIERSIDE_LOG_LEVEL", "INFO"),
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    # Procrastinate logs every job with its arguments (a whole mission): its warnings are enough
    logging.getLogger("procrastinate").setLevel(logging.WARNING)
    asyncio.run(run(url, n))
    return 0
