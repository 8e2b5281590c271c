"""The FastAPI application: routes, state, static console, and the guards around them."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
import threading
from collections.abc import AsyncIterator
from pathlib import Path
from typing import TYPE_CHECKING

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Receive, Scope, Send

from .. import __version__
from ..config import Settings, load_settings
from ..execution.fleets import Fleets
from ..execution.imc_link import ImcLink
from ..execution.leased import LeasedExecutionManager
from ..execution.manager import ExecutionManager
from ..store import open_store
from .bus import EventBus
from .deps import AppState, Reader
from .openapi import with_message_schemas
from .planning import PoolPlanner
from .routes import chart, executions, missions, plans, system, systems, tools
from .solver_pool import SolverPool, Solves, warm_up

if TYPE_CHECKING:
    from .cluster import Cluster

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
        too_large = False  # set once the body passed the limit: whatever the app answers then becomes 413
        answered = False

        async def with_headers(msg):
            if msg["type"] == "http.response.start":
                hs = list(msg.get("headers") or [])
                have = {k.lower() for k, _ in hs}
                for k, v in SECURITY_HEADERS.items():
                    if k.lower().encode() not in have:
                        hs.append((k.lower().encode(), v.encode()))
                msg = {**msg, "headers": hs}
            await send(msg)

        async def send_with_headers(msg):
            nonlocal answered
            if too_large:
                # the app's own answer to a body we cut off (FastAPI makes it a 400) is replaced
                if not answered:
                    answered = True
                    await _refuse(scope, with_headers)
                return
            await with_headers(msg)

        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > MAX_BODY_BYTES):
            await _refuse(scope, with_headers)
            return
        seen = 0

        async def limited_receive():  # chunked bodies have no length header: count them
            nonlocal seen, too_large
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > MAX_BODY_BYTES:
                    too_large = True
                    raise _TooLarge
            return msg

        try:
            await self.app(scope, limited_receive, send_with_headers)
        except _TooLarge:
            if not answered:
                answered = True
                await _refuse(scope, with_headers)


async def _refuse(scope: Scope, send: Send) -> None:
    resp = JSONResponse({"detail": f"request body larger than {MAX_BODY_BYTES} bytes"}, status_code=413)

    async def no_body() -> dict:
        return {"type": "http.disconnect"}

    await resp(scope, no_body, send)


class _TooLarge(Exception):
    pass


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or load_settings()

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = open_store(settings.data_dir, settings.database_url)
        # with workers (cluster), a solve left "solving" may be another server's, under way: the
        # workers' reapers answer the ones whose worker died
        stale = 0 if settings.cluster else store.mark_stale_solves()
        if stale:
            log.warning("marked %d interrupted solve(s) from a previous run", stale)
        bus = EventBus()
        bus.bind(asyncio.get_running_loop())
        cluster: Cluster | None = None
        if settings.cluster:
            from .cluster import join as join_cluster  # Procrastinate only where it is used

            assert settings.database_url is not None
            cluster = await join_cluster(store, bus, settings.database_url, settings.max_queue)
        pool: Solves = cluster.pool if cluster else SolverPool(settings.max_solves, settings.max_queue)
        link: ImcLink | None = None
        if settings.imc_peers:  # only then: tests build many apps, none may take the IMC port by accident
            link = ImcLink(settings.imc_bind, settings.imc_peers, settings.imc_id)
            try:
                await link.start()
            except (OSError, ValueError) as e:
                store.close()
                raise SystemExit(f"cannot take IMC on {settings.imc_bind[0]}:{settings.imc_bind[1]}: {e}") from e
        # the executive gets its parts here; it knows nothing of the api
        parts = dict(store=store, publisher=bus, planner=PoolPlanner(store, bus, pool), fleets=Fleets(link),
                     max_time_limit_s=settings.max_time_limit_s)
        executions = (LeasedExecutionManager(leases=cluster.leases, **parts) if cluster
                      else ExecutionManager(**parts))
        state = AppState(settings=settings, store=store, bus=bus, pool=pool, executions=executions, imc=link)
        app.state.pierside = state
        if cluster is None:  # with workers, this server solves nothing itself
            threading.Thread(target=warm_up, daemon=True, name="forkserver-warm-up").start()
        await executions.startup()
        try:
            yield
        finally:
            await executions.shutdown()
            if cluster is not None:
                await cluster.close()
            if link is not None:
                await link.close()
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
        errors = [{"loc": _precise_loc(list(e.get("loc", ())), e.get("msg", "")), "msg": e.get("msg", ""),
                   "type": e.get("type", "")} for e in exc.errors()]
        return JSONResponse({"detail": errors}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        # FastAPI answers a body it cannot even decode (not UTF-8, ...) with a bare 400; the contract
        # answers every invalid input with 422 naming the field: here, the body
        if exc.status_code == 400 and exc.detail == "There was an error parsing the body":
            return JSONResponse({"detail": [{"loc": ["body"], "msg": "the body is not valid JSON text",
                                             "type": "json_invalid"}]}, status_code=422)
        return await http_exception_handler(request, exc)

    # system's routes choose their own guard (health and whoami stay open); the rest need a reader off loopback
    app.include_router(system.router)
    for r in (missions.router, plans.router, tools.router, chart.router, executions.router, systems.router):
        app.include_router(r, dependencies=[Reader])
    with_message_schemas(app)
    _mount_console(app, settings.frontend_dist)
    app.add_middleware(GuardMiddleware)
    return app


# list validators that look across items (duplicate ids, catalogue look-ups) name the item in the message:
# "vehicles[1].id: duplicate id ..." -> loc [..., "vehicles", 1, "id"], so the field is named in loc too
_ITEM_MSG = re.compile(r"^(?:Value error, )?([A-Za-z_]+)\[(\d+)\]\.([A-Za-z_]+): ")


def _precise_loc(loc: list, msg: str) -> list:
    m = _ITEM_MSG.match(msg)
    if m and loc and loc[-1] == m.group(1):
        return [*loc, int(m.group(2)), m.group(3)]
    return loc


def _mount_console(app: FastAPI, dist: Path | None) -> None:
    if dist is not None and (dist / "index.html").is_file():
        app.mount("/", StaticFiles(directory=dist, html=True), name="console")
        return

    @app.get("/", include_in_schema=False)
    async def no_console() -> HTMLResponse:
        return HTMLResponse("<!doctype html><title>Pierside</title><h1>Pierside API</h1>"
                            "<p>The console is not built: run <code>make frontend</code>. "
                            "The API is at <a href='/docs'>/docs</a>.</p>")
