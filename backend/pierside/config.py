"""Settings from the environment (contract, "Running")."""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path

LOOPBACK = {"127.0.0.1", "localhost", "::1"}
# Pierside's own IMC system id: in the CCU block (0x4000-0x5FFF) of the IMC addresses, clear of the
# ccu-lsts-* ids NEPTUS consoles take (0x4000 + 256 * a + b from their IPv4 address)
DEFAULT_IMC_ID = 0x4F50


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
    imc_bind: tuple[str, int] = ("127.0.0.1", 6001)
    imc_peers: list[tuple[str, int]] = field(default_factory=list)  # none: no IMC link is started
    imc_id: int = DEFAULT_IMC_ID
    # several servers and `pierside worker`s on one PostgreSQL database (PIERSIDE_CLUSTER=1): solves
    # are jobs for the workers, the bus fans out through the database, executions are leased
    cluster: bool = False

    @property
    def loopback(self) -> bool:
        return self.host in LOOPBACK or self.host.startswith("127.")


def _address(text: str, name: str) -> tuple[str, int]:
    host, sep, port = text.strip().rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise SystemExit(f"{name}: {text!r} is not a host:port address")
    if not (host in LOOPBACK or host.startswith("127.")):
        raise SystemExit(f"{name}: {text!r} is not on loopback: IMC is taken and sent on 127.0.0.1 only here")
    return host, int(port)


def _imc_settings(env: dict[str, str]) -> tuple[tuple[str, int], list[tuple[str, int]], int]:
    """PIERSIDE_IMC_BIND, PIERSIDE_IMC_PEERS (comma-separated host:port), PIERSIDE_IMC_ID (decimal or 0x..)."""
    bind = _address(env.get("PIERSIDE_IMC_BIND", "127.0.0.1:6001"), "PIERSIDE_IMC_BIND")
    peers = [_address(p, "PIERSIDE_IMC_PEERS") for p in env.get("PIERSIDE_IMC_PEERS", "").split(",") if p.strip()]
    raw = env.get("PIERSIDE_IMC_ID", "").strip()
    try:
        imc_id = int(raw, 0) if raw else DEFAULT_IMC_ID
    except ValueError:
        raise SystemExit(f"PIERSIDE_IMC_ID: {raw!r} is not a number") from None
    if not 0 < imc_id < 0xFFFF:
        raise SystemExit(f"PIERSIDE_IMC_ID: {raw!r} is not an IMC system id (1..0xFFFE)")
    return bind, peers, imc_id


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
    s.imc_bind, s.imc_peers, s.imc_id = _imc_settings(env)
    s.cluster = env.get("PIERSIDE_CLUSTER", "").strip().lower() in ("1", "true", "yes", "on")
    if s.cluster and not (s.database_url or "").startswith(("postgres://", "postgresql://")):
        raise SystemExit("PIERSIDE_CLUSTER needs PIERSIDE_DATABASE_URL=postgresql://... (the servers share it)")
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
