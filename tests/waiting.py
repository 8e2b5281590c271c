"""Waiting in async tests for something to come true, without sleeping longer than needed."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")


async def until(cond: Callable[[], bool], timeout: float = 20.0, step: Callable[[], None] | None = None,
                every_s: float = 0.05) -> bool:
    """Whether `cond()` came true within `timeout` seconds, checked every `every_s` (after `step()`,
    e.g. a fleet's tick, when given)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if step is not None:
            step()
        if cond():
            return True
        await asyncio.sleep(every_s)
    return cond()


def poll(cond: Callable[[], T], timeout: float, every: float = 0.5) -> T:
    """Blocking: `cond()` every `every` seconds until it gives something true or `timeout` passes;
    what it gave last (for a live server's state, read over HTTP)."""
    end = time.monotonic() + timeout
    while True:
        got = cond()
        if got or time.monotonic() > end:
            return got
        time.sleep(every)


def get_ok(server: Any, path: str) -> Any:
    """GET from a test server (test_server_process.Server): its JSON body, asserting a 200."""
    status, body, _ = server.request("GET", path)
    assert status == 200, (path, status, body)
    return body
