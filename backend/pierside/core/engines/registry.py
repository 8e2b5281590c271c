"""The engines this server can run, by name; `auto` picks the best one available.

Engines are imported lazily and probed, not assumed: a missing binary or package shows up in
`available()` with the reason, not as a failure at plan time.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from functools import lru_cache

from .base import PlanningEngine

# name -> "module:Class"; order is the preference for auto
KNOWN = {
    "fleet": "pierside.core.engines.fleet.engine:FleetEngine",
    "lpg": "pierside.core.engines.lpg:LpgEngine",
    "ortools": "pierside.core.engines.ortools_peer:OrToolsEngine",
}
AUTO_ORDER = ("fleet", "lpg", "ortools")


@dataclass(frozen=True)
class EngineInfo:
    name: str
    available: bool
    detail: str
    description: str


def _load(name: str) -> PlanningEngine:
    module, cls = KNOWN[name].split(":")
    return getattr(importlib.import_module(module), cls)()


@lru_cache(maxsize=1)
def available() -> tuple[EngineInfo, ...]:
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
    available.cache_clear()
    return available()


def auto_engine() -> str | None:
    ok = {e.name for e in available() if e.available}
    return next((n for n in AUTO_ORDER if n in ok), None)


def get(name: str) -> PlanningEngine:
    if name not in KNOWN:
        raise KeyError(name)
    return _load(name)
