"""The fleet engine: a domain-specific planner for heterogeneous AUV fleets (min makespan).

- `model.FleetModel`     the mission as arrays (from an Instance, or from the encoded UP problem)
- `construct.construct`  a first plan by regret-2 insertion, routes polished by 2-opt / or-opt
- `search.Search`        anytime ruin & recreate with simulated annealing
- `bound.lower_bound`    a proven lower bound on the makespan (trivial, exclusive walks, CP-SAT)
- `engine.FleetEngine`   the PlanningEngine ("fleet")
- `up_planner.FleetUPPlanner` the same behind unified-planning's OneshotPlanner
  ("pierside-fleet", see `up_planner.register_up_engine`)

Names are loaded lazily so importing the bound (as the planner does) stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "FleetModel": "model",
    "Solution": "construct",
    "construct": "construct",
    "Search": "search",
    "lower_bound": "bound",
    "FleetEngine": "engine",
    "FleetUPPlanner": "up_planner",
    "register_up_engine": "up_planner",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(name)
