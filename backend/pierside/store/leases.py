"""Executions' leases on PostgreSQL: which server drives which execution (migration 5's table).

A lease names its owner (a server process) and when it lapses, on the database's clock, so the
servers' own clocks need not agree. Every call is one statement, one transaction; claiming is an
upsert that succeeds only where no live lease is held, so two servers cannot both take one.
"""

from __future__ import annotations

from .postgres import PostgresStore

_NOW = "EXTRACT(EPOCH FROM clock_timestamp())"


class Leases:
    def __init__(self, store: PostgresStore, owner: str, ttl_s: float) -> None:
        self.store = store
        self.owner = owner
        self.ttl_s = ttl_s

    def claim(self, execution_id: str) -> bool:
        """Take the execution's lease if nobody holds a live one (or this owner does)."""
        with self.store._tx() as c:
            rows = c.execute(
                f"INSERT INTO execution_leases (execution_id, owner, expires_at, renewed_at) "
                f"VALUES (%s, %s, {_NOW} + %s, {_NOW}) ON CONFLICT (execution_id) DO UPDATE "
                f"SET owner = excluded.owner, expires_at = excluded.expires_at, renewed_at = excluded.renewed_at "
                f"WHERE execution_leases.owner = excluded.owner OR execution_leases.expires_at < {_NOW} "
                f"RETURNING execution_id", (execution_id, self.owner, self.ttl_s)).fetchall()
        return bool(rows)

    def renew(self) -> set[str]:
        """Push this owner's leases on; the executions it still holds."""
        with self.store._tx() as c:
            rows = c.execute(f"UPDATE execution_leases SET expires_at = {_NOW} + %s, renewed_at = {_NOW} "
                             f"WHERE owner = %s AND expires_at >= {_NOW} RETURNING execution_id",
                             (self.ttl_s, self.owner)).fetchall()
        return {r[0] for r in rows}

    def lapsed(self) -> list[str]:
        """Running executions nobody drives: their lease lapsed, or they have none and their last
        snapshot is older than a lease (a server killed between starting one and leasing it)."""
        with self.store._tx() as c:
            rows = c.execute(
                f"SELECT e.id FROM executions e LEFT JOIN execution_leases l ON l.execution_id = e.id "
                f"WHERE e.status = 'running' AND ((l.execution_id IS NOT NULL AND l.expires_at < {_NOW}) OR "
                f"(l.execution_id IS NULL AND e.updated_at::timestamptz < clock_timestamp() - make_interval(secs => %s))) "
                f"ORDER BY e.created_at", (self.ttl_s,)).fetchall()
        return [r[0] for r in rows]

    def release(self, execution_ids: list[str] | None = None) -> int:
        """Give leases up (all of this owner's by default): another server may take them at once."""
        with self.store._tx() as c:
            if execution_ids is None:
                return c.execute("DELETE FROM execution_leases WHERE owner = %s", (self.owner,)).rowcount
            return c.execute("DELETE FROM execution_leases WHERE owner = %s AND execution_id = ANY(%s)",
                             (self.owner, list(execution_ids))).rowcount

    def owner_of(self, execution_id: str) -> str | None:
        with self.store._tx() as c:
            row = c.execute(f"SELECT owner FROM execution_leases WHERE execution_id = %s AND expires_at >= {_NOW}",
                            (execution_id,)).fetchone()
        return row[0] if row else None
