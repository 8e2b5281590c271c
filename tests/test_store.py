"""The Store protocol on both backends: SQLite in a tmp dir, PostgreSQL on a server this session starts."""

from __future__ import annotations

import contextlib
import sqlite3
import threading
from collections.abc import Callable, Iterator

import pg_cluster
import psycopg
import pytest
from requirements import require

from pierside.store import ExecutionRecord, NotFound, open_store
from pierside.store.migrations import MIGRATIONS, MIGRATIONS_BY_DIALECT, POSTGRES_MIGRATIONS
from pierside.store.postgres import PostgresStore
from pierside.store.sqlite import SqliteStore

LATEST = MIGRATIONS[-1][0]


@pytest.fixture(params=["sqlite", "postgres"])
def backend(request, tmp_path) -> Iterator[tuple[str, Callable[[], object], object]]:
    """(kind, open(), raw location): open() gives a new store object on the same data."""
    if request.param == "sqlite":
        path = tmp_path / "pierside.sqlite3"
        yield "sqlite", (lambda: SqliteStore(path)), path
    else:
        url = pg_cluster.fresh_database()
        yield "postgres", (lambda: PostgresStore(url)), url
        pg_cluster.drop_database(url)


@pytest.fixture
def store(backend):
    s = backend[1]()
    yield s
    s.close()


def mission(name: str = "m", n: int = 1) -> dict:
    return {"name": name, "vehicles": [{"id": f"v{i}", "depot": [-8.7, 41.18], "speed_mps": 1.0,
                                        "battery_wh": 700.0} for i in range(n)], "tasks": []}


def plan(pid: str, mid: str, status: str = "solved", makespan: float | None = 1234.5678901234) -> dict:
    return {"id": pid, "mission_id": mid, "status": status, "engine": "fleet", "makespan_s": makespan,
            "solve_time_s": 0.25, "lower_bound_s": 1000.0, "created_at": "2026-01-01T00:00:00"}


def test_migration_lists_stay_in_step():
    assert [v for v, _ in MIGRATIONS] == [v for v, _ in POSTGRES_MIGRATIONS]
    assert [v for v, _ in MIGRATIONS] == list(range(1, len(MIGRATIONS) + 1))
    assert set(MIGRATIONS_BY_DIALECT) == {"sqlite", "postgres"}


def test_open_store_picks_the_backend(tmp_path):
    require("postgresql")
    s = open_store(tmp_path, None)
    assert isinstance(s, SqliteStore)
    s.close()
    url = pg_cluster.fresh_database()
    try:
        p = open_store(tmp_path / "unused", url)
        assert isinstance(p, PostgresStore) and p.schema_version == LATEST
        p.close()
        assert not (tmp_path / "unused").exists()
    finally:
        pg_cluster.drop_database(url)


def test_mission_crud(store):
    assert store.schema_version == LATEST
    assert store.list_missions() == []
    a = store.create_mission("m-a", mission("alpha"))
    store.create_mission("m-b", mission("beta", 2))
    assert store.get_mission("m-a").doc == mission("alpha")
    assert a.created_at == a.updated_at
    assert {r.id for r in store.list_missions()} == {"m-a", "m-b"}
    assert len(store.list_missions(limit=1)) == 1
    assert len(store.list_missions(limit=10, offset=1)) == 1
    up = store.update_mission("m-a", mission("alpha-2", 3))
    assert up.created_at == a.created_at and up.updated_at >= a.updated_at
    assert store.get_mission("m-a").doc["name"] == "alpha-2"
    with pytest.raises(NotFound):
        store.update_mission("m-none", mission())
    assert store.get_mission("m-none") is None
    # a second mission with the same id is refused and the first is unchanged
    with pytest.raises(Exception):  # noqa: B017 (sqlite3.IntegrityError / psycopg.IntegrityError)
        store.create_mission("m-b", mission("clobber"))
    assert store.get_mission("m-b").doc == mission("beta", 2)
    store.save_plan(plan("p-1", "m-a"), {"domain": "(define)", "problem": "(p)"})
    assert store.delete_mission("m-a") is True
    assert store.delete_mission("m-a") is False
    assert store.get_mission("m-a") is None
    assert store.get_plan("p-1") is None and store.list_plans("m-a") == []
    assert [r.id for r in store.list_missions()] == ["m-b"]


def test_plans_save_update_list_and_pddl(store):
    store.create_mission("m-1", mission())
    store.create_mission("m-2", mission())
    store.save_plan({"id": "p-1", "mission_id": "m-1", "status": "solving", "engine": "lpg", "solve_time_s": 0.0})
    store.save_plan(plan("p-2", "m-1", "unsolvable", None) | {"created_at": "2099-01-02T00:00:00"})
    store.save_plan(plan("p-3", "m-2"))
    assert store.get_plan("p-1")["status"] == "solving"
    store.save_plan(plan("p-1", "m-1"), {"domain": "D", "problem": "P", "engine_plan": "E"})
    got = store.get_plan("p-1")
    assert got["status"] == "solved" and got["makespan_s"] == pytest.approx(1234.5678901234, abs=1e-9)
    assert store.get_pddl("p-1") == {"domain": "D", "problem": "P", "engine_plan": "E"}
    assert store.get_pddl("p-2") is None and store.get_plan("p-nope") is None
    listed = store.list_plans("m-1")
    assert [p["id"] for p in listed] == ["p-2", "p-1"]  # newest first
    assert listed[1]["makespan_s"] == pytest.approx(1234.5678901234, abs=1e-9)  # full double precision
    assert listed[1]["lower_bound_s"] == 1000.0 and listed[1]["solve_time_s"] == 0.25
    assert listed[0]["status"] == "unsolvable" and listed[0]["makespan_s"] is None
    assert [p["id"] for p in store.list_plans("m-2")] == ["p-3"]
    store.save_plan(plan("p-1", "m-1"), {"domain": "D2", "problem": "P2", "plan": "X"})
    assert store.get_pddl("p-1") == {"domain": "D2", "problem": "P2", "plan": "X"}


def test_mark_stale_solves(store):
    store.create_mission("m-1", mission())
    store.save_plan({"id": "p-s1", "mission_id": "m-1", "status": "solving", "engine": "lpg", "solve_time_s": 0.0})
    store.save_plan({"id": "p-s2", "mission_id": "m-1", "status": "solving", "engine": "fleet", "solve_time_s": 0.0})
    store.save_plan(plan("p-ok", "m-1"))
    assert store.mark_stale_solves() == 2
    for pid in ("p-s1", "p-s2"):
        d = store.get_plan(pid)
        assert d["status"] == "error" and "interrupted" in d["message"]
    assert {p["status"] for p in store.list_plans("m-1")} == {"error", "solved"}
    assert store.get_plan("p-ok")["status"] == "solved"
    assert store.mark_stale_solves() == 0


def test_a_failing_write_leaves_nothing_half_written(store):
    store.create_mission("m-1", mission())
    # the plan row goes in first, then the PDDL row fails to bind: the whole call must roll back
    with pytest.raises((sqlite3.Error, psycopg.Error, TypeError, ValueError)):
        store.save_plan(plan("p-1", "m-1"), {"domain": {"not": "text"}, "problem": "P"})  # type: ignore[dict-item]
    assert store.get_plan("p-1") is None and store.list_plans("m-1") == []
    assert store.get_pddl("p-1") is None
    # an exception in the middle of a transaction undoes the statements before it
    with pytest.raises(RuntimeError), store._tx() as c:  # noqa: SLF001
        sql = ("INSERT INTO missions (id, name, doc, created_at, updated_at) VALUES "
               + ("(?, ?, ?, ?, ?)" if isinstance(store, SqliteStore) else "(%s, %s, %s, %s, %s)"))
        c.execute(sql, ("m-half", "half", "{}", "t", "t"))
        raise RuntimeError("boom")
    assert store.get_mission("m-half") is None
    # a non-JSON value (NaN) is refused before anything is written
    with pytest.raises(ValueError):
        store.update_mission("m-1", {"name": "nan", "x": float("nan")})
    assert store.get_mission("m-1").doc == mission()
    # and the store still works afterwards
    store.save_plan(plan("p-2", "m-1"))
    assert store.get_plan("p-2")["status"] == "solved"


def test_executions_and_events_in_order(store):
    rec = ExecutionRecord("e-1", "p-1", "running", {"sim_time_s": 0.0}, "2026-01-01T00:00:00", "2026-01-01T00:00:00")
    store.save_execution(rec)
    store.save_execution(ExecutionRecord("e-2", "p-1", "done", {}, "2026-01-01T00:00:01", "2026-01-01T00:00:01"))
    rec.status, rec.state, rec.updated_at = "aborted", {"sim_time_s": 42.5, "vehicles": {"a": 1}}, "2026-01-01T01:00:00"
    store.save_execution(rec)
    got = store.get_execution("e-1")
    assert got.status == "aborted" and got.state == {"sim_time_s": 42.5, "vehicles": {"a": 1}}
    assert got.created_at == "2026-01-01T00:00:00" and got.updated_at == "2026-01-01T01:00:00"
    assert store.get_execution("e-none") is None
    assert [e.id for e in store.list_executions()] == ["e-1", "e-2"]
    assert [e.id for e in store.list_executions("done")] == ["e-2"]

    store.append_events("e-1", [{"type": "event", "n": i} for i in range(3)])
    store.append_events("e-1", [])
    store.append_events("e-1", [{"type": "event", "n": 3}])
    store.append_events("e-2", [{"type": "done"}])
    evs = store.list_events("e-1")
    assert [e["seq"] for e in evs] == [1, 2, 3, 4] and [e["n"] for e in evs] == [0, 1, 2, 3]
    assert [e["n"] for e in store.list_events("e-1", after=2)] == [2, 3]
    assert [e["n"] for e in store.list_events("e-1", after=1, limit=2)] == [1, 2]
    assert store.list_events("e-2") == [{"seq": 1, "type": "done"}]


def test_snapshots_summaries_and_events_at_their_seq(store):
    """A snapshot and the events before it in one write; events stored at the seq they carry (a
    retried write stores nothing twice); a restart drops what came after the snapshot; listing
    reads the summary column alone; finished executions give their ratios."""
    evs = [{"type": "event", "seq": i, "n": i} for i in (1, 2, 3)]
    rec = ExecutionRecord("e-s", "p-1", "running", {"seq": 3, "big": "x" * 1000}, "2026-01-01T00:00:00",
                          "2026-01-01T00:00:00", {"sim_time_s": 4.0, "sea": "calm"})
    store.save_execution(rec, evs)
    store.save_execution(rec, evs)  # the same write again: nothing doubled
    store.append_events("e-s", [{"type": "event", "seq": 4, "n": 4}, {"type": "event", "seq": 5, "n": 5}])
    assert [e["seq"] for e in store.list_events("e-s")] == [1, 2, 3, 4, 5]
    assert store.list_events("e-s")[0] == {"seq": 1, "type": "event", "n": 1}
    assert store.truncate_events("e-s", 3) == 2
    assert [e["seq"] for e in store.list_events("e-s")] == [1, 2, 3]
    assert store.list_events("e-s", after=2**63 - 1) == [] and store.list_events("e-s", after=10**30) == []
    assert store.get_execution("e-s").summary == {"sim_time_s": 4.0, "sea": "calm"}
    store.save_execution(ExecutionRecord("e-t", "p-1", "done", {"records": []}, "2026-01-01T00:00:01",
                                         "2026-01-01T00:00:01", {"sim_time_s": 9.0}, {"move": [1.5, 2.0]}))
    store.save_execution(ExecutionRecord("e-old", "p-1", "done", {"sim_time_s": 2.0, "records": [{"x": 1}]},
                                         "2026-01-01T00:00:02", "2026-01-01T00:00:02"))
    rows = store.list_execution_summaries()
    assert [r.id for r in rows] == ["e-old", "e-t", "e-s"]  # newest first
    assert rows[1].summary == {"sim_time_s": 9.0} and rows[0].summary["sim_time_s"] == 2.0  # a row without one
    assert [r.id for r in store.list_execution_summaries("running")] == ["e-s"]
    assert sorted(store.execution_ratios(), key=str) == sorted([{"ratios": {"move": [1.5, 2.0]}},
                                                                 {"records": [{"x": 1}]}], key=str)


def test_concurrent_appends_keep_one_sequence(store):
    """Threads appending to one execution get distinct, gap-free seqs; each batch stays contiguous."""
    errors: list[BaseException] = []

    def worker(k: int) -> None:
        try:
            for j in range(15):
                store.append_events("e-c", [{"w": k, "j": j, "part": p} for p in range(2)])
        except BaseException as e:  # noqa: BLE001
            errors.append(e)

    threads = [threading.Thread(target=worker, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    assert not errors
    evs = store.list_events("e-c")
    assert [e["seq"] for e in evs] == list(range(1, 4 * 15 * 2 + 1))
    for a, b in zip(evs[::2], evs[1::2], strict=True):
        assert (a["w"], a["j"], a["part"]) == (b["w"], b["j"], 0) and b["part"] == 1
    for k in range(4):
        assert [e["j"] for e in evs if e["w"] == k and e["part"] == 0] == list(range(15))


def _seed_version_1(kind: str, where) -> None:
    """Lay down the schema as migration 1 left it, with data in it."""
    v1 = dict(MIGRATIONS_BY_DIALECT[kind])[1]
    stmts = [s.strip() for s in v1.split(";") if s.strip()]
    if kind == "sqlite":
        conn = sqlite3.connect(where)
        for s in stmts:
            conn.execute(s)
        conn.execute("CREATE TABLE schema_version (version INTEGER NOT NULL)")
        conn.execute("INSERT INTO schema_version VALUES (1)")
        conn.execute("INSERT INTO missions VALUES ('m-old', 'old', '{\"name\": \"old\"}', 't0', 't0')")
        conn.execute("INSERT INTO plans VALUES ('p-old', 'm-old', 'solved', 'lpg', 10.5, "
                     "'{\"id\": \"p-old\", \"mission_id\": \"m-old\", \"status\": \"solved\", \"engine\": \"lpg\"}', 't0')")
        conn.execute("INSERT INTO plan_pddl VALUES ('p-old', 'D', 'P', 'PLAN')")
        conn.commit()
        conn.close()
    else:
        with psycopg.connect(where, autocommit=True) as conn:
            for s in stmts:
                conn.execute(s)
            conn.execute("CREATE TABLE schema_version (version INTEGER NOT NULL)")
            conn.execute("INSERT INTO schema_version VALUES (1)")
            conn.execute("INSERT INTO missions VALUES ('m-old', 'old', '{\"name\": \"old\"}', 't0', 't0')")
            conn.execute("INSERT INTO plans VALUES ('p-old', 'm-old', 'solved', 'lpg', 10.5, "
                         "'{\"id\": \"p-old\", \"mission_id\": \"m-old\", \"status\": \"solved\", \"engine\": \"lpg\"}', 't0')")
            conn.execute("INSERT INTO plan_pddl VALUES ('p-old', 'D', 'P', 'PLAN')")


def test_migrates_an_older_schema_up(backend):
    kind, opener, where = backend
    _seed_version_1(kind, where)
    s = opener()
    try:
        assert s.schema_version == LATEST
        assert s.get_mission("m-old").doc == {"name": "old"}
        assert s.get_pddl("p-old") == {"domain": "D", "problem": "P", "plan": "PLAN"}
        # what migrations 2 and 3 added works
        s.save_plan(s.get_plan("p-old"), {"domain": "D", "problem": "P", "engine_plan": "E"})
        assert s.get_pddl("p-old")["engine_plan"] == "E"
        s.append_events("e-1", [{"type": "event"}])
        assert s.list_events("e-1")[0]["seq"] == 1
    finally:
        s.close()
    # opening again migrates nothing and loses nothing
    s2 = opener()
    try:
        assert s2.schema_version == LATEST
        assert s2.list_events("e-1") == [{"seq": 1, "type": "event"}]
        assert [m.id for m in s2.list_missions()] == ["m-old"]
    finally:
        s2.close()


def test_data_survives_reopening(backend):
    _, opener, _ = backend
    s = opener()
    s.create_mission("m-1", mission("keep"))
    s.save_plan(plan("p-1", "m-1"), {"domain": "D", "problem": "P"})
    s.close()
    s2 = opener()
    try:
        assert s2.get_mission("m-1").doc == mission("keep")
        assert s2.get_plan("p-1")["status"] == "solved"
        assert s2.get_pddl("p-1") == {"domain": "D", "problem": "P"}
    finally:
        s2.close()


def test_postgres_two_stores_migrate_one_database_at_once():
    require("postgresql")
    url = pg_cluster.fresh_database()
    out: list[object] = []
    try:
        def opener() -> None:
            try:
                out.append(PostgresStore(url))
            except BaseException as e:  # noqa: BLE001
                out.append(e)

        ts = [threading.Thread(target=opener) for _ in range(3)]
        for t in ts:
            t.start()
        for t in ts:
            t.join(60)
        assert all(isinstance(s, PostgresStore) and s.schema_version == LATEST for s in out), out
        with psycopg.connect(url) as conn:
            assert conn.execute("SELECT count(*), max(version) FROM schema_version").fetchone() == (1, LATEST)
    finally:
        for s in out:
            if isinstance(s, PostgresStore):
                s.close()
        pg_cluster.drop_database(url)


def test_postgres_store_recovers_after_its_connections_are_killed():
    require("postgresql")
    url = pg_cluster.fresh_database()
    s = PostgresStore(url)
    try:
        s.create_mission("m-1", mission())
        with psycopg.connect(pg_cluster.cluster().url(), autocommit=True) as admin:
            admin.execute("SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                          "WHERE datname = %s AND pid <> pg_backend_pid()", (url.rsplit("/", 1)[1],))
        # the pooled connection is dead: the first call may fail, the store must not stay broken
        with contextlib.suppress(psycopg.OperationalError):
            s.get_mission("m-1")
        assert s.get_mission("m-1").doc == mission()
    finally:
        s.close()
        pg_cluster.drop_database(url)
