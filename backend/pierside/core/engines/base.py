"""What every planning engine gives back, whatever it is inside.

Engines speak in mission ids (vehicle ids, task ids, the instance's location names), not PDDL
names. A `RawStep`'s start and duration are the engine's own numbers: the decoder re-times and
recomputes them exactly from the instance before the rule checker sees the plan.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal, Protocol

from ..instance import Instance

EngineStatus = Literal["solved", "unsolvable", "timeout", "error"]


@dataclass(frozen=True)
class RawStep:
    vehicle: str
    action: str  # move | survey | sample | communicate
    task: str | None
    frm: str
    to: str
    start: float
    duration: float | None = None


@dataclass
class Improvement:
    t_s: float  # seconds since the solve started
    makespan_s: float


@dataclass
class EngineResult:
    status: EngineStatus
    steps: list[RawStep] = field(default_factory=list)
    message: str | None = None
    first_plan_s: float | None = None
    improvements: list[Improvement] = field(default_factory=list)
    lower_bound_s: float | None = None
    # PDDL texts when the engine went through PDDL: domain, problem, plan in `t: (A args) [d]` form
    pddl: dict[str, str] = field(default_factory=dict)


ProgressFn = Callable[[Improvement], None]


class PlanningEngine(Protocol):
    name: str
    description: str
    # whether a failure of this engine can be a proof (the fleet engine's CP-SAT bound proves a
    # mission unsolvable) or only means "nothing found in time" (LPG-TD, the routing peers);
    # the planner keeps time back for a diagnosis from the engines that cannot prove
    proves_unsolvable: bool

    def probe(self) -> tuple[bool, str]:
        """(can run here, why or why not) without solving anything."""
        ...

    def solve(self, inst: Instance, time_limit_s: float, on_progress: ProgressFn | None = None) -> EngineResult:
        ...
