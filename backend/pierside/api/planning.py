"""Plan a stored mission through the solver pool: store the result, publish progress."""

from __future__ import annotations

import asyncio
import contextlib
import time

from ..core.planner import PlanOutcome, new_plan_id
from ..models.execution import PlanningDone, PlanningProgress, PlanningStarted, wire
from ..models.mission import Mission
from ..models.plan import PlanDocument
from ..store import Store
from .bus import EventBus
from .deps import AppState
from .solver_pool import Solves


def progress_topic(mission_id: str) -> str:
    return f"progress:{mission_id}"


async def run_plan(
    state: AppState, *, mission: Mission, mission_id: str, engine: str, time_limit_s: float
) -> PlanOutcome:
    """Raises solver_pool.Busy when over capacity; otherwise always returns a stored plan."""
    return await solve_and_store(state.store, state.bus, state.pool, mission=mission, mission_id=mission_id,
                                 engine=engine, time_limit_s=time_limit_s)


async def solve_and_store(store: Store, bus: EventBus, pool: Solves, *, mission: Mission, mission_id: str,
                          engine: str, time_limit_s: float) -> PlanOutcome:
    plan_id = new_plan_id()
    topic = progress_topic(mission_id)
    t0 = time.monotonic()

    def on_progress(t_s: float, makespan_s: float) -> None:
        bus.publish_threadsafe(topic, wire(PlanningProgress(plan_id=plan_id, engine=engine, t_s=round(t_s, 3),
                                                            makespan_s=round(makespan_s, 3))))

    # counted by the pool now (Busy otherwise), so the placeholder's write may take the time it takes
    admission = pool.admit(time_limit_s)
    bus.publish(topic, wire(PlanningStarted(plan_id=plan_id, engine=engine, time_limit_s=time_limit_s)))
    try:
        # a placeholder row: a server killed mid-solve leaves it, and start-up marks it interrupted
        await asyncio.to_thread(store.save_plan, {"id": plan_id, "mission_id": mission_id, "status": "solving",
                                                  "engine": engine, "solve_time_s": 0.0})
        out = await pool.solve(mission, engine=engine, time_limit_s=time_limit_s, mission_id=mission_id,
                               plan_id=plan_id, on_progress=on_progress, admission=admission)
    except BaseException:
        pool.end(admission)
        # written whole even when this task is being cancelled (shutdown): the row must not stay
        # "solving". Shielded, in a thread: a second cancellation leaves the write to finish there
        with contextlib.suppress(BaseException):
            await asyncio.shield(asyncio.to_thread(
                store.save_plan, {"id": plan_id, "mission_id": mission_id, "status": "error", "engine": engine,
                                  "solve_time_s": round(time.monotonic() - t0, 3),
                                  "message": "the solve did not run (server busy or shutting down)"}))
        raise
    if not pool.stores_plans:  # a worker (solve jobs) stored it and said `done` already
        await asyncio.to_thread(store.save_plan, out.plan.model_dump(mode="json", by_alias=True), out.pddl or None)
        bus.publish(topic, wire(PlanningDone(plan_id=plan_id, status=out.plan.status,
                                             makespan_s=out.plan.makespan_s)))
    return out


class PoolPlanner:
    """The executive's planner (`execution.manager.Planner`): the solver pool, plans stored and
    their progress published as for any other solve."""

    def __init__(self, store: Store, bus: EventBus, pool: Solves) -> None:
        self.store, self.bus, self.pool = store, bus, pool

    async def plan(self, mission: Mission, mission_id: str, engine: str, time_limit_s: float) -> PlanOutcome:
        return await solve_and_store(self.store, self.bus, self.pool, mission=mission, mission_id=mission_id,
                                     engine=engine, time_limit_s=time_limit_s)

    def ensure_capacity(self, time_limit_s: float) -> None:
        self.pool.ensure_capacity(time_limit_s)


async def prefer_robust(state: AppState, *, mission: Mission, mission_id: str, new: PlanDocument, runs: int,
                        sea: str) -> PlanDocument:
    """Among this mission's solved plans that still obey its rules, the one with the best p90
    makespan in the simulated sea (paired seeds); it is returned with its evaluation."""
    from ..core.checker import check_plan
    from ..execution import robustness

    candidates: dict[str, PlanDocument] = {}
    if new.status == "solved":
        candidates[new.id] = new
    def stored_candidates() -> None:  # in a thread: store reads and a rule check per plan
        for summary in state.store.list_plans(mission_id):
            if summary["status"] != "solved" or summary["id"] in candidates:
                continue
            doc = state.store.get_plan(summary["id"])
            plan = PlanDocument.model_validate(doc) if doc else None
            # a plan made before the mission was edited may no longer fit it
            if plan is not None and check_plan(mission, plan).valid:
                candidates[plan.id] = plan

    await asyncio.to_thread(stored_candidates)
    if not candidates:
        return new
    ranked = await asyncio.to_thread(robustness.rank_robust, list(candidates.values()), mission, runs=runs,
                                     sea=sea, seeds=list(range(1, runs + 1)))
    if not ranked:
        return new
    best, rep = ranked[0]
    rank_of = {p.id: i for i, (p, _) in enumerate(ranked)}
    chosen = best.model_copy(update={"robustness": {
        "p50_makespan_s": round(rep["p50_makespan_s"], 1), "p90_makespan_s": round(rep["p90_makespan_s"], 1),
        "runs": runs, "sea": sea, "candidates": len(ranked), "rank": rank_of[best.id] + 1,
        "preferred_over": ", ".join(p.id for p, _ in ranked[1:]) or None,
    }})
    await asyncio.to_thread(state.store.save_plan, chosen.model_dump(mode="json", by_alias=True))
    return chosen
