"""Solves as jobs on PostgreSQL (Procrastinate): what the server asks of `pierside worker`s.

With `PIERSIDE_CLUSTER=1` a plan request is a job in the `pierside-solves` queue instead of a
child of this server: any worker process that reaches the database takes it and solves it in a
child of its own (`solver_pool.solve_in_child`: bounded, killable, as here), stores the plan and
says `done` on the bus, which reaches every server through the fan-out (`fanout.PgFanout`).

`JobPool` is the server's side and answers to what `SolverPool` answers to (`admit`, `solve`,
`cancel_solve`, `load`), so planning and the routes do not change:

- capacity: every worker slot is one Procrastinate worker with a heartbeat (HEARTBEAT_S); a slot
  is alive while its heartbeat is younger than STALE_S. A request is refused up front (Busy, 503)
  when no slot is alive, or when the jobs queued and running reach slots + PIERSIDE_MAX_QUEUE
  (read every CAPACITY_S, so `admit` stays synchronous);
- the request's limit counts from admission, queueing included: the job carries what was used
  before it was queued, the worker takes off how long it waited (on the database's clock, so the
  machines' clocks need not agree) and plans to what is left;
- the answer: the waiter follows the bus for `done` and the job's row (every POLL_S), whichever
  comes first, and reads the plan from the store;
- a worker killed mid-solve: its slots' heartbeats stop; every server's reaper (REAP_S) finds
  the job stalled and retries it once when enough of its limit is left, else fails it and stores
  the plan as `error`, so the request is answered and nothing stays `running`;
- cancelling: Procrastinate's abort (the worker kills the solve's process) or, for a job still
  queued, its cancellation.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from typing import Any

import psycopg
from procrastinate import App, PsycopgConnector
from procrastinate.exceptions import ConnectorException, NoResult
from procrastinate.schema import SchemaManager

from ..core.planner import PlanOutcome, _now
from ..models.execution import PlanningDone, wire
from ..models.mission import Mission
from ..models.plan import PlanDocument
from ..store import Store
from ..store.sql import INTERRUPTED
from .bus import EventBus
from .solver_pool import KILL_AFTER_S, MIN_SOLVE_S, Admission, Busy

log = logging.getLogger("pierside.jobs")

QUEUE = "pierside-solves"
TASK = "pierside.solve"
HEARTBEAT_S = 1.0  # a worker slot's heartbeat
STALE_S = 5.0  # a slot silent this long is dead (a loaded machine delays a heartbeat by a second or two)
CAPACITY_S = 0.5
POLL_S = 0.5
REAP_S = 1.0
# after the kill-after of a hung solve, how long the waiter still waits for its worker to answer
WAIT_GRACE_S = 5.0
RETRY_MIN_LEFT_S = 2.0  # a stalled job is retried only with this much of its limit left
ORPHANS_S = 30.0
ORPHAN_AGE_S = 300.0 + KILL_AFTER_S + WAIT_GRACE_S + 60.0  # older than any request's wait
_SCHEMA_LOCK = 0x50494553  # "PIES": the advisory lock that serialises applying the queue's schema

WORKER_STOPPED = "the worker solving it stopped (killed or lost) before it answered"


def ensure_schema(url: str) -> bool:
    """Procrastinate's tables, applied once per database (two processes starting at once: one
    applies, under an advisory lock). True when applied now."""
    with psycopg.connect(url, autocommit=True, application_name="pierside") as conn, conn.transaction():
        conn.execute("SELECT pg_advisory_xact_lock(%s)", (_SCHEMA_LOCK,))
        row = conn.execute("SELECT to_regclass('procrastinate_jobs')").fetchone()
        if row and row[0] is not None:
            return False
        conn.execute(SchemaManager.get_schema())  # type: ignore[arg-type]
        return True


def make_app(url: str, max_size: int = 4) -> App:
    return App(connector=PsycopgConnector(conninfo=url, min_size=1, max_size=max_size,
                                          kwargs={"application_name": "pierside-jobs"}))


def error_plan(plan_id: str, mission_id: str, engine: str, status: str, message: str, solve_time_s: float) -> dict:
    return PlanDocument(id=plan_id, mission_id=mission_id, status=status, engine=engine, message=message,
                        solve_time_s=round(solve_time_s, 3), created_at=_now()).model_dump(mode="json", by_alias=True)


async def _fetch_one(app: App, sql: str, **args: Any) -> dict[str, Any] | None:
    try:
        row = await app.connector.execute_query_one_async(sql, **args)  # type: ignore[arg-type]
    except NoResult:  # a job done and deleted (workers delete the ones that succeeded)
        return None
    return row if row and any(v is not None for v in row.values()) else None


_JOB_STATE = """
SELECT j.status::text AS status, j.attempts AS attempts,
       CASE WHEN j.worker_id IS NULL THEN NULL
            ELSE EXTRACT(EPOCH FROM now() - w.last_heartbeat) END AS silent_s
  FROM procrastinate_jobs j LEFT JOIN procrastinate_workers w ON w.id = j.worker_id
 WHERE j.id = %(job_id)s
"""
_CAPACITY = """
SELECT (SELECT count(*) FROM procrastinate_workers
         WHERE last_heartbeat > now() - make_interval(secs => %(stale)s)) AS slots,
       (SELECT count(*) FROM procrastinate_jobs WHERE queue_name = %(queue)s AND status = 'doing') AS running,
       (SELECT count(*) FROM procrastinate_jobs WHERE queue_name = %(queue)s AND status = 'todo') AS pending
"""
_ORPHANS = """
SELECT p.id FROM plans p
 WHERE p.status = 'solving' AND p.created_at::timestamptz < now() - make_interval(secs => %(age)s)
   AND NOT EXISTS (SELECT 1 FROM procrastinate_jobs j
                    WHERE j.queue_name = %(queue)s AND j.task_name = %(task)s AND j.args->>'plan_id' = p.id
                      AND j.status IN ('todo', 'doing'))
"""
_JOB_OF_PLAN = """
SELECT id FROM procrastinate_jobs
 WHERE queue_name = %(queue)s AND task_name = %(task)s AND args->>'plan_id' = %(plan_id)s
   AND status IN ('todo', 'doing')
 ORDER BY id DESC LIMIT 1
"""
# stalled: running on a slot whose heartbeat stopped (or whose slot row was pruned), with what is
# left of its limit on the database's clock
_STALLED = """
SELECT j.id, j.attempts, j.args - 'mission_json' AS args,
       EXTRACT(EPOCH FROM now() - (SELECT min(at) FROM procrastinate_events e
                                    WHERE e.job_id = j.id AND e.type = 'deferred')) AS queued_s
  FROM procrastinate_jobs j LEFT JOIN procrastinate_workers w ON w.id = j.worker_id
 WHERE j.queue_name = %(queue)s AND j.status = 'doing'
   AND (j.worker_id IS NULL OR w.last_heartbeat < now() - make_interval(secs => %(stale)s))
"""


async def _take_stalled(app: App, job_id: int, retry: bool) -> bool:
    """Retry or fail one stalled job, if it is still stalled: the check and the change are made
    under the job's row lock, so a job another process retried meanwhile (and a live worker took
    since) is left alone. False when it was not (or no longer) stalled."""
    pool = app.connector.pool  # type: ignore[attr-defined]
    async with pool.connection() as conn, conn.transaction():
        row = await (await conn.execute(_STILL_STALLED, {"job_id": job_id, "stale": STALE_S})).fetchone()
        if row is None:
            return False
        if retry:
            await conn.execute("SELECT procrastinate_retry_job_v2(%s, now(), NULL, NULL, NULL)", (job_id,))
        else:
            await conn.execute("SELECT procrastinate_finish_job_v1(%s, 'failed', false)", (job_id,))
    return True


_STILL_STALLED = """
SELECT j.id FROM procrastinate_jobs j
 WHERE j.id = %(job_id)s AND j.status = 'doing'
   AND (j.worker_id IS NULL OR NOT EXISTS (
        SELECT 1 FROM procrastinate_workers w
         WHERE w.id = j.worker_id AND w.last_heartbeat >= now() - make_interval(secs => %(stale)s)))
 FOR UPDATE OF j
"""


async def reap_stalled(app: App, store: Store, publish: Callable[[str, dict[str, Any]], None]) -> int:
    """Retry or fail the solve jobs whose worker stopped; returns how many. Safe to run in every
    process at once (see `_take_stalled`)."""
    rows = await app.connector.execute_query_all_async(_STALLED, queue=QUEUE, stale=STALE_S)  # type: ignore[arg-type]
    done = 0
    for r in rows:
        args = r["args"] or {}
        left = float(args.get("time_limit_s", 0)) - float(args.get("used_s", 0)) - float(r["queued_s"] or 0)
        retry = r["attempts"] < 1 and left >= RETRY_MIN_LEFT_S
        plan_id, mission_id = args.get("plan_id"), args.get("mission_id")
        try:
            if not await _take_stalled(app, r["id"], retry):
                continue
        except (psycopg.Error, ConnectorException) as e:
            log.info("solve job %s: not reaped here (%s)", r["id"], e)
            continue
        done += 1
        if retry:
            log.warning("solve job %s (plan %s): its worker stopped; retried with %.1f s left", r["id"], plan_id, left)
            continue
        if plan_id and mission_id:
            doc = await asyncio.to_thread(store.get_plan, plan_id)
            if doc is None or doc.get("status") == "solving":
                await asyncio.to_thread(store.save_plan, error_plan(
                    plan_id, mission_id, args.get("engine", "auto"), "error", WORKER_STOPPED,
                    float(args.get("time_limit_s", 0)) - max(0.0, left)))
                publish(f"progress:{mission_id}", wire(PlanningDone(plan_id=plan_id, status="error")))
        log.warning("solve job %s (plan %s): its worker stopped; answered error", r["id"], plan_id)
    return done


class JobPool:
    """The server's solves, as jobs for the workers (see the module's docstring)."""

    stores_plans = True  # the worker stores the plan and says `done`: the caller does neither

    def __init__(self, app: App, store: Store, bus: EventBus, max_queue: int = 4) -> None:
        self.app = app
        self.store = store
        self.bus = bus
        self.max_queue = max(0, max_queue)
        self.slots = 0
        self.running = 0
        self.queued = 0
        self._admitted = 0  # admitted here, not yet queued
        # this server's jobs queued and answered since the last reading of the database's counts
        self._queued_since = 0
        self._answered_since = 0
        self._inflight = 0  # this server's jobs queued and not yet answered
        self._jobs: dict[str, int] = {}
        self._task: asyncio.Task[None] | None = None

    async def start(self) -> None:
        await self._refresh()
        self._task = asyncio.create_task(self._watch(), name="solve-jobs-watch")

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task

    def _taken(self) -> int:
        """Solves taken on now, every server's: the last reading, corrected by this server's since."""
        seen = self.running + self.queued + self._queued_since - self._answered_since
        return max(seen, self._inflight) + self._admitted

    @property
    def load(self) -> dict[str, int]:
        return {"running": self.running, "pending": max(0, self._taken() - self.running), "slots": self.slots,
                "queue": self.max_queue}

    def ensure_capacity(self, time_limit_s: float) -> None:
        if self.slots <= 0:
            raise Busy(retry_after_s=max(1, int(STALE_S)))
        if self._taken() >= self.slots + self.max_queue:
            raise Busy(retry_after_s=max(1, int(time_limit_s)))

    def admit(self, time_limit_s: float) -> Admission:
        self.ensure_capacity(time_limit_s)
        self._admitted += 1
        from ..core.deadline import Deadline

        return Admission(Deadline.after(time_limit_s), time_limit_s)

    def end(self, admission: Admission) -> None:
        if not admission.ended:
            admission.ended = True
            self._admitted -= 1

    async def cancel_solve(self, plan_id: str) -> bool:
        job_id = self._jobs.get(plan_id)
        if job_id is None:
            row = await _fetch_one(self.app, _JOB_OF_PLAN, queue=QUEUE, task=TASK, plan_id=plan_id)
            job_id = row["id"] if row else None
        if job_id is None:
            return False
        return await self.app.job_manager.cancel_job_by_id_async(job_id, abort=True)

    async def solve(self, mission: Mission, *, engine: str, time_limit_s: float, mission_id: str, plan_id: str,
                    on_progress: Callable[[float, float], None] | None = None,
                    admission: Admission | None = None) -> PlanOutcome:
        """The plan the worker stored (its progress reaches the bus from the worker, not `on_progress`)."""
        admission = admission or self.admit(time_limit_s)
        t0 = time.monotonic() - (time_limit_s - admission.due.left())
        job_id: int | None = None
        try:
            async with self.bus.subscribe(f"progress:{mission_id}") as q:
                job_id = await self.app.configure_task(TASK, queue=QUEUE).defer_async(
                    plan_id=plan_id, mission_id=mission_id, engine=engine, time_limit_s=time_limit_s,
                    used_s=round(time_limit_s - admission.due.left(), 4), mission_json=mission.model_dump_json())
                self._jobs[plan_id] = job_id
                self._queued_since += 1
                self._inflight += 1
                self.end(admission)
                try:
                    return await self._wait(q, job_id, admission, mission_id, plan_id, engine, t0)
                finally:
                    self._inflight -= 1
                    self._answered_since += 1
        except asyncio.CancelledError:
            if job_id is not None:  # the request went away (shutdown): its job goes too
                with contextlib.suppress(Exception):
                    await asyncio.shield(self.app.job_manager.cancel_job_by_id_async(job_id, abort=True))
            raise
        finally:
            self.end(admission)
            self._jobs.pop(plan_id, None)

    async def _wait(self, q: asyncio.Queue[dict[str, Any]], job_id: int, admission: Admission, mission_id: str,
                    plan_id: str, engine: str, t0: float) -> PlanOutcome:
        give_up = admission.due.at + KILL_AFTER_S + WAIT_GRACE_S
        next_poll = time.monotonic() + POLL_S
        ended_at: float | None = None
        while True:
            now = time.monotonic()
            try:
                msg = await asyncio.wait_for(q.get(), max(0.01, min(next_poll, give_up) - now))
                if msg.get("type") == "done" and msg.get("plan_id") == plan_id:
                    break
                continue
            except TimeoutError:
                pass
            next_poll = time.monotonic() + POLL_S
            try:
                st = await _fetch_one(self.app, _JOB_STATE, job_id=job_id)
            except Exception as e:  # the database away for a moment: the bus may still say `done`
                log.warning("solve job %s: cannot read it (%s)", job_id, e)
                st = {"status": "unknown"}
            status = st["status"] if st else "gone"
            if status == "todo" and admission.due.left() < MIN_SOLVE_S:
                # no worker took it in time: taken off the queue (unless one takes it right now)
                if await self.app.job_manager.cancel_job_by_id_async(job_id):
                    return await self._answer_failed(
                        plan_id, mission_id, engine, "timeout",
                        f"no solve worker was free for the whole time limit ({admission.time_limit_s:g} s)", t0)
            elif status not in ("todo", "doing", "unknown"):
                # over without a `done` heard (a fan-out hiccup, a cancelled or failed job): the store says
                doc = await asyncio.to_thread(self.store.get_plan, plan_id)
                if doc is not None and doc.get("status") != "solving":
                    break
                ended_at = ended_at or time.monotonic()
                if time.monotonic() - ended_at > 1.0:  # its worker or a reaper did not store it
                    why = "cancelled by the operator" if status in ("cancelled", "aborted") else WORKER_STOPPED
                    return await self._answer_failed(plan_id, mission_id, engine, "error", why, t0)
            if time.monotonic() >= give_up:
                with contextlib.suppress(Exception):
                    await self.app.job_manager.cancel_job_by_id_async(job_id, abort=True)
                return await self._answer_failed(
                    plan_id, mission_id, engine, "timeout",
                    f"no worker answered within {give_up - t0:.1f} s; the job was cancelled", t0)
        doc = await asyncio.to_thread(self.store.get_plan, plan_id)
        if doc is None:
            return await self._answer_failed(plan_id, mission_id, engine, "error", "the plan was not stored", t0)
        return PlanOutcome(PlanDocument.model_validate(doc), {})

    async def _answer_failed(self, plan_id: str, mission_id: str, engine: str, status: str, message: str,
                             t0: float) -> PlanOutcome:
        doc = error_plan(plan_id, mission_id, engine, status, message, time.monotonic() - t0)
        await asyncio.to_thread(self.store.save_plan, doc)
        self.bus.publish(f"progress:{mission_id}", wire(PlanningDone(plan_id=plan_id, status=status)))
        return PlanOutcome(PlanDocument.model_validate(doc), {})

    async def _answer_orphans(self) -> None:
        """Plans left `solving` with no job, past any limit: their server died between storing the
        placeholder and queueing the job (what a restart marks interrupted on one server)."""
        rows = await self.app.connector.execute_query_all_async(  # type: ignore[arg-type]
            _ORPHANS, age=ORPHAN_AGE_S, queue=QUEUE, task=TASK)
        for r in rows:
            doc = await asyncio.to_thread(self.store.get_plan, r["id"])
            if doc is not None and doc.get("status") == "solving":
                await asyncio.to_thread(self.store.save_plan, {**doc, "status": "error", "message": INTERRUPTED})
                log.warning("plan %s: left solving without a job; marked interrupted", r["id"])

    async def _refresh(self) -> None:
        queued, answered = self._queued_since, self._answered_since
        row = await _fetch_one(self.app, _CAPACITY, stale=STALE_S, queue=QUEUE)
        if row:
            self.slots, self.running, self.queued = int(row["slots"]), int(row["running"]), int(row["pending"])
            # what happened here before the reading is in it; what happened while it ran is kept
            self._queued_since -= queued
            self._answered_since -= answered

    async def _watch(self) -> None:
        last_reap = last_orphans = 0.0
        while True:
            await asyncio.sleep(CAPACITY_S)
            try:
                await self._refresh()
                if time.monotonic() - last_reap >= REAP_S:
                    last_reap = time.monotonic()
                    await reap_stalled(self.app, self.store, self.bus.publish)
                if time.monotonic() - last_orphans >= ORPHANS_S:
                    last_orphans = time.monotonic()
                    await self._answer_orphans()
            except Exception as e:  # the database away for a moment: the last reading stands
                log.warning("solve jobs: cannot read the queue (%s)", e)
