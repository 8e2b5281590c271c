"""The engines this server can run, by name; `auto` picks the best one available.

Engines are imported lazily and probed, not assumed: a missing binary or package shows up in
`available()` with the reason, not as a failure at plan time. Probes are cached, and redone when
a setting they depend on changes (PIERSIDE_LPG_BINARY, ...) or after PROBE_TTL_S, so a planner
binary that breaks or is repaired while the server runs shows up in /api/health and /api/engines.
"""

from __future__ import annotations

import importlib
import os
import threading
import time
from dataclasses import dataclass

from .base import PlanningEngine

# name -> "module:Class"; order is the preference for auto
KNOWN = {
    "fleet": "pierside.core.engines.fleet.engine:FleetEngine",
    "lpg": "pierside.core.engines.lpg:LpgEngine",
    "ortools": "pierside.core.engines.ortools_peer:OrToolsEngine",
    "pyvrp": "pierside.core.engines.pyvrp_peer:PyVrpEngine",
}
AUTO_ORDER = ("fleet", "lpg", "ortools", "pyvrp")


@dataclass(frozen=True)
class EngineInfo:
    name: str
    available: bool
    detail: str
    description: str


def _load(name: str) -> PlanningEngine:
    module, cls = KNOWN[name].split(":")
    return getattr(importlib.import_module(module), cls)()


# the environment the probes read; a change to any of them re-probes at once
PROBE_ENV = ("PIERSIDE_LPG_BINARY", "PIERSIDE_DOMAINS_DIR")
PROBE_TTL_S = 30.0
_cache: tuple[tuple[str | None, ...], float, tuple[EngineInfo, ...]] | None = None
_cache_lock = threading.Lock()


def _probe_key() -> tuple[str | None, ...]:
    return tuple(os.environ.get(k) for k in PROBE_ENV)


def available() -> tuple[EngineInfo, ...]:
    """Every known engine with whether it can run here and why (cached; see PROBE_TTL_S)."""
    global _cache
    key = _probe_key()
    with _cache_lock:
        if _cache is not None and _cache[0] == key and time.monotonic() - _cache[1] < PROBE_TTL_S:
            return _cache[2]
        infos = _probe_all()
        _cache = (key, time.monotonic(), infos)
        return infos


def _clear() -> None:
    global _cache
    with _cache_lock:
        _cache = None


available.cache_clear = _clear  # type: ignore[attr-defined]  (the name callers knew from lru_cache)


def _probe_all() -> tuple[EngineInfo, ...]:
    out = []
    for name in KNOWN:
        try:
            eng = _load(name)
            ok, detail = eng.probe()
            out.append(EngineInfo(name, ok, detail, eng.description))
        except Exception as e:  # an engine that cannot even import is reported, not raised
            out.append(EngineInfo(name, False, f"cannot load: {type(e).__name__}: {e}", ""))
    return tuple(out)


def refresh() -> tuple[EngineInfo, ...]:
    _clear()
    return available()


def auto_engine() -> str | None:
    """The first engine of AUTO_ORDER that can run here.

    Probes in that order and stops at the first that can run (the fleet engine, nearly always):
    probing every engine imports unified-planning and LPG-TD's wrapper, a second or more of a
    CLI's time limit for nothing. A full probe already cached is used as it is.
    """
    with _cache_lock:
        cached = _cache if _cache is not None and _cache[0] == _probe_key() else None
    if cached is not None and time.monotonic() - cached[1] < PROBE_TTL_S:
        ok = {e.name for e in cached[2] if e.available}
        return next((n for n in AUTO_ORDER if n in ok), None)
    for name in AUTO_ORDER:
        try:
            if _load(name).probe()[0]:
                return name
        except Exception:  # noqa: BLE001 - an engine that cannot load is not the one to pick
            continue
    return None


def get(name: str) -> PlanningEngine:
    if name not in KNOWN:
        raise KeyError(name)
    return _load(name)
