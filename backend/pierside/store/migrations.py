"""Numbered schema migrations, applied in order inside one transaction. Only ever append (to
`_STEPS`: both dialects are made from it; `{real}` is each dialect's float type).

4: an execution's summary (what GET /api/executions lists, without parsing its whole state) and
its steps' actual/planned ratios once finished (what the learnt duration factors are made of).

5: executions' leases (several servers on one PostgreSQL database: the server driving an execution
holds its lease and renews it; a lapsed one is taken over). Times are seconds since the epoch on
the database's clock. SQLite gets the table too (one list of steps) and leaves it empty.
"""

_STEPS: list[tuple[int, str]] = [
    (
        1,
        """
        CREATE TABLE missions (
            id TEXT PRIMARY KEY,
            name TEXT NOT NULL,
            doc TEXT NOT NULL,
            created_at TEXT NOT NULL,
            updated_at TEXT NOT NULL
        );
        CREATE TABLE plans (
            id TEXT PRIMARY KEY,
            mission_id TEXT NOT NULL,
            status TEXT NOT NULL,
            engine TEXT NOT NULL,
            makespan_s {real},
            doc TEXT NOT NULL,
            created_at TEXT NOT NULL
        );
        CREATE INDEX plans_by_mission ON plans (mission_id, created_at);
        CREATE TABLE plan_pddl (
            plan_id TEXT PRIMARY KEY,
            domain TEXT,
            problem TEXT,
            plan TEXT
        );
        """,
    ),
    (
        2,
        """
        CREATE TABLE executions (
            id TEXT PRIMARY KEY,
            plan_id TEXT NOT NULL,
            status TEXT NOT NULL,
            state TEXT NOT NULL,
            created_at TEXT NOT NULL,
            updated_at TEXT NOT NULL
        );
        CREATE TABLE execution_events (
            execution_id TEXT NOT NULL,
            seq INTEGER NOT NULL,
            doc TEXT NOT NULL,
            PRIMARY KEY (execution_id, seq)
        );
        """,
    ),
    (
        3,
        """
        ALTER TABLE plan_pddl ADD COLUMN engine_plan TEXT;
        """,
    ),
    (
        4,
        """
        ALTER TABLE executions ADD COLUMN summary TEXT;
        ALTER TABLE executions ADD COLUMN ratios TEXT;
        CREATE INDEX executions_by_created ON executions (created_at);
        """,
    ),
    (
        5,
        """
        CREATE TABLE execution_leases (
            execution_id TEXT PRIMARY KEY,
            owner TEXT NOT NULL,
            expires_at {real} NOT NULL,
            renewed_at {real} NOT NULL
        );
        CREATE INDEX execution_leases_by_owner ON execution_leases (owner);
        """,
    ),
]

# Each dialect's type for a float: REAL is 4 bytes in PostgreSQL, DOUBLE PRECISION keeps what SQLite's
# REAL keeps. One list of steps, written once, so the two schemas cannot drift apart.
_REAL = {"sqlite": "REAL", "postgres": "DOUBLE PRECISION"}


def _dialect(name: str) -> list[tuple[int, str]]:
    return [(n, sql.replace("{real}", _REAL[name])) for n, sql in _STEPS]


MIGRATIONS = _dialect("sqlite")
POSTGRES_MIGRATIONS = _dialect("postgres")

MIGRATIONS_BY_DIALECT: dict[str, list[tuple[int, str]]] = {"sqlite": MIGRATIONS, "postgres": POSTGRES_MIGRATIONS}
