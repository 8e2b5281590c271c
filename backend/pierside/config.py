"""Settings from the environment (contract, "Running")."""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path

LOOPBACK = {"127.0.0.1", "localhost", "::1"}


@dataclass
class Settings:
    host: str = "127.0.0.1"
    port: int = 8000
    data_dir: Path = field(default_factory=lambda: Path("data"))
    operator_token: str = ""
    observer_token: str | None = None
    database_url: str | None = None
    max_solves: int = 2  # solves at once (2 cores)
    max_queue: int = 4  # solves waiting before 503
    max_time_limit_s: float = 300.0
    frontend_dist: Path | None = None
    # where the operator token came from: "environment", "file" (kept from an earlier start) or
    # "generated" (just now, into the data dir). Only a generated token is ever printed.
    token_source: str = "environment"

    @property
    def loopback(self) -> bool:
        return self.host in LOOPBACK or self.host.startswith("127.")


def _token_file(data_dir: Path) -> Path:
    return data_dir / "operator-token"


def load_settings(env: dict[str, str] | None = None) -> Settings:
    env = dict(os.environ if env is None else env)
    data_dir = Path(env.get("PIERSIDE_DATA_DIR", "data")).resolve()
    s = Settings(
        host=env.get("PIERSIDE_HOST", "127.0.0.1"),
        port=int(env.get("PIERSIDE_PORT", "8000")),
        data_dir=data_dir,
        observer_token=env.get("PIERSIDE_OBSERVER_TOKEN") or None,
        database_url=env.get("PIERSIDE_DATABASE_URL") or None,
        max_solves=int(env.get("PIERSIDE_MAX_SOLVES", "2")),
        max_queue=int(env.get("PIERSIDE_MAX_QUEUE", "4")),
    )
    dist = env.get("PIERSIDE_FRONTEND_DIST")
    s.frontend_dist = Path(dist) if dist else Path(__file__).resolve().parents[2] / "frontend" / "dist"
    token = env.get("PIERSIDE_OPERATOR_TOKEN")
    if token:
        s.operator_token = token
    else:
        if not s.loopback:
            raise SystemExit(
                f"refusing to serve on {s.host} without PIERSIDE_OPERATOR_TOKEN: set a token for a non-loopback host"
            )
        s.operator_token, generated = _kept_token(data_dir)
        s.token_source = "generated" if generated else "file"
    return s


def _kept_token(data_dir: Path) -> tuple[str, bool]:
    """A token generated once and kept in the data dir (contract): the same across restarts."""
    f = _token_file(data_dir)
    if f.exists():
        return f.read_text().strip(), False
    data_dir.mkdir(parents=True, exist_ok=True)
    token = secrets.token_urlsafe(24)
    tmp = f.with_suffix(".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as fh:
        fh.write(token + "\n")
    os.replace(tmp, f)
    return token, True
