"""End-to-end fixtures: the real server (API + built console) on a free loopback port, and
headless Debian Chromium driven by Playwright. Every request the page makes must stay on
127.0.0.1: the console works on a pier with no internet."""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest
from requirements import CHROMIUM, require

ROOT = Path(__file__).resolve().parents[2]
DIST = ROOT / "frontend" / "dist"
TOKEN = "e2e-operator-token"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def start_server(work: Path, env: dict[str, str] | None = None, timeout_s: float = 60.0,
                 procs: list[subprocess.Popen] | None = None) -> Iterator[str]:
    """The real server (`python -m pierside.api`, SQLite in work/data, the built console) on
    127.0.0.1 and a free port, answering /api/health; its base URL; stopped by its id at the end.
    `env` adds settings (an IMC link, its peers); `procs`, when given, gets its process (a test that
    stops or kills the server itself)."""
    port = _free_port()
    data = work / "data"
    data.mkdir(parents=True, exist_ok=True)
    full = {
        **os.environ,
        "PIERSIDE_HOST": "127.0.0.1",
        "PIERSIDE_PORT": str(port),
        "PIERSIDE_DATA_DIR": str(data),
        "PIERSIDE_OPERATOR_TOKEN": TOKEN,
        "PIERSIDE_FRONTEND_DIST": str(DIST),
        **(env or {}),
    }
    full.pop("PIERSIDE_DATABASE_URL", None)
    log_path = work / "server.log"
    with open(log_path, "w") as log:
        proc = subprocess.Popen([sys.executable, "-m", "pierside.api"], env=full, stdout=log,
                                stderr=subprocess.STDOUT, cwd=str(ROOT))
        if procs is not None:
            procs.append(proc)
        base = f"http://127.0.0.1:{port}/"
        try:
            deadline = time.monotonic() + timeout_s
            while True:
                if proc.poll() is not None:
                    pytest.fail(f"the server exited: {log_path.read_text()[-2000:]}")
                with contextlib.suppress(OSError), urllib.request.urlopen(base + "api/health", timeout=2) as r:
                    if r.status == 200:
                        break
                if time.monotonic() > deadline:
                    pytest.fail(f"the server did not answer on {base}: {log_path.read_text()[-2000:]}")
                time.sleep(0.3)
            yield base
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=15)


@pytest.fixture(scope="session")
def server(tmp_path_factory) -> Iterator[str]:
    require("console")
    with start_server(tmp_path_factory.mktemp("e2e")) as base:
        yield base


@pytest.fixture(scope="session")
def browser():
    require("chromium")
    from playwright import sync_api

    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


class Console:
    """A page of the console with helpers; records every request that would leave the machine."""

    def __init__(self, page, base: str) -> None:
        self.page = page
        self.base = base
        self.outside: list[str] = []
        self.errors: list[str] = []
        page.on("request", self._request)
        page.on("pageerror", lambda e: self.errors.append(str(e)))

    def _request(self, req) -> None:
        url = req.url
        if url.startswith(("data:", "blob:", "about:")):
            return
        if not (url.startswith("http://127.0.0.1:") or url.startswith("ws://127.0.0.1:")):
            self.outside.append(url)

    def open(self) -> Console:
        self.page.goto(self.base)
        self.page.wait_for_selector("[data-testid=cursor-coords]")
        self.page.wait_for_function("() => document.querySelector('[data-testid=server-status]').dataset.status")
        return self

    def login(self, token: str = TOKEN) -> Console:
        self.page.fill("[data-testid=login-token]", token)
        self.page.click("[data-testid=login-button]")
        self.page.wait_for_selector("[data-testid=readonly-badge]", state="hidden")
        return self

    def map_point(self, dx: float, dy: float) -> tuple[float, float]:
        box = self.page.locator("[data-testid=map]").bounding_box()
        return box["x"] + box["width"] / 2 + dx, box["y"] + box["height"] / 2 + dy

    def click_map(self, dx: float, dy: float) -> None:
        x, y = self.map_point(dx, dy)
        self.page.mouse.click(x, y)
        self.page.wait_for_timeout(120)

    def draw_polygon(self, corners: list[tuple[float, float]]) -> None:
        self.page.click("[data-testid=draw-area]")
        for dx, dy in corners:
            self.click_map(dx, dy)
        self.click_map(*corners[0])  # back on the first corner closes it

    def draw_rect(self, a: tuple[float, float], b: tuple[float, float]) -> None:
        self.page.click("[data-testid=draw-rect]")
        self.click_map(*a)
        self.click_map(*b)

    def draw_point(self, at: tuple[float, float]) -> None:
        self.page.click("[data-testid=draw-point]")
        self.click_map(*at)

    def import_mission(self, tmp_path: Path, doc: dict) -> None:
        """Load a mission document through the console's own Import button."""
        f = tmp_path / f"{doc['name']}.json"
        f.write_text(json.dumps(doc))
        with self.page.expect_file_chooser() as fc:
            self.page.click("[data-testid=import-mission]")
        fc.value.set_files(str(f))
        self.page.wait_for_function("(n) => window.pierside.mission.tasks.length === n", arg=len(doc["tasks"]))

    def mission(self) -> dict:
        return self.page.evaluate("window.pierside.mission")

    def plan(self, time_limit: int = 3, engine: str | None = None) -> dict:
        if engine:
            self.page.select_option("[data-testid=engine-select]", engine)
        self.page.fill("[data-testid=time-limit]", str(time_limit))
        before = self.page.evaluate("window.pierside.planId")
        self.page.click("[data-testid=plan-button]")
        self.page.wait_for_function(
            "(before) => !window.pierside.planning && window.pierside.planId && window.pierside.planId !== before",
            arg=before, timeout=120_000)
        return self.page.evaluate("window.pierside.plan")


@contextlib.contextmanager
def console_page(browser, base: str, timeout_ms: float = 20_000,
                 navigation_timeout_ms: float | None = None) -> Iterator[Console]:
    """A fresh browser context on the console at `base`; at the end no request may have left
    the machine and the page may have raised nothing."""
    ctx = browser.new_context(viewport={"width": 1440, "height": 900}, accept_downloads=True)
    page = ctx.new_page()
    page.set_default_timeout(timeout_ms)
    if navigation_timeout_ms is not None:
        page.set_default_navigation_timeout(navigation_timeout_ms)
    c = Console(page, base)
    try:
        yield c
        assert c.outside == [], f"requests left the machine: {c.outside}"
        assert c.errors == [], f"the page raised: {c.errors}"
    finally:
        ctx.close()


@pytest.fixture
def console(server, browser) -> Iterator[Console]:
    with console_page(browser, server) as c:
        yield c
