"""The fleet engine: a domain-specific min-makespan router for heterogeneous AUV fleets.

`FleetEngine` implements the `PlanningEngine` protocol: compile the instance into a
`FleetModel`, check what no vehicle can do at all, start the lower bound (CP-SAT, in a thread:
it releases the GIL, so it runs on the second core), build a first plan by regret insertion,
improve it by ruin & recreate until the time limit / the bound / stagnation, and return the
routes as RawSteps. It never raises.

The same search behind unified-planning's `OneshotPlanner` is `up_planner.FleetUPPlanner`, in
its own module: importing unified-planning costs a second or more (8 s on a loaded machine),
which a plan request through this engine should not pay.
"""

from __future__ import annotations

import contextlib
import importlib.util
import math
import threading
import time
from typing import Any

from ...instance import Instance
from ..base import EngineResult, Improvement, ProgressFn
from .bound import BoundJob, shared_job
from .construct import Solution, construct
from .exact import exact_makespan
from .model import FleetModel, ModelTimeout
from .search import Search
from .steps import ScheduleError, routes_to_steps, schedule

MARGIN_S = 0.05  # kept back from the time limit for building the answer
EXACT_MAX_TASKS = 12  # up to this many tasks CP-SAT's exact model runs beside the search
EXACT_SHARE = 0.8  # of the limit, at most, for it


class FleetEngine:
    name = "fleet"
    proves_unsolvable = True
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
        # found, not imported: importing OR-Tools takes a while and the bound does it when it runs
        found = importlib.util.find_spec("ortools") is not None
        extra = "CP-SAT lower bound available" if found else "no OR-Tools: trivial lower bound only"
        return True, f"pure Python + numpy ({extra})"

    def solve(self, inst: Instance, time_limit_s: float, on_progress: ProgressFn | None = None) -> EngineResult:
        t0 = time.perf_counter()
        try:
            # the planner's bound job, when it started one, has built the model already (0.2 s at
            # 500 tasks, up to 1 s at 1,000 under load): read-only, it serves both threads
            job = shared_job(inst)
            model = job.model if job is not None else FleetModel.from_instance(inst, t0 + time_limit_s - MARGIN_S)
        except ModelTimeout as e:
            return EngineResult("timeout", message=f"no time left to plan: {e}")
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
            status = "timeout" if result.get("timeout") else "unsolvable"
            return EngineResult(status, message=result["message"], lower_bound_s=result.get("lb"))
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

    # the lower bound, in parallel (CP-SAT releases the GIL): the planner's job for this
    # instance when it started one, else our own, stopped when the search ends
    job = shared_job(inst) if inst is not None else None
    own = job is None
    if job is None:
        budget = bound_budget_s if bound_budget_s is not None else min(3.0, max(0.2, 0.3 * limit))
        job = BoundJob(model, budget).start()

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

    # small missions: CP-SAT's exact model beside the search (a portfolio): it proves the
    # optimum in about a second where the search can stall a few percent above it
    exact: dict[str, Any] = {}
    exact_stop = threading.Event()
    exact_thread = None
    if model.n_tasks <= EXACT_MAX_TASKS and importlib.util.find_spec("ortools") is not None:

        def solve_exact() -> None:
            exact.update(exact_makespan(model, EXACT_SHARE * limit, workers=1, stop=exact_stop))

        exact_thread = threading.Thread(target=solve_exact, name="fleet-exact", daemon=True)
        exact_thread.start()

    def exact_optimal() -> bool:
        return exact.get("status") == "OPTIMAL"

    try:
        def built(s: Solution) -> None:
            # a later variant can be better by the search's key and not by the makespan
            if not out["improvements"] or s.makespan < out["improvements"][-1].makespan_s:
                report(time.perf_counter() - t0, s)

        sol = construct(model, seed=seed, time_budget_s=min(0.15, 0.2 * limit), stop_at=t0 + limit - MARGIN_S,
                        on_best=built)
        best = sol
        if time.perf_counter() < t0 + limit - MARGIN_S:
            search = Search(model, seed=seed)
            best = search.run(
                sol,
                time_limit_s=max(0.0, limit - MARGIN_S),
                on_improve=report,
                bound=lambda: job.value,
                stall=stall,
                t_start=t0,
                should_stop=exact_optimal,
            )
            out["iterations"] = search.iterations
    finally:
        if own:
            job.stop_and_wait()
        if exact_thread is not None:
            exact_stop.set()
            exact_thread.join(timeout=0.3)
    routes = exact.get("routes")
    if routes is not None and not model.feasible(routes) and (
        not best.complete or model.makespan(routes) < best.makespan - 1e-6
    ):
        best = Solution.from_routes(model, routes)
        report(time.perf_counter() - t0, best)
    lb = job.value
    out["lb"] = lb if math.isfinite(lb) else None
    if not best.complete:
        missing = [model.task_ids[t] for t in sorted(best.unassigned)]
        names = ", ".join(missing[:8]) + ("…" if len(missing) > 8 else "")
        proven = job.infeasible or not math.isfinite(lb)
        if not proven and time.perf_counter() >= t0 + limit - MARGIN_S and not out["improvements"]:
            out["timeout"] = True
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
