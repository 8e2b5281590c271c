"""The fleet engine: a domain-specific min-makespan router for heterogeneous AUV fleets.

`FleetEngine` implements the `PlanningEngine` protocol: compile the instance into a
`FleetModel`, check what no vehicle can do at all, start the lower bound (CP-SAT, in a thread:
it releases the GIL, so it runs on the second core), build a first plan by regret insertion,
improve it by ruin & recreate until the time limit / the bound / stagnation, and return the
routes as RawSteps. It never raises.

`FleetUPPlanner` is the same search behind unified-planning's `OneshotPlanner`: it reads the
problem `pddl_problem.encode` produces (no Instance needed) and answers a `TimeTriggeredPlan` of
the domain's actions. `register_up_engine()` adds it to unified-planning's factory as
"pierside-fleet".
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from fractions import Fraction
from typing import IO, Any

from ...instance import Instance
from ..base import EngineResult, Improvement, ProgressFn
from .bound import cached_bound, compute_bound, remember_bound, trivial_bound
from .construct import Solution, construct
from .model import FleetModel
from .search import Search
from .steps import ScheduleError, routes_to_steps, schedule

MARGIN_S = 0.05  # kept back from the time limit for building the answer


class FleetEngine:
    name = "fleet"
    description = (
        "Domain-specific fleet router: regret insertion, then ruin & recreate with simulated "
        "annealing on the makespan; a CP-SAT lower bound"
    )

    def __init__(self, seed: int = 0, stall: bool = True, bound_budget_s: float | None = None) -> None:
        self.seed = seed
        self.stall = stall
        self.bound_budget_s = bound_budget_s
        self.last_iterations = 0

    def probe(self) -> tuple[bool, str]:
        try:
            import ortools  # noqa: F401

            extra = "CP-SAT lower bound available"
        except Exception:  # noqa: BLE001
            extra = "no OR-Tools: trivial lower bound only"
        return True, f"pure Python + numpy ({extra})"

    def solve(self, inst: Instance, time_limit_s: float, on_progress: ProgressFn | None = None) -> EngineResult:
        t0 = time.perf_counter()
        try:
            model = FleetModel.from_instance(inst)
        except Exception as e:  # noqa: BLE001
            return EngineResult("error", message=f"fleet engine cannot read the mission: {type(e).__name__}: {e}")
        try:
            return self._solve(model, inst, float(time_limit_s), on_progress, t0)
        except Exception as e:  # noqa: BLE001 - the protocol: answer, never raise
            return EngineResult("error", message=f"fleet engine failed: {type(e).__name__}: {e}")

    def _solve(
        self, model: FleetModel, inst: Instance | None, limit: float, on_progress: ProgressFn | None, t0: float
    ) -> EngineResult:
        result, best = run(
            model, limit, on_progress, t0, seed=self.seed, stall=self.stall,
            bound_budget_s=self.bound_budget_s, inst=inst,
        )
        self.last_iterations = result.pop("iterations", 0)
        if best is None:
            return EngineResult("unsolvable", message=result["message"], lower_bound_s=result.get("lb"))
        return EngineResult(
            "solved",
            routes_to_steps(model, best.routes),
            message=result.get("message"),
            first_plan_s=result["first"],
            improvements=result["improvements"],
            lower_bound_s=result["lb"],
        )


def run(
    model: FleetModel,
    limit: float,
    on_progress: ProgressFn | None = None,
    t0: float | None = None,
    *,
    seed: int = 0,
    stall: bool = True,
    bound_budget_s: float | None = None,
    inst: Instance | None = None,
) -> tuple[dict[str, Any], Solution | None]:
    """The whole solve on a model: ({first, improvements, lb, message, iterations}, best or None)."""
    t0 = time.perf_counter() if t0 is None else t0
    out: dict[str, Any] = {"first": None, "improvements": [], "lb": None, "message": None, "iterations": 0}
    if model.n_tasks == 0:
        out.update(first=time.perf_counter() - t0, lb=0.0)
        return out, Solution.empty(model)
    bad = model.diagnose()
    if bad:
        out["message"] = "; ".join(why for _, why in bad)
        return out, None

    # the lower bound, in parallel (CP-SAT releases the GIL)
    box = {"lb": trivial_bound(model), "done": False, "infeasible": False}
    stop = threading.Event()
    cached = cached_bound(inst) if inst is not None else None
    thread = None
    if cached is not None:
        box.update(lb=max(box["lb"], cached), done=True, infeasible=not math.isfinite(cached))
    else:
        budget = bound_budget_s if bound_budget_s is not None else min(3.0, max(0.2, 0.3 * limit))

        def work() -> None:
            lb, info = compute_bound(model, budget, stop)
            box["lb"] = max(box["lb"], lb)
            box["infeasible"] = info.get("status") == "INFEASIBLE"
            box["done"] = True
            if inst is not None and not stop.is_set():
                remember_bound(inst, lb)

        thread = threading.Thread(target=work, name="fleet-bound", daemon=True)
        thread.start()

    def report(t_s: float, sol: Solution) -> None:
        if not sol.complete:
            return
        if out["first"] is None:
            out["first"] = t_s
        imp = Improvement(t_s, sol.makespan)
        out["improvements"].append(imp)
        if on_progress is not None:
            with contextlib.suppress(Exception):  # a broken listener must not stop planning
                on_progress(imp)

    try:
        sol = construct(model, seed=seed, time_budget_s=min(0.15, 0.2 * limit))
        report(time.perf_counter() - t0, sol)
        search = Search(model, seed=seed)
        best = search.run(
            sol,
            time_limit_s=max(0.0, limit - MARGIN_S),
            on_improve=report,
            bound=lambda: box["lb"],
            stall=stall,
            t_start=t0,
        )
        out["iterations"] = search.iterations
    finally:
        stop.set()
        if thread is not None:
            thread.join(timeout=0.5)
    lb = box["lb"]
    out["lb"] = lb if math.isfinite(lb) else None
    if not best.complete:
        missing = [model.task_ids[t] for t in sorted(best.unassigned)]
        names = ", ".join(missing[:8]) + ("…" if len(missing) > 8 else "")
        proven = box["infeasible"] or not math.isfinite(lb)
        out["message"] = (
            f"tasks {names} could not be assigned: no capable vehicle has the energy left for them "
            + ("(proven: no assignment of the tasks fits the batteries)" if proven else f"(no plan found in {limit:g} s)")
        )
        return out, None
    try:
        sched = schedule(model, best.routes)
        true_ms = max((a.end for a in sched), default=0.0)
        if true_ms > best.makespan + 1e-6:
            out["message"] = f"waits at shared places add {true_ms - best.makespan:.1f} s"
    except ScheduleError as e:
        out["message"] = f"warning: {e}"
    return out, best


# -- unified-planning --------------------------------------------------------------------------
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
