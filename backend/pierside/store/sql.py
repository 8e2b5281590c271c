"""The store's queries, written once for both SQL back-ends.

SQLite (3.35 and later) and PostgreSQL both take `INSERT … ON CONFLICT … DO UPDATE` and
`UPDATE … RETURNING`; what differs is plumbing: the parameter mark, how a transaction is opened,
and how concurrent appenders of one execution's events are serialised. Subclasses give those.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import AbstractContextManager
from datetime import UTC, datetime
from typing import Any

from .base import ExecutionRecord, ExecutionSummaryRow, MissionRecord, NotFound

INTERRUPTED = "interrupted: the server stopped while this plan was being solved"


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def dumps(x: Any) -> str:
    return json.dumps(x, separators=(",", ":"), allow_nan=False)


class SqlStore:
    """Documents as JSON beside the columns queries need; every method one transaction."""

    schema_version: int
    param = "?"  # the driver's parameter mark
    row_lock = ""  # appended to a SELECT whose rows the transaction then updates

    # -- what a back-end provides ---------------------------------------------------------------
    def _tx(self) -> AbstractContextManager[Any]:
        """A write transaction; yields something with execute(sql, params) and executemany."""
        raise NotImplementedError

    def _read(self) -> AbstractContextManager[Any]:
        """A consistent read; yields something with execute(sql, params)."""
        raise NotImplementedError

    def _lock_events(self, c: Any, execution_id: str) -> None:
        """Serialise appenders of one execution's events inside the current transaction."""

    def close(self) -> None:
        raise NotImplementedError

    def _migrate(self, c: Any, migrations: list[tuple[int, str]]) -> int:
        """Apply the numbered migrations newer than the stored version, inside the open transaction."""
        c.execute("CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL)")
        row = c.execute("SELECT version FROM schema_version").fetchone()
        current = row[0] if row else 0
        for version, sql in migrations:
            if version > current:
                run_script(c, sql)
                current = version
        c.execute("DELETE FROM schema_version")
        c.execute(self._q("INSERT INTO schema_version (version) VALUES (?)"), (current,))
        return current

    def _q(self, sql: str) -> str:
        return sql if self.param == "?" else sql.replace("?", self.param)

    def _rows(self, sql: str, args: tuple[Any, ...] = ()) -> list[Any]:
        with self._read() as c:
            return list(c.execute(self._q(sql), args).fetchall())

    def _row(self, sql: str, args: tuple[Any, ...] = ()) -> Any:
        rows = self._rows(sql, args)
        return rows[0] if rows else None

    # -- missions -------------------------------------------------------------------------------
    def create_mission(self, mission_id: str, doc: dict[str, Any]) -> MissionRecord:
        t = now()
        with self._tx() as c:
            c.execute(self._q("INSERT INTO missions (id, name, doc, created_at, updated_at) VALUES (?, ?, ?, ?, ?)"),
                      (mission_id, doc.get("name", ""), dumps(doc), t, t))
        return MissionRecord(mission_id, doc, t, t)

    def get_mission(self, mission_id: str) -> MissionRecord | None:
        r = self._row("SELECT id, doc, created_at, updated_at FROM missions WHERE id = ?", (mission_id,))
        return MissionRecord(r[0], json.loads(r[1]), r[2], r[3]) if r else None

    def list_missions(self, limit: int = 200, offset: int = 0) -> list[MissionRecord]:
        rows = self._rows("SELECT id, doc, created_at, updated_at FROM missions ORDER BY created_at DESC, id "
                          "LIMIT ? OFFSET ?", (limit, offset))
        return [MissionRecord(r[0], json.loads(r[1]), r[2], r[3]) for r in rows]

    def update_mission(self, mission_id: str, doc: dict[str, Any]) -> MissionRecord:
        t = now()
        with self._tx() as c:
            # fetchall: SQLite keeps a RETURNING statement open until every row is read
            rows = c.execute(self._q("UPDATE missions SET doc = ?, name = ?, updated_at = ? WHERE id = ? "
                                     "RETURNING created_at"), (dumps(doc), doc.get("name", ""), t, mission_id)).fetchall()
            if not rows:
                raise NotFound(mission_id)
        return MissionRecord(mission_id, doc, rows[0][0], t)

    def delete_mission(self, mission_id: str) -> bool:
        with self._tx() as c:
            c.execute(self._q("DELETE FROM plan_pddl WHERE plan_id IN (SELECT id FROM plans WHERE mission_id = ?)"),
                      (mission_id,))
            c.execute(self._q("DELETE FROM plans WHERE mission_id = ?"), (mission_id,))
            return c.execute(self._q("DELETE FROM missions WHERE id = ?"), (mission_id,)).rowcount > 0

    # -- plans ----------------------------------------------------------------------------------
    def save_plan(self, plan: dict[str, Any], pddl: dict[str, str] | None = None) -> None:
        with self._tx() as c:
            c.execute(self._q(
                "INSERT INTO plans (id, mission_id, status, engine, makespan_s, doc, created_at) "
                "VALUES (?, ?, ?, ?, ?, ?, ?) ON CONFLICT (id) DO UPDATE SET status = excluded.status, "
                "engine = excluded.engine, makespan_s = excluded.makespan_s, doc = excluded.doc"),
                (plan["id"], plan["mission_id"], plan["status"], plan["engine"], plan.get("makespan_s"),
                 dumps(plan), plan.get("created_at") or now()))
            if pddl is not None:
                c.execute(self._q(
                    "INSERT INTO plan_pddl (plan_id, domain, problem, plan, engine_plan) VALUES (?, ?, ?, ?, ?) "
                    "ON CONFLICT (plan_id) DO UPDATE SET domain = excluded.domain, problem = excluded.problem, "
                    "plan = excluded.plan, engine_plan = excluded.engine_plan"),
                    (plan["id"], pddl.get("domain"), pddl.get("problem"), pddl.get("plan"), pddl.get("engine_plan")))

    def get_plan(self, plan_id: str) -> dict[str, Any] | None:
        r = self._row("SELECT doc FROM plans WHERE id = ?", (plan_id,))
        return json.loads(r[0]) if r else None

    def get_pddl(self, plan_id: str) -> dict[str, str] | None:
        r = self._row("SELECT domain, problem, plan, engine_plan FROM plan_pddl WHERE plan_id = ?", (plan_id,))
        if not r:
            return None
        keys = ("domain", "problem", "plan", "engine_plan")
        return {k: v for k, v in zip(keys, r, strict=True) if v is not None}

    def list_plans(self, mission_id: str) -> list[dict[str, Any]]:
        rows = self._rows("SELECT id, status, engine, makespan_s, created_at, doc FROM plans WHERE mission_id = ? "
                          "ORDER BY created_at DESC, id", (mission_id,))
        out = []
        for r in rows:
            doc = json.loads(r[5])
            out.append({"id": r[0], "mission_id": mission_id, "status": r[1], "engine": r[2], "makespan_s": r[3],
                        "created_at": r[4], "lower_bound_s": doc.get("lower_bound_s"),
                        "solve_time_s": doc.get("solve_time_s")})
        return out

    def mark_stale_solves(self) -> int:
        """Plans left 'solving' by a server that died: say so instead of leaving them pending."""
        with self._tx() as c:
            rows = c.execute(self._q("SELECT id, doc FROM plans WHERE status = 'solving'" + self.row_lock)).fetchall()
            for pid, doc in rows:
                d = json.loads(doc)
                d.update(status="error", message=INTERRUPTED)
                c.execute(self._q("UPDATE plans SET status = 'error', doc = ? WHERE id = ?"), (dumps(d), pid))
        return len(rows)

    # -- executions -----------------------------------------------------------------------------
    _EXEC = "SELECT id, plan_id, status, state, created_at, updated_at, summary, ratios FROM executions"

    def save_execution(self, rec: ExecutionRecord, events: list[dict[str, Any]] | None = None) -> None:
        with self._tx() as c:
            if events:
                self._append(c, rec.id, events)
            c.execute(self._q(
                "INSERT INTO executions (id, plan_id, status, state, created_at, updated_at, summary, ratios) "
                "VALUES (?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT (id) DO UPDATE SET plan_id = excluded.plan_id, "
                "status = excluded.status, state = excluded.state, updated_at = excluded.updated_at, "
                "summary = excluded.summary, ratios = excluded.ratios"),
                (rec.id, rec.plan_id, rec.status, dumps(rec.state), rec.created_at, rec.updated_at,
                 None if rec.summary is None else dumps(rec.summary),
                 None if rec.ratios is None else dumps(rec.ratios)))

    @staticmethod
    def _record(r: Any) -> ExecutionRecord:
        return ExecutionRecord(r[0], r[1], r[2], json.loads(r[3]), r[4], r[5],
                               json.loads(r[6]) if r[6] else None, json.loads(r[7]) if r[7] else None)

    def get_execution(self, execution_id: str) -> ExecutionRecord | None:
        r = self._row(self._EXEC + " WHERE id = ?", (execution_id,))
        return self._record(r) if r else None

    def list_executions(self, status: str | None = None) -> list[ExecutionRecord]:
        rows = (self._rows(self._EXEC + " WHERE status = ? ORDER BY created_at, id", (status,)) if status
                else self._rows(self._EXEC + " ORDER BY created_at, id"))
        return [self._record(r) for r in rows]

    def list_execution_summaries(self, status: str | None = None, limit: int = 10000,
                                 offset: int = 0) -> list[ExecutionSummaryRow]:
        # the state column is read only for rows written before summaries were kept
        sql = ("SELECT id, plan_id, status, created_at, updated_at, summary, "
               "CASE WHEN summary IS NULL THEN state END FROM executions")
        page = " ORDER BY created_at DESC, id LIMIT ? OFFSET ?"
        limit, offset = max(0, min(int(limit), MAX_SEQ)), max(0, min(int(offset), MAX_SEQ))
        rows = (self._rows(sql + " WHERE status = ?" + page, (status, limit, offset)) if status
                else self._rows(sql + page, (limit, offset)))
        return [ExecutionSummaryRow(r[0], r[1], r[2], json.loads(r[5]) if r[5] else _legacy_summary(r[6]),
                                    r[3], r[4]) for r in rows]

    def execution_ratios(self) -> list[dict[str, Any]]:
        rows = self._rows("SELECT ratios, CASE WHEN ratios IS NULL THEN state END FROM executions "
                          "WHERE status <> 'running'")
        return [{"ratios": json.loads(r[0])} if r[0] else {"records": json.loads(r[1]).get("records") or []}
                for r in rows]

    def _append(self, c: Any, execution_id: str, events: list[dict[str, Any]]) -> None:
        self._lock_events(c, execution_id)
        if all("seq" in e for e in events):
            rows = [(execution_id, int(e["seq"]), dumps({k: v for k, v in e.items() if k != "seq"}))
                    for e in events]
        else:
            start = c.execute(self._q("SELECT COALESCE(MAX(seq), 0) FROM execution_events WHERE execution_id = ?"),
                              (execution_id,)).fetchone()[0]
            rows = [(execution_id, start + i + 1, dumps(e)) for i, e in enumerate(events)]
        c.executemany(self._q("INSERT INTO execution_events (execution_id, seq, doc) VALUES (?, ?, ?) "
                              "ON CONFLICT (execution_id, seq) DO NOTHING"), rows)

    def append_events(self, execution_id: str, events: list[dict[str, Any]]) -> None:
        if not events:
            return
        with self._tx() as c:
            self._append(c, execution_id, events)

    def list_events(self, execution_id: str, after: int = 0, limit: int = 10000) -> list[dict[str, Any]]:
        # seq is a 64-bit integer in both stores: a larger `after` means nothing after it
        after = max(0, min(int(after), MAX_SEQ))
        limit = max(0, min(int(limit), MAX_SEQ))
        rows = self._rows("SELECT seq, doc FROM execution_events WHERE execution_id = ? AND seq > ? "
                          "ORDER BY seq LIMIT ?", (execution_id, after, limit))
        return [{"seq": r[0], **json.loads(r[1])} for r in rows]

    def truncate_events(self, execution_id: str, after: int) -> int:
        with self._tx() as c:
            return c.execute(self._q("DELETE FROM execution_events WHERE execution_id = ? AND seq > ?"),
                             (execution_id, int(after))).rowcount


MAX_SEQ = 2**63 - 1


def _legacy_summary(state: str | None) -> dict[str, Any]:
    st = json.loads(state) if state else {}
    return {k: st.get(k) for k in ("sim_time_s", "sea", "time_scale", "seed", "progress")}


def run_script(c: Any, sql: str) -> None:
    """A migration statement by statement inside the open transaction (executescript would commit)."""
    for stmt in _statements(sql):
        c.execute(stmt)


def _statements(sql: str) -> Iterator[str]:
    return (s.strip() for s in sql.split(";") if s.strip())
