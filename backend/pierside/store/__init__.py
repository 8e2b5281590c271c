"""Persistence behind one interface: SQLite by default, PostgreSQL for shared deployments."""

from __future__ import annotations

from pathlib import Path

from .base import ExecutionRecord, MissionRecord, NotFound, Store


def open_store(data_dir: str | Path, database_url: str | None = None) -> Store:
    if database_url and database_url.startswith(("postgres://", "postgresql://")):
        from .postgres import PostgresStore

        return PostgresStore(database_url)
    from .sqlite import SqliteStore

    return SqliteStore(Path(data_dir) / "pierside.sqlite3")


__all__ = ["ExecutionRecord", "MissionRecord", "NotFound", "Store", "open_store"]
