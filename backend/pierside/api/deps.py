"""Typed dependencies for the routes: the app's state, the store, the caller's role."""

from __future__ import annotations

import hmac
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

from fastapi import Depends, HTTPException, Request, WebSocket, status

from ..config import Settings
from ..store import Store
from .bus import EventBus
from .solver_pool import SolverPool

Role = Literal["operator", "observer", "anonymous"]


@dataclass
class AppState:
    settings: Settings
    store: Store
    bus: EventBus
    pool: SolverPool
    # the execution manager (pierside.execution.manager.ExecutionManager), set at start-up
    executions: Any = None
    extra: dict[str, Any] = field(default_factory=dict)


def _state_of(app: Any) -> AppState:
    return app.state.pierside


def get_state(request: Request) -> AppState:
    return _state_of(request.app)


def get_store(request: Request) -> Store:
    return _state_of(request.app).store


State = Annotated[AppState, Depends(get_state)]
StoreDep = Annotated[Store, Depends(get_store)]


def role_for_token(settings: Settings, token: str | None) -> Role:
    if not token:
        return "anonymous"
    # constant-time comparisons, both always evaluated
    is_op = hmac.compare_digest(token.encode(), settings.operator_token.encode())
    is_obs = bool(settings.observer_token) and hmac.compare_digest(
        token.encode(), (settings.observer_token or "").encode())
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


def websocket_role(ws: WebSocket) -> Role:
    token = _bearer(ws.headers.get("authorization")) or ws.query_params.get("token")
    return role_for_token(_state_of(ws.app).settings, token)


RoleDep = Annotated[Role, Depends(get_role)]
Operator = Depends(require_operator)
