"""PostgreSQL store: the same Store as SqliteStore, for a deployment that keeps its data in a server.

psycopg 3, a small bounded pool of connections (one per thread at a time), every method one
transaction, the numbered migrations of `migrations.POSTGRES_MIGRATIONS` applied at start under an
advisory lock (two servers starting together do not both migrate). Documents are kept as JSON text,
exactly as SqliteStore keeps them, so a store can be moved between the two by copying rows.
"""

from __future__ import annotations

import contextlib
import json
import queue
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any

import psycopg

from .base import ExecutionRecord, MissionRecord, NotFound
from .migrations import POSTGRES_MIGRATIONS

# any constant: the key of the advisory lock that serialises migrations
_MIGRATION_LOCK = 0x50494552  # "PIER"
POOL_SIZE = 8
CONNECT_TIMEOUT_S = 10


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _dumps(x: Any) -> str:
    return json.dumps(x, separators=(",", ":"), allow_nan=False)


class _Pool:
    """At most `size` connections; a broken one is dropped, not handed out again."""

    def __init__(self, url: str, size: int) -> None:
        self.url = url
        self.size = size
        self._idle: queue.LifoQueue[psycopg.Connection] = queue.LifoQueue()
        self._slots = threading.BoundedSemaphore(size)
        self._all: set[psycopg.Connection] = set()
        self._lock = threading.Lock()
        self.closed = False

    def _new(self) -> psycopg.Connection:
        conn = psycopg.connect(self.url, autocommit=True, connect_timeout=CONNECT_TIMEOUT_S,
                               application_name="pierside")
        with self._lock:
            self._all.add(conn)
        return conn

    def _drop(self, conn: psycopg.Connection) -> None:
        with self._lock:
            self._all.discard(conn)
        with contextlib.suppress(Exception):  # a connection that cannot even close is gone anyway
            conn.close()

    @contextmanager
    def connection(self) -> Iterator[psycopg.Connection]:
        if self.closed:
            raise RuntimeError("the store is closed")
        if not self._slots.acquire(timeout=60):
            raise TimeoutError("no database connection free within 60 s")
        conn: psycopg.Connection | None = None
        try:
            try:
                conn = self._idle.get_nowait()
                if conn.closed or conn.broken:
                    self._drop(conn)
                    conn = None
            except queue.Empty:
                conn = None
            if conn is None:
                conn = self._new()
            try:
                yield conn
            except psycopg.OperationalError:
                self._drop(conn)  # the server went away or the link broke: do not reuse it
                conn = None
                raise
            if conn.closed or conn.broken or conn.info.transaction_status != psycopg.pq.TransactionStatus.IDLE:
                self._drop(conn)
                conn = None
        finally:
            if conn is not None:
                if self.closed:
                    self._drop(conn)
                else:
                    self._idle.put(conn)
            self._slots.release()

    def close(self) -> None:
        self.closed = True
        with self._lock:
            conns = list(self._all)
            self._all.clear()
        for c in conns:
            with contextlib.suppress(Exception):
                c.close()


class PostgresStore:
    def __init__(self, database_url: str, *, pool_size: int = POOL_SIZE) -> None:
        self.database_url = database_url
        self._pool = _Pool(database_url, pool_size)
        with self._tx() as c:
            c.execute("SELECT pg_advisory_xact_lock(%s)", (_MIGRATION_LOCK,))
            c.execute("CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL)")
            row = c.execute("SELECT version FROM schema_version").fetchone()
            current = row[0] if row else 0
            for version, sql in POSTGRES_MIGRATIONS:
                if version > current:
                    for stmt in (s.strip() for s in sql.split(";")):
                        if stmt:
                            c.execute(stmt)
                    current = version
            c.execute("DELETE FROM schema_version")
            c.execute("INSERT INTO schema_version (version) VALUES (%s)", (current,))
        self.schema_version = current

    # -- plumbing -------------------------------------------------------------------------------
    @contextmanager
    def _tx(self) -> Iterator[psycopg.Cursor]:
        with self._pool.connection() as conn, conn.transaction(), conn.cursor() as cur:
            yield cur

    def close(self) -> None:
        self._pool.close()

    # -- missions -------------------------------------------------------------------------------
    def create_mission(self, mission_id: str, doc: dict[str, Any]) -> MissionRecord:
        t = now()
        with self._tx() as c:
            c.execute("INSERT INTO missions (id, name, doc, created_at, updated_at) VALUES (%s, %s, %s, %s, %s)",
                      (mission_id, doc.get("name", ""), _dumps(doc), t, t))
        return MissionRecord(mission_id, doc, t, t)

    def get_mission(self, mission_id: str) -> MissionRecord | None:
        with self._tx() as c:
            row = c.execute("SELECT id, doc, created_at, updated_at FROM missions WHERE id = %s",
                            (mission_id,)).fetchone()
        return MissionRecord(row[0], json.loads(row[1]), row[2], row[3]) if row else None

    def list_missions(self, limit: int = 200, offset: int = 0) -> list[MissionRecord]:
        with self._tx() as c:
            rows = c.execute(
                "SELECT id, doc, created_at, updated_at FROM missions ORDER BY created_at DESC, id "
                "LIMIT %s OFFSET %s", (limit, offset)).fetchall()
        return [MissionRecord(r[0], json.loads(r[1]), r[2], r[3]) for r in rows]

    def update_mission(self, mission_id: str, doc: dict[str, Any]) -> MissionRecord:
        t = now()
        with self._tx() as c:
            row = c.execute("UPDATE missions SET doc = %s, name = %s, updated_at = %s WHERE id = %s "
                            "RETURNING created_at", (_dumps(doc), doc.get("name", ""), t, mission_id)).fetchone()
            if row is None:
                raise NotFound(mission_id)
        return MissionRecord(mission_id, doc, row[0], t)

    def delete_mission(self, mission_id: str) -> bool:
        with self._tx() as c:
            c.execute("DELETE FROM plan_pddl WHERE plan_id IN (SELECT id FROM plans WHERE mission_id = %s)",
                      (mission_id,))
            c.execute("DELETE FROM plans WHERE mission_id = %s", (mission_id,))
            c.execute("DELETE FROM missions WHERE id = %s", (mission_id,))
            return c.rowcount > 0

    # -- plans ----------------------------------------------------------------------------------
    def save_plan(self, plan: dict[str, Any], pddl: dict[str, str] | None = None) -> None:
        with self._tx() as c:
            c.execute(
                "INSERT INTO plans (id, mission_id, status, engine, makespan_s, doc, created_at) "
                "VALUES (%s, %s, %s, %s, %s, %s, %s) ON CONFLICT (id) DO UPDATE SET status = excluded.status, "
                "engine = excluded.engine, makespan_s = excluded.makespan_s, doc = excluded.doc",
                (plan["id"], plan["mission_id"], plan["status"], plan["engine"], plan.get("makespan_s"),
                 _dumps(plan), plan.get("created_at") or now()))
            if pddl is not None:
                c.execute(
                    "INSERT INTO plan_pddl (plan_id, domain, problem, plan, engine_plan) VALUES (%s, %s, %s, %s, %s) "
                    "ON CONFLICT (plan_id) DO UPDATE SET domain = excluded.domain, problem = excluded.problem, "
                    "plan = excluded.plan, engine_plan = excluded.engine_plan",
                    (plan["id"], pddl.get("domain"), pddl.get("problem"), pddl.get("plan"), pddl.get("engine_plan")))

    def get_plan(self, plan_id: str) -> dict[str, Any] | None:
        with self._tx() as c:
            row = c.execute("SELECT doc FROM plans WHERE id = %s", (plan_id,)).fetchone()
        return json.loads(row[0]) if row else None

    def get_pddl(self, plan_id: str) -> dict[str, str] | None:
        with self._tx() as c:
            row = c.execute("SELECT domain, problem, plan, engine_plan FROM plan_pddl WHERE plan_id = %s",
                            (plan_id,)).fetchone()
        if not row:
            return None
        keys = ("domain", "problem", "plan", "engine_plan")
        return {k: v for k, v in zip(keys, row, strict=True) if v is not None}

    def list_plans(self, mission_id: str) -> list[dict[str, Any]]:
        with self._tx() as c:
            rows = c.execute(
                "SELECT id, status, engine, makespan_s, created_at, doc FROM plans WHERE mission_id = %s "
                "ORDER BY created_at DESC, id", (mission_id,)).fetchall()
        out = []
        for r in rows:
            doc = json.loads(r[5])
            out.append({"id": r[0], "mission_id": mission_id, "status": r[1], "engine": r[2], "makespan_s": r[3],
                        "created_at": r[4], "lower_bound_s": doc.get("lower_bound_s"),
                        "solve_time_s": doc.get("solve_time_s")})
        return out

    def mark_stale_solves(self) -> int:
        """Plans left 'solving' by a server that died: say so instead of leaving them pending."""
        n = 0
        with self._tx() as c:
            rows = c.execute("SELECT id, doc FROM plans WHERE status = 'solving' FOR UPDATE").fetchall()
            for pid, doc in rows:
                d = json.loads(doc)
                d.update(status="error", message="interrupted: the server stopped while this plan was being solved")
                c.execute("UPDATE plans SET status = 'error', doc = %s WHERE id = %s", (_dumps(d), pid))
                n += 1
        return n

    # -- executions -----------------------------------------------------------------------------
    def save_execution(self, rec: ExecutionRecord) -> None:
        with self._tx() as c:
            c.execute(
                "INSERT INTO executions (id, plan_id, status, state, created_at, updated_at) "
                "VALUES (%s, %s, %s, %s, %s, %s) ON CONFLICT (id) DO UPDATE SET plan_id = excluded.plan_id, "
                "status = excluded.status, state = excluded.state, updated_at = excluded.updated_at",
                (rec.id, rec.plan_id, rec.status, _dumps(rec.state), rec.created_at, rec.updated_at))

    def get_execution(self, execution_id: str) -> ExecutionRecord | None:
        with self._tx() as c:
            row = c.execute("SELECT id, plan_id, status, state, created_at, updated_at FROM executions "
                            "WHERE id = %s", (execution_id,)).fetchone()
        return ExecutionRecord(row[0], row[1], row[2], json.loads(row[3]), row[4], row[5]) if row else None

    def list_executions(self, status: str | None = None) -> list[ExecutionRecord]:
        q = "SELECT id, plan_id, status, state, created_at, updated_at FROM executions"
        with self._tx() as c:
            rows = (c.execute(q + " WHERE status = %s ORDER BY created_at, id", (status,)) if status
                    else c.execute(q + " ORDER BY created_at, id")).fetchall()
        return [ExecutionRecord(r[0], r[1], r[2], json.loads(r[3]), r[4], r[5]) for r in rows]

    def append_events(self, execution_id: str, events: list[dict[str, Any]]) -> None:
        if not events:
            return
        docs = [_dumps(e) for e in events]
        with self._tx() as c:
            # one appender per execution at a time: the next seq is read and written under the lock
            c.execute("SELECT pg_advisory_xact_lock(hashtext(%s))", (execution_id,))
            start = c.execute("SELECT COALESCE(MAX(seq), 0) FROM execution_events WHERE execution_id = %s",
                              (execution_id,)).fetchone()[0]
            c.executemany("INSERT INTO execution_events (execution_id, seq, doc) VALUES (%s, %s, %s)",
                          [(execution_id, start + i + 1, d) for i, d in enumerate(docs)])

    def list_events(self, execution_id: str, after: int = 0, limit: int = 10000) -> list[dict[str, Any]]:
        with self._tx() as c:
            rows = c.execute("SELECT seq, doc FROM execution_events WHERE execution_id = %s AND seq > %s "
                             "ORDER BY seq LIMIT %s", (execution_id, after, limit)).fetchall()
        return [{"seq": r[0], **json.loads(r[1])} for r in rows]


__all__ = ["PostgresStore", "NotFound"]
