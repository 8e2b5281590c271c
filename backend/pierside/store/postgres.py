"""PostgreSQL store: the same Store as SqliteStore, for a deployment that keeps its data in a server.

psycopg 3, a small bounded pool of connections (one per thread at a time), every method one
transaction, the numbered migrations of `migrations.POSTGRES_MIGRATIONS` applied at start under an
advisory lock (two servers starting together do not both migrate). Documents are kept as JSON text,
exactly as SqliteStore keeps them, so a store can be moved between the two by copying rows.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from collections.abc import Iterator
from contextlib import contextmanager

import psycopg

from .base import NotFound
from .migrations import POSTGRES_MIGRATIONS
from .sql import SqlStore

# any constant: the key of the advisory lock that serialises migrations
_MIGRATION_LOCK = 0x50494552  # "PIER"
POOL_SIZE = 8
CONNECT_TIMEOUT_S = 10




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


class PostgresStore(SqlStore):
    param = "%s"
    row_lock = " FOR UPDATE"

    def __init__(self, database_url: str, *, pool_size: int = POOL_SIZE) -> None:
        self.database_url = database_url
        self._pool = _Pool(database_url, pool_size)
        with self._tx() as c:
            c.execute("SELECT pg_advisory_xact_lock(%s)", (_MIGRATION_LOCK,))
            self.schema_version = self._migrate(c, POSTGRES_MIGRATIONS)

    # -- plumbing -------------------------------------------------------------------------------
    @contextmanager
    def _tx(self) -> Iterator[psycopg.Cursor]:
        with self._pool.connection() as conn, conn.transaction(), conn.cursor() as cur:
            yield cur

    def close(self) -> None:
        self._pool.close()

    @contextmanager
    def _read(self) -> Iterator[psycopg.Cursor]:
        with self._tx() as cur:
            yield cur

    def _lock_events(self, c: psycopg.Cursor, execution_id: str) -> None:
        # one appender per execution at a time: the next seq is read and written under the lock
        c.execute("SELECT pg_advisory_xact_lock(hashtext(%s))", (execution_id,))


__all__ = ["PostgresStore", "NotFound"]
