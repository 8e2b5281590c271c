"""Plan a stored mission through the solver pool: store the result, publish progress."""

from __future__ import annotations

import time

from ..core.planner import PlanOutcome, new_plan_id
from ..models.mission import Mission
from .deps import AppState


def progress_topic(mission_id: str) -> str:
    return f"progress:{mission_id}"


async def run_plan(
    state: AppState, *, mission: Mission, mission_id: str, engine: str, time_limit_s: float
) -> PlanOutcome:
    """Raises solver_pool.Busy when over capacity; otherwise always returns a stored plan."""
    plan_id = new_plan_id()
    topic = progress_topic(mission_id)
    t0 = time.monotonic()

    def on_progress(t_s: float, makespan_s: float) -> None:
        state.bus.publish_threadsafe(topic, {"type": "progress", "plan_id": plan_id, "engine": engine,
                                             "t_s": round(t_s, 3), "makespan_s": round(makespan_s, 3)})

    state.pool.ensure_capacity(time_limit_s)
    state.bus.publish(topic, {"type": "started", "plan_id": plan_id, "engine": engine,
                              "time_limit_s": time_limit_s})
    # a placeholder row: a server killed mid-solve leaves it, and start-up marks it interrupted
    state.store.save_plan({"id": plan_id, "mission_id": mission_id, "status": "solving", "engine": engine,
                           "solve_time_s": 0.0})
    try:
        out = await state.pool.solve(mission, engine=engine, time_limit_s=time_limit_s, mission_id=mission_id,
                                     plan_id=plan_id, on_progress=on_progress)
    except BaseException:
        state.store.save_plan({"id": plan_id, "mission_id": mission_id, "status": "error", "engine": engine,
                               "solve_time_s": round(time.monotonic() - t0, 3),
                               "message": "the solve did not run (server busy or shutting down)"})
        raise
    state.store.save_plan(out.plan.model_dump(mode="json", by_alias=True), out.pddl or None)
    state.bus.publish(topic, {"type": "done", "plan_id": plan_id, "status": out.plan.status,
                              "makespan_s": out.plan.makespan_s})
    return out
