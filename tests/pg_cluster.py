"""A throw-away PostgreSQL server for the tests, started once per test session on 127.0.0.1.

Debian's initdb/pg_ctl (/usr/lib/postgresql/*/bin), a cluster in a temporary directory, a free
port, trust authentication on loopback only, fsync off. initdb refuses to run as root, so as root
the cluster belongs to the `postgres` user (created if missing). Without the binaries the tests
that need it skip with the reason at their start (`require("postgresql")`), except under CI
(CI=true), where a missing PostgreSQL fails them; binaries that are there but cannot start a
server are a failure everywhere.
"""

from __future__ import annotations

import atexit
import contextlib
import glob
import os
import pwd
import shutil
import socket
import subprocess
import tempfile
import threading
import uuid
from pathlib import Path

import pytest
from requirements import require

_lock = threading.Lock()
_server: _Cluster | None = None
_failure: str | None = None


def pg_bindir() -> Path | None:
    for cand in sorted(glob.glob("/usr/lib/postgresql/*/bin"), key=lambda p: int(Path(p).parent.name), reverse=True):
        if Path(cand, "initdb").is_file() and Path(cand, "pg_ctl").is_file():
            return Path(cand)
    initdb = shutil.which("initdb")
    return Path(initdb).resolve().parent if initdb and shutil.which("pg_ctl") else None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Cluster:
    def __init__(self, bindir: Path) -> None:
        self.bindir = bindir
        self.root = Path(tempfile.mkdtemp(prefix="pierside-pg-"))
        self.data = self.root / "data"
        self.port = free_port()
        self.user = None
        if os.geteuid() == 0:
            self.user = "postgres"
            try:
                pwd.getpwnam(self.user)
            except KeyError:
                subprocess.run(["useradd", "--system", "--no-create-home", self.user], check=True)
            pw = pwd.getpwnam(self.user)
            os.chown(self.root, pw.pw_uid, pw.pw_gid)
        self.root.chmod(0o700)

    def _run(self, *cmd: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
        full = [str(self.bindir / cmd[0]), *cmd[1:]]
        if self.user:
            full = ["runuser", "-u", self.user, "--", *full]
        return subprocess.run(full, capture_output=True, text=True, timeout=timeout, cwd=self.root,
                              env={**os.environ, "LC_ALL": "C.UTF-8", "LANG": "C.UTF-8"})

    def start(self) -> None:
        r = self._run("initdb", "-D", str(self.data), "-U", "pierside", "--auth=trust", "-E", "UTF8",
                      "--no-instructions", "-N")
        if r.returncode != 0:
            raise RuntimeError(f"initdb failed: {r.stdout}\n{r.stderr}")
        opts = (f"-c listen_addresses=127.0.0.1 -c port={self.port} -c unix_socket_directories={self.root} "
                "-c fsync=off -c synchronous_commit=off -c full_page_writes=off -c max_connections=200")
        r = self._run("pg_ctl", "-D", str(self.data), "-o", opts, "-l", str(self.root / "log"), "-w", "-t", "60",
                      "start")
        if r.returncode != 0:
            log = (self.root / "log").read_text(errors="replace") if (self.root / "log").exists() else ""
            raise RuntimeError(f"pg_ctl start failed: {r.stdout}\n{r.stderr}\n{log[-2000:]}")

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "stop", timeout=30)
        shutil.rmtree(self.root, ignore_errors=True)

    def url(self, dbname: str = "postgres") -> str:
        return f"postgresql://pierside@127.0.0.1:{self.port}/{dbname}"


def cluster() -> _Cluster:
    """The session's server, started on first use; skips (or fails under CI) without PostgreSQL."""
    global _server, _failure
    require("postgresql")
    with _lock:
        if _server is None and _failure is None:
            bindir = pg_bindir()
            if bindir is None:
                _failure = "initdb is there but pg_ctl is not beside it"
            else:
                c = _Cluster(bindir)
                try:
                    c.start()
                except Exception as e:
                    c.stop()
                    _failure = f"could not start PostgreSQL: {e}"
                else:
                    _server = c
                    atexit.register(c.stop)
        if _server is None:
            pytest.fail(f"PostgreSQL is installed but no server could be started: {_failure}", pytrace=False)
        return _server


def fresh_database() -> str:
    """A new empty database on the session's server; its URL."""
    import psycopg

    c = cluster()
    name = "t_" + uuid.uuid4().hex[:16]
    with psycopg.connect(c.url(), autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    return c.url(name)


def drop_database(url: str) -> None:
    import psycopg

    name = url.rsplit("/", 1)[1]
    with contextlib.suppress(Exception), psycopg.connect(cluster().url(), autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
