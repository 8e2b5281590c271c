"""The FastAPI application: routes, state, static console, and the guards around them."""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import logging
import threading
from collections.abc import AsyncIterator
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.types import ASGIApp, Receive, Scope, Send

from .. import __version__
from ..config import Settings, load_settings
from ..store import open_store
from .bus import EventBus
from .deps import AppState
from .routes import missions, plans, system, tools
from .solver_pool import SolverPool, warm_up

log = logging.getLogger("pierside")
MAX_BODY_BYTES = 8 * 1024 * 1024

SECURITY_HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Referrer-Policy": "no-referrer",
    "Cross-Origin-Opener-Policy": "same-origin",
    "Cross-Origin-Resource-Policy": "same-origin",
    # the console loads nothing from elsewhere, and this keeps it so
    "Content-Security-Policy": (
        "default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; "
        "connect-src 'self' ws: wss:; font-src 'self' data:; object-src 'none'; frame-ancestors 'none'; "
        "base-uri 'self'"
    ),
}


class GuardMiddleware:
    """Refuses oversized bodies before they are read, and adds the security headers."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > MAX_BODY_BYTES):
            resp = JSONResponse({"detail": f"request body larger than {MAX_BODY_BYTES} bytes"}, status_code=413)
            await resp(scope, receive, send)
            return
        seen = 0

        async def limited_receive():  # chunked bodies have no length header: count them
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > MAX_BODY_BYTES:
                    raise _TooLarge
            return msg

        async def send_with_headers(msg):
            if msg["type"] == "http.response.start":
                hs = list(msg.get("headers") or [])
                have = {k.lower() for k, _ in hs}
                for k, v in SECURITY_HEADERS.items():
                    if k.lower().encode() not in have:
                        hs.append((k.lower().encode(), v.encode()))
                msg = {**msg, "headers": hs}
            await send(msg)

        try:
            await self.app(scope, limited_receive, send_with_headers)
        except _TooLarge:
            resp = JSONResponse({"detail": f"request body larger than {MAX_BODY_BYTES} bytes"}, status_code=413)
            await resp(scope, receive, send_with_headers)


class _TooLarge(Exception):
    pass


def _execution_module():
    try:
        return importlib.import_module("pierside.execution.manager"), importlib.import_module(
            "pierside.api.routes.executions")
    except ImportError as e:
        log.warning("execution support not loaded: %s", e)
        return None, None


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or load_settings()
    manager_mod, exec_routes = _execution_module()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = open_store(settings.data_dir, settings.database_url)
        stale = store.mark_stale_solves()
        if stale:
            log.warning("marked %d interrupted solve(s) from a previous run", stale)
        bus = EventBus()
        bus.bind(asyncio.get_running_loop())
        state = AppState(settings=settings, store=store, bus=bus,
                         pool=SolverPool(settings.max_solves, settings.max_queue))
        app.state.pierside = state
        threading.Thread(target=warm_up, daemon=True, name="forkserver-warm-up").start()
        if manager_mod is not None:
            state.executions = manager_mod.ExecutionManager(state)
            await state.executions.startup()
        try:
            yield
        finally:
            if state.executions is not None:
                await state.executions.shutdown()
            store.close()

    app = FastAPI(
        title="Pierside",
        version=__version__,
        description=(
            "Mixed-initiative planning and control for AUV fleets. Units: metres, seconds, watts, watt-hours; "
            "coordinates WGS84 [lon, lat]. Mutating requests need `Authorization: Bearer <operator token>`."
        ),
        lifespan=lifespan,
    )

    @app.exception_handler(RequestValidationError)
    async def invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        # the default handler echoes inputs that may not be JSON-serialisable (NaN, bytes)
        errors = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", "")}
                  for e in exc.errors()]
        return JSONResponse({"detail": errors}, status_code=422)

    for r in (system.router, missions.router, plans.router, tools.router):
        app.include_router(r)
    if exec_routes is not None:
        app.include_router(exec_routes.router)
    _mount_console(app, settings.frontend_dist)
    app.add_middleware(GuardMiddleware)
    return app


def _mount_console(app: FastAPI, dist: Path | None) -> None:
    if dist is not None and (dist / "index.html").is_file():
        app.mount("/", StaticFiles(directory=dist, html=True), name="console")
        return

    @app.get("/", include_in_schema=False)
    async def no_console() -> HTMLResponse:
        return HTMLResponse("<!doctype html><title>Pierside</title><h1>Pierside API</h1>"
                            "<p>The console is not built: run <code>make frontend</code>. "
                            "The API is at <a href='/docs'>/docs</a>.</p>")
