"""Typed dependencies for the routes: the app's state, the store, the caller's role.

Roles: `operator` (may change things), `observer` (may read), `anonymous`. Tokens come from the
environment (PIERSIDE_OPERATOR_TOKEN, or the one generated into the data dir; PIERSIDE_OBSERVER_TOKEN)
and from `<data dir>/tokens.json`, re-read whenever its modification time or size changes, so tokens
can be added, rotated and revoked without a restart:

    {"operator": ["token", ...], "observer": ["token", ...], "revoked": ["token", ...]}

A token in `revoked` is refused even when it comes from the environment. Tokens shorter than
16 characters in the file are ignored. A file that cannot be read or parsed keeps the last good
reading (and logs why). Every comparison is constant-time over every known token.

On a loopback host anonymous callers may read; on any other host reads need an observer or
operator token (GET /api/health and /api/auth/whoami excepted). Changes always need an operator token.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import logging
import os
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import Depends, HTTPException, Request, WebSocketException, status
from starlette.requests import HTTPConnection

from ..config import Settings
from ..execution.imc_link import ImcLink
from ..execution.manager import ExecutionManager
from ..store import Store
from .bus import EventBus
from .solver_pool import Solves

Role = Literal["operator", "observer", "anonymous"]
TOKENS_FILE = "tokens.json"
MIN_FILE_TOKEN_LEN = 16
log = logging.getLogger("pierside.auth")


@dataclass
class AppState:
    settings: Settings
    store: Store
    bus: EventBus
    pool: Solves  # this process's SolverPool, or the workers' queue (PIERSIDE_CLUSTER)
    executions: ExecutionManager
    # the IMC link to real vehicles, started when PIERSIDE_IMC_PEERS names any (else None)
    imc: ImcLink | None = None


def _state_of(app: Any) -> AppState:
    return app.state.pierside


def get_state(request: Request) -> AppState:
    return _state_of(request.app)


def get_store(request: Request) -> Store:
    return _state_of(request.app).store


State = Annotated[AppState, Depends(get_state)]
StoreDep = Annotated[Store, Depends(get_store)]


# -- tokens ---------------------------------------------------------------------------------------
def _digest(token: str) -> bytes:
    # comparing fixed-length digests keeps a token's length out of the timing too
    return hashlib.sha256(token.encode("utf-8", "surrogatepass")).digest()


@dataclass
class _FileTokens:
    stamp: tuple[int, int] | None = None
    operator: tuple[bytes, ...] = ()
    observer: tuple[bytes, ...] = ()
    revoked: tuple[bytes, ...] = ()


_files: dict[Path, _FileTokens] = {}
_files_lock = threading.Lock()


def _parse_tokens(raw: bytes) -> _FileTokens:
    data = json.loads(raw)
    if not isinstance(data, dict):
        raise ValueError("tokens.json must be an object")
    out = _FileTokens()
    for role in ("operator", "observer", "revoked"):
        items = data.get(role, [])
        if isinstance(items, str):
            items = [items]
        if not isinstance(items, list):
            raise ValueError(f"tokens.json: {role!r} must be a list of strings")
        kept = []
        for t in items:
            if not isinstance(t, str) or (role != "revoked" and len(t.strip()) < MIN_FILE_TOKEN_LEN):
                log.warning("tokens.json: ignoring a %s token that is not a string of %d+ characters",
                            role, MIN_FILE_TOKEN_LEN)
                continue
            kept.append(_digest(t.strip()))
        setattr(out, role, tuple(kept))
    return out


def file_tokens(data_dir: Path) -> _FileTokens:
    """The tokens in `<data_dir>/tokens.json`, re-read when the file changes."""
    path = Path(data_dir) / TOKENS_FILE
    try:
        st = os.stat(path)
        stamp: tuple[int, int] | None = (st.st_mtime_ns, st.st_size)
    except OSError:
        stamp = None
    with _files_lock:
        cur = _files.get(path)
        if cur is not None and cur.stamp == stamp:
            return cur
        if stamp is None:
            new = _FileTokens()
        else:
            try:
                new = _parse_tokens(path.read_bytes())
                new.stamp = stamp
            except (OSError, ValueError) as e:  # json.JSONDecodeError is a ValueError
                log.error("cannot use %s (%s); keeping the tokens read before", path, e)
                new = cur or _FileTokens()
                new.stamp = stamp  # do not re-read a broken file on every request
        _files[path] = new
        return new


def role_for_token(settings: Settings, token: str | None) -> Role:
    if not token:
        return "anonymous"
    d = _digest(token)
    ft = file_tokens(settings.data_dir)
    operators = [_digest(settings.operator_token)] if settings.operator_token else []
    observers = [_digest(settings.observer_token)] if settings.observer_token else []
    # evaluate every comparison whatever matches, so the time taken says nothing about which did
    is_op = is_obs = is_revoked = False
    for known in (*operators, *ft.operator):
        is_op |= hmac.compare_digest(d, known)
    for known in (*observers, *ft.observer):
        is_obs |= hmac.compare_digest(d, known)
    for known in ft.revoked:
        is_revoked |= hmac.compare_digest(d, known)
    if is_revoked:
        return "anonymous"
    if is_op:
        return "operator"
    if is_obs:
        return "observer"
    return "anonymous"


def _bearer(header: str | None) -> str | None:
    if not header:
        return None
    scheme, _, value = header.partition(" ")
    return value.strip() if scheme.lower() == "bearer" and value.strip() else None


def get_role(request: Request) -> Role:
    return role_for_token(_state_of(request.app).settings, _bearer(request.headers.get("authorization")))


def require_operator(request: Request) -> None:
    if get_role(request) != "operator":
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail="this request changes things: send 'Authorization: Bearer <operator token>'",
            headers={"WWW-Authenticate": "Bearer"},
        )


def require_reader(conn: HTTPConnection) -> None:
    """Off loopback, reading needs an observer or operator token (HTTP 401, WebSocket close 1008)."""
    settings = _state_of(conn.app).settings
    if settings.loopback:
        return
    if conn.scope["type"] == "websocket":
        token = _bearer(conn.headers.get("authorization")) or conn.query_params.get("token")
        if role_for_token(settings, token) == "anonymous":
            raise WebSocketException(code=status.WS_1008_POLICY_VIOLATION, reason="a token is needed")
        return
    if role_for_token(settings, _bearer(conn.headers.get("authorization"))) == "anonymous":
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail="this server is not on loopback: send 'Authorization: Bearer <observer or operator token>'",
            headers={"WWW-Authenticate": "Bearer"},
        )


RoleDep = Annotated[Role, Depends(get_role)]
Operator = Depends(require_operator)
Reader = Depends(require_reader)
