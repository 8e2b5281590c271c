"""The fleet engine behind unified-planning's `OneshotPlanner` ("pierside-fleet").

`FleetUPPlanner` reads the problem `pddl_problem.encode` produces (no Instance needed: the model
is rebuilt from its initial state, `FleetModel.from_up_problem`), runs the fleet engine's search
and answers a `TimeTriggeredPlan` of the domain's actions. `register_up_engine()` adds it to
unified-planning's factory. Kept apart from `engine.py` so the product's own planning path does
not import unified-planning.
"""

from __future__ import annotations

import time
from fractions import Fraction
from typing import IO, Any

from .engine import run
from .model import FleetModel
from .steps import schedule

try:  # unified-planning is a dependency of the project, but keep the engine usable without it
    import unified_planning as up
    from unified_planning.engines import Engine, PlanGenerationResult, PlanGenerationResultStatus
    from unified_planning.engines.mixins import OneshotPlannerMixin
    from unified_planning.model import ProblemKind

    _UP = True
except Exception:  # noqa: BLE001  # pragma: no cover
    _UP = False


if _UP:

    def _kind() -> ProblemKind:
        features = {
            "ACTION_BASED", "GENERAL_NUMERIC_PLANNING", "CONTINUOUS_TIME", "STATIC_FLUENTS_IN_DURATIONS",
            "REAL_TYPE_DURATIONS", "INT_TYPE_DURATIONS", "NEGATIVE_CONDITIONS", "EQUALITIES",
            "FLUENTS_IN_NUMERIC_ASSIGNMENTS", "DECREASE_EFFECTS", "FLAT_TYPING", "REAL_FLUENTS",
            "INT_FLUENTS", "MAKESPAN", "UNDEFINED_INITIAL_NUMERIC",
        }
        try:
            from unified_planning.model.problem_kind import get_valid_features

            features &= set(get_valid_features(None))  # only what this UP version knows
        except Exception:  # noqa: BLE001
            pass
        return ProblemKind(features)

    _SUPPORTED = _kind()

    class FleetUPPlanner(Engine, OneshotPlannerMixin):  # type: ignore[misc]
        """The fleet engine as a unified-planning one-shot planner for the Pierside AUV domain."""

        DEFAULT_TIMEOUT_S = 2.0
        GAP_S = 0.01  # between one vehicle's actions (PDDL 2.1 epsilon separation)

        def __init__(self, seed: int = 0, **kwargs: Any) -> None:
            Engine.__init__(self)
            OneshotPlannerMixin.__init__(self)
            self.seed = seed

        @property
        def name(self) -> str:
            return "pierside-fleet"

        @staticmethod
        def supported_kind() -> ProblemKind:
            return _SUPPORTED

        @staticmethod
        def supports(problem_kind: ProblemKind) -> bool:
            return problem_kind <= _SUPPORTED

        def _solve(
            self,
            problem: Any,
            heuristic: Any = None,
            timeout: float | None = None,
            output_stream: IO[str] | None = None,
        ) -> PlanGenerationResult:
            try:
                return self._plan(problem, timeout)
            except Exception as e:  # noqa: BLE001
                return PlanGenerationResult(
                    PlanGenerationResultStatus.INTERNAL_ERROR, None, self.name, log_messages=None,
                    metrics={"error": f"{type(e).__name__}: {e}"},
                )

        def _plan(self, problem: Any, timeout: float | None) -> PlanGenerationResult:
            from unified_planning.plans import ActionInstance, TimeTriggeredPlan

            t0 = time.perf_counter()
            limit = float(timeout) if timeout is not None else self.DEFAULT_TIMEOUT_S
            needed = {"move", "sample", "survey", "communicate"}
            if not needed <= {a.name for a in problem.actions}:
                return PlanGenerationResult(PlanGenerationResultStatus.UNSUPPORTED_PROBLEM, None, self.name)
            model = FleetModel.from_up_problem(problem)
            info, best = run(model, limit, None, t0, seed=self.seed)
            if best is None:
                return PlanGenerationResult(
                    PlanGenerationResultStatus.UNSOLVABLE_INCOMPLETELY, None, self.name,
                    metrics={"message": info.get("message") or ""},
                )
            desc: dict[str, tuple[str, str]] = {}
            for key, val in problem.explicit_initial_values.items():
                if key.fluent().name == "task-desc" and val.bool_constant_value():
                    t, x, p = (a.object().name for a in key.args)
                    desc[t] = (x, p)
            obj = problem.object
            act = {a.name: a for a in problem.actions}
            L = model.loc_names
            items = []
            for a in schedule(model, best.routes, gap=self.GAP_S):
                v = obj(model.vehicle_ids[a.vehicle])
                if a.action == "move":
                    ai = ActionInstance(act["move"], (v, obj(L[a.frm]), obj(L[a.to])))
                else:
                    tid = model.task_ids[a.task]
                    x, p = desc[tid]
                    if a.action == "survey":
                        args = (v, obj(tid), obj(x), obj(p), obj(L[a.frm]), obj(L[a.to]))
                    elif a.action == "sample":
                        args = (v, obj(tid), obj(x), obj(p), obj(L[a.frm]))
                    else:
                        args = (v, obj(tid), obj(L[a.frm]))
                    ai = ActionInstance(act[a.action], args)
                items.append((_frac(a.start), ai, _frac(a.duration)))
            items.sort(key=lambda it: it[0])
            metrics = {
                "makespan": f"{float(max((a + d for a, _, d in items), default=Fraction(0))):.3f}",
                "lower_bound": f"{info['lb']:.3f}" if info.get("lb") is not None else "",
            }
            return PlanGenerationResult(
                PlanGenerationResultStatus.SOLVED_SATISFICING, TimeTriggeredPlan(items), self.name, metrics=metrics
            )

    def _frac(x: float) -> Fraction:
        return Fraction(round(float(x), 6)).limit_denominator(1_000_000)


def register_up_engine() -> bool:
    """Add FleetUPPlanner to unified-planning's factory as "pierside-fleet" (idempotent)."""
    if not _UP:
        return False
    env = up.environment.get_environment()
    if "pierside-fleet" not in env.factory.engines:
        env.factory.add_engine("pierside-fleet", __name__, "FleetUPPlanner")
    return True
