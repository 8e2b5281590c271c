"""Waiting in async tests for something to come true, without sleeping longer than needed."""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable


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
