"""SQLite store: the embedded default. WAL, one transaction per call, numbered migrations."""

from __future__ import annotations

import json
import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from .base import ExecutionRecord, MissionRecord, NotFound
from .migrations import MIGRATIONS


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _dumps(x: Any) -> str:
    return json.dumps(x, separators=(",", ":"), allow_nan=False)


class SqliteStore:
    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        if self.path != ":memory:":
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
        self._local = threading.local()
        self._lock = threading.RLock()
        with self._tx() as c:
            c.execute("CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL)")
            row = c.execute("SELECT version FROM schema_version").fetchone()
            current = row[0] if row else 0
            for version, sql in MIGRATIONS:
                if version > current:
                    _run_script(c, sql)
                    current = version
            c.execute("DELETE FROM schema_version")
            c.execute("INSERT INTO schema_version (version) VALUES (?)", (current,))
        self.schema_version = current

    # -- plumbing -------------------------------------------------------------------------------
    def _conn(self) -> sqlite3.Connection:
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(self.path, timeout=30, isolation_level=None, check_same_thread=False)
            conn.execute("PRAGMA journal_mode=WAL")
            conn.execute("PRAGMA synchronous=NORMAL")
            conn.execute("PRAGMA foreign_keys=ON")
            self._local.conn = conn
        return conn

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        conn = self._conn()
        with self._lock:
            conn.execute("BEGIN IMMEDIATE")
            try:
                yield conn
            except BaseException:
                conn.execute("ROLLBACK")
                raise
            conn.execute("COMMIT")

    def close(self) -> None:
        conn = getattr(self._local, "conn", None)
        if conn is not None:
            conn.close()
            self._local.conn = None

    # -- missions -------------------------------------------------------------------------------
    def create_mission(self, mission_id: str, doc: dict[str, Any]) -> MissionRecord:
        t = now()
        with self._tx() as c:
            c.execute("INSERT INTO missions (id, name, doc, created_at, updated_at) VALUES (?, ?, ?, ?, ?)",
                      (mission_id, doc.get("name", ""), _dumps(doc), t, t))
        return MissionRecord(mission_id, doc, t, t)

    def get_mission(self, mission_id: str) -> MissionRecord | None:
        row = self._conn().execute(
            "SELECT id, doc, created_at, updated_at FROM missions WHERE id = ?", (mission_id,)).fetchone()
        return MissionRecord(row[0], json.loads(row[1]), row[2], row[3]) if row else None

    def list_missions(self, limit: int = 200, offset: int = 0) -> list[MissionRecord]:
        rows = self._conn().execute(
            "SELECT id, doc, created_at, updated_at FROM missions ORDER BY created_at DESC, id LIMIT ? OFFSET ?",
            (limit, offset)).fetchall()
        return [MissionRecord(r[0], json.loads(r[1]), r[2], r[3]) for r in rows]

    def update_mission(self, mission_id: str, doc: dict[str, Any]) -> MissionRecord:
        t = now()
        with self._tx() as c:
            cur = c.execute("UPDATE missions SET doc = ?, name = ?, updated_at = ? WHERE id = ?",
                            (_dumps(doc), doc.get("name", ""), t, mission_id))
            if cur.rowcount == 0:
                raise NotFound(mission_id)
            created = c.execute("SELECT created_at FROM missions WHERE id = ?", (mission_id,)).fetchone()[0]
        return MissionRecord(mission_id, doc, created, t)

    def delete_mission(self, mission_id: str) -> bool:
        with self._tx() as c:
            c.execute("DELETE FROM plan_pddl WHERE plan_id IN (SELECT id FROM plans WHERE mission_id = ?)",
                      (mission_id,))
            c.execute("DELETE FROM plans WHERE mission_id = ?", (mission_id,))
            return c.execute("DELETE FROM missions WHERE id = ?", (mission_id,)).rowcount > 0

    # -- plans ----------------------------------------------------------------------------------
    def save_plan(self, plan: dict[str, Any], pddl: dict[str, str] | None = None) -> None:
        with self._tx() as c:
            c.execute(
                "INSERT INTO plans (id, mission_id, status, engine, makespan_s, doc, created_at) "
                "VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT(id) DO UPDATE SET status = excluded.status, "
                "engine = excluded.engine, makespan_s = excluded.makespan_s, doc = excluded.doc",
                (plan["id"], plan["mission_id"], plan["status"], plan["engine"], plan.get("makespan_s"),
                 _dumps(plan), plan.get("created_at") or now()))
            if pddl is not None:
                c.execute("INSERT OR REPLACE INTO plan_pddl (plan_id, domain, problem, plan, engine_plan) "
                          "VALUES (?, ?, ?, ?, ?)", (plan["id"], pddl.get("domain"), pddl.get("problem"),
                                                     pddl.get("plan"), pddl.get("engine_plan")))

    def get_plan(self, plan_id: str) -> dict[str, Any] | None:
        row = self._conn().execute("SELECT doc FROM plans WHERE id = ?", (plan_id,)).fetchone()
        return json.loads(row[0]) if row else None

    def get_pddl(self, plan_id: str) -> dict[str, str] | None:
        row = self._conn().execute(
            "SELECT domain, problem, plan, engine_plan FROM plan_pddl WHERE plan_id = ?", (plan_id,)).fetchone()
        if not row:
            return None
        keys = ("domain", "problem", "plan", "engine_plan")
        return {k: v for k, v in zip(keys, row, strict=True) if v is not None}

    def list_plans(self, mission_id: str) -> list[dict[str, Any]]:
        rows = self._conn().execute(
            "SELECT id, status, engine, makespan_s, created_at, doc FROM plans WHERE mission_id = ? "
            "ORDER BY created_at DESC", (mission_id,)).fetchall()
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
            for pid, doc in c.execute("SELECT id, doc FROM plans WHERE status = 'solving'").fetchall():
                d = json.loads(doc)
                d.update(status="error", message="interrupted: the server stopped while this plan was being solved")
                c.execute("UPDATE plans SET status = 'error', doc = ? WHERE id = ?", (_dumps(d), pid))
                n += 1
        return n

    # -- executions -----------------------------------------------------------------------------
    def save_execution(self, rec: ExecutionRecord) -> None:
        with self._tx() as c:
            c.execute(
                "INSERT INTO executions (id, plan_id, status, state, created_at, updated_at) VALUES (?, ?, ?, ?, ?, ?) "
                "ON CONFLICT(id) DO UPDATE SET plan_id = excluded.plan_id, status = excluded.status, "
                "state = excluded.state, updated_at = excluded.updated_at",
                (rec.id, rec.plan_id, rec.status, _dumps(rec.state), rec.created_at, rec.updated_at))

    def get_execution(self, execution_id: str) -> ExecutionRecord | None:
        row = self._conn().execute(
            "SELECT id, plan_id, status, state, created_at, updated_at FROM executions WHERE id = ?",
            (execution_id,)).fetchone()
        return ExecutionRecord(row[0], row[1], row[2], json.loads(row[3]), row[4], row[5]) if row else None

    def list_executions(self, status: str | None = None) -> list[ExecutionRecord]:
        q = "SELECT id, plan_id, status, state, created_at, updated_at FROM executions"
        rows = (self._conn().execute(q + " WHERE status = ? ORDER BY created_at", (status,)) if status
                else self._conn().execute(q + " ORDER BY created_at")).fetchall()
        return [ExecutionRecord(r[0], r[1], r[2], json.loads(r[3]), r[4], r[5]) for r in rows]

    def append_events(self, execution_id: str, events: list[dict[str, Any]]) -> None:
        if not events:
            return
        with self._tx() as c:
            start = c.execute("SELECT COALESCE(MAX(seq), 0) FROM execution_events WHERE execution_id = ?",
                              (execution_id,)).fetchone()[0]
            c.executemany("INSERT INTO execution_events (execution_id, seq, doc) VALUES (?, ?, ?)",
                          [(execution_id, start + i + 1, _dumps(e)) for i, e in enumerate(events)])

    def list_events(self, execution_id: str, after: int = 0, limit: int = 10000) -> list[dict[str, Any]]:
        rows = self._conn().execute(
            "SELECT seq, doc FROM execution_events WHERE execution_id = ? AND seq > ? ORDER BY seq LIMIT ?",
            (execution_id, after, limit)).fetchall()
        return [{"seq": r[0], **json.loads(r[1])} for r in rows]


def _run_script(c: sqlite3.Connection, sql: str) -> None:
    # executescript would COMMIT our transaction; run statement by statement inside it
    for stmt in (s.strip() for s in sql.split(";")):
        if stmt:
            c.execute(stmt)


__all__ = ["SqliteStore", "NotFound"]
