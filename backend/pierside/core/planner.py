"""Plan a mission: compile, diagnose, solve with an engine, decode, check. Never raises.

This is the one door to planning for the API, the CLI and the benchmark. Whatever the engine,
a plan reaches the caller as `solved` only after the rule checker passed it.
"""

from __future__ import annotations

import math
import time
import uuid
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import TYPE_CHECKING

from ..models.mission import Mission
from ..models.plan import Diagnosis, DiagnosisIssue, PlanDocument
from . import diagnosis
from .chart import Chart
from .checker import check_plan
from .deadline import MIN_ENGINE_S, Deadline, engine_budget_s, finish_reserve_s
from .decode import DecodeError, build_steps, makespan
from .engines import registry
from .engines.base import EngineResult, Improvement, ProgressFn
from .geo import LocalFrame
from .instance import Instance, compile_mission
from .working_z import working_z_notes

if TYPE_CHECKING:  # pragma: no cover
    from .engines.fleet.bound import BoundJob

DIAGNOSIS_MAX_S = 8.0  # a diagnosis never takes longer than this, whatever is left of the deadline
DIAGNOSIS_MIN_S = 0.3  # below this there is no time to plan relaxed missions: say so instead
DIAGNOSIS_SHARE = 0.3  # of the time limit, kept for a diagnosis from engines that cannot prove unsolvability
BOUND_SHARE = 0.5  # of the engine's budget, for the lower bound (beside the search, its own thread)
BOUND_MAX_S = 10.0
BOUND_HOLD_SHARE = 0.25  # of the engine's budget, at most, the bound waits for the first plan
# ... and this much more per task: building the relaxation costs ~0.7 ms a task under the GIL, and
# before the first plan of a large mission that is what counts (a small one is proven unsolvable
# by the bound early, which the search alone never does)
BOUND_HOLD_PER_TASK_S = 0.001
BOUND_MIN_LEFT_S = 1.0  # the bound is not started at the first plan with less than this left


@dataclass
class PlanOutcome:
    plan: PlanDocument
    pddl: dict[str, str] = field(default_factory=dict)


def new_plan_id() -> str:
    return "p-" + uuid.uuid4().hex[:12]


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def plan_mission(
    mission: Mission,
    *,
    engine: str = "auto",
    time_limit_s: float = 10.0,
    mission_id: str = "",
    plan_id: str | None = None,
    on_progress: ProgressFn | None = None,
    diagnose: bool = True,
    bound: bool = True,
    deadline: Deadline | None = None,
) -> PlanOutcome:
    """Plan within `time_limit_s` from now, or by `deadline` when that is given and earlier.

    The limit is the whole answer's: compile, engine, bound, decoding, checking and diagnosis
    each take their budget from the one deadline (see `core/deadline.py`).
    """
    t0 = time.monotonic()
    due = Deadline.after(time_limit_s, t0)
    if deadline is not None and deadline.at < due.at:
        due = deadline
    pid = plan_id or new_plan_id()
    try:
        return _plan(mission, engine, due, mission_id, pid, on_progress, diagnose, bound, t0)
    except Exception as e:  # the last line of defence: a bug here is an error plan, not a crash
        doc = PlanDocument(id=pid, mission_id=mission_id, status="error", engine=engine,
                           message=f"internal error while planning: {type(e).__name__}: {e}",
                           solve_time_s=round(time.monotonic() - t0, 4), created_at=_now())
        return PlanOutcome(doc, {})


def _plan(
    mission: Mission,
    engine: str,
    due: Deadline,
    mission_id: str,
    pid: str,
    on_progress: ProgressFn | None,
    diagnose: bool,
    with_bound: bool,
    t0: float,
) -> PlanOutcome:
    timings: dict[str, float] = {}
    mark = [t0]

    def lap(name: str) -> None:
        now = time.monotonic()
        timings[name] = round(timings.get(name, 0.0) + now - mark[0], 4)
        mark[0] = now

    def finish(status: str, name: str, message: str | None = None, **kw) -> PlanOutcome:
        doc = PlanDocument(
            id=pid, mission_id=mission_id, status=status, engine=name, message=message,
            solve_time_s=round(time.monotonic() - t0, 4), created_at=_now(), timings_s=timings, **kw,
        )
        return PlanOutcome(doc, pddl)

    pddl: dict[str, str] = {}
    name = registry.auto_engine() if engine == "auto" else engine
    if name is None:
        return finish("error", engine, "no planning engine can run on this server")
    try:
        charted = bool(mission.keep_out or (mission.depth and mission.depth.soundings))
        inst = compile_mission(mission, stop_at=time.perf_counter() + due.left() - finish_reserve_s(len(mission.tasks), charted))
    except TimeoutError as e:  # the limit is kept: nothing planned
        lap("compile_s")
        return finish("timeout", name, f"no time left to plan: {e}")
    except ValueError as e:
        return finish("error", name, f"cannot compile the mission: {e}")
    locations = {n: loc.lonlat for n, loc in inst.locations.items()}

    if not mission.tasks:
        return finish("solved", name, "nothing to do: the mission has no tasks",
                      makespan_s=0.0, locations=locations, lower_bound_s=0.0, bound_status="complete")
    pre = diagnosis.pre_diagnose(inst)
    if pre is not None:
        return finish("unsolvable", name, pre.summary, locations=locations, diagnosis=pre)

    try:
        eng = registry.get(name)
    except KeyError:
        return finish("error", name, f"unknown engine {name!r}")
    lap("compile_s")
    n_tasks = len(inst.tasks)

    def engine_limit() -> float:
        limit = engine_budget_s(due, n_tasks, charted)
        if diagnose and not eng.proves_unsolvable:
            # if this engine finds nothing, the answer is a diagnosis: it needs time of its own
            limit = max(MIN_ENGINE_S, limit * (1.0 - DIAGNOSIS_SHARE))
        return limit

    limit = engine_limit()
    # the engine's own search ends by `limit`; the bound runs beside it (CP-SAT frees the GIL)
    # and is stopped, marked "timeout", when it is not done by the time the answer is due
    # held until the engine's first plan (its first progress report), or BOUND_HOLD_SHARE of its
    # budget plus BOUND_HOLD_PER_TASK_S a task: building the relaxation holds the GIL and would
    # slow the first plan down
    hold_s = BOUND_HOLD_SHARE * limit + BOUND_HOLD_PER_TASK_S * n_tasks
    bound_skipped = False
    try:
        # the bound job builds the fleet model (the fleet engine reads it too), by when the
        # engine should stop: with nothing left of the deadline there is no point in starting
        stop_at = time.perf_counter() + max(0.0, due.left() - finish_reserve_s(n_tasks, charted))
        job = _start_bound(inst, min(BOUND_MAX_S, BOUND_SHARE * limit), hold_s, stop_at) if with_bound else None
    except TimeoutError:  # no bound then; an engine that needs the model says so itself
        job, bound_skipped = None, True
    lap("bound_start_s")
    limit = engine_limit()  # starting the bound took time (it builds the fleet model: ~0.2 s at 500 tasks)

    def release_bound() -> None:
        # not with too little left for it to finish: building its relaxation holds the GIL (~0.4 s
        # at 500 tasks) and would only slow the search, the decoding and the check down (measured:
        # a 1 s request at 500 tasks checked in 0.35-0.5 s instead of 0.07 s, 0.5 s late)
        if job is not None and due.left() > BOUND_MIN_LEFT_S + finish_reserve_s(n_tasks, charted):
            job.release()

    def progress(imp: Improvement) -> None:
        release_bound()  # the first plan frees the bound
        if on_progress is not None:
            on_progress(imp)

    try:
        result = eng.solve(inst, limit, progress)
    except Exception as e:  # an engine bug must not escape the core
        result = EngineResult("error", message=f"engine {name} failed: {type(e).__name__}: {e}")
    release_bound()  # the engine is done early: the bound may have the rest of the time
    lap("engine_s")
    pddl = dict(result.pddl)
    if "plan" in pddl:
        # the engine's own text keeps its clock; "plan" is written from the re-timed steps on demand
        pddl["engine_plan"] = pddl.pop("plan")
    bound: float | None = None
    bound_status = "timeout" if bound_skipped else "skipped"
    if job is not None:
        if job.released:  # a bound still held back will not run: no waiting for it
            job.wait(due.left() - finish_reserve_s(n_tasks, charted))
        job.stop_and_wait(min(0.05, due.left()))
        bound, bound_status = (job.value if math.isfinite(job.value) else None), job.status
    lap("bound_wait_s")
    if result.lower_bound_s is not None and math.isfinite(result.lower_bound_s):
        bound = max(bound or 0.0, result.lower_bound_s)
    common = {"locations": locations, "lower_bound_s": bound, "bound_status": bound_status,
              "first_plan_s": result.first_plan_s,
              "improvements": [{"t_s": round(i.t_s, 4), "makespan_s": round(i.makespan_s, 3)}
                               for i in result.improvements]}

    if result.status == "solved":
        try:
            steps = build_steps(inst, result.steps)
        except DecodeError as e:
            return finish("error", name, f"engine {name} returned a plan that does not fit the mission: {e}", **common)
        lap("decode_s")
        doc = PlanDocument(id=pid, mission_id=mission_id, status="solved", engine=name,
                           makespan_s=round(makespan(steps), 3), solve_time_s=0.0, steps=steps, **common)
        report = check_plan(mission, doc)
        lap("check_s")
        if not report.valid:
            return finish("error", name, "the engine's plan breaks the rules: " + "; ".join(report.problems[:5]),
                          check=report, **common)
        return finish("solved", name, result.message, makespan_s=doc.makespan_s, steps=steps, check=report,
                      notes=[*inst.notes, *working_z_notes(mission, steps, _depth_chart(inst))], **common)

    diag = _diagnose_failure(mission, inst, result, due) if diagnose else None
    lap("diagnosis_s")
    return finish(result.status, name, result.message, diagnosis=diag, **common)


def _depth_chart(inst: Instance) -> tuple[Chart, LocalFrame] | None:
    """The compiled chart where it knows depth, for the working-depth notes (not built again)."""
    return (inst.chart, inst.frame) if inst.chart is not None and inst.chart.knows_depth else None


def _start_bound(inst: Instance, budget_s: float, hold_s: float, stop_at: float) -> BoundJob | None:
    """The shared bound job for `inst` (None without OR-Tools). Raises TimeoutError when its
    model is not built by `stop_at` (time.perf_counter())."""
    try:
        from .engines.fleet.bound import start_shared_job
        from .engines.fleet.model import FleetModel
    except ImportError:
        return None
    return start_shared_job(inst, FleetModel.from_instance(inst, stop_at), budget_s, hold_s)


def _diagnose_failure(mission: Mission, inst: Instance, result: EngineResult, due: Deadline) -> Diagnosis:
    reason = result.message or result.status
    helper = registry.auto_engine()
    if helper is None:
        return Diagnosis(summary=f"No plan: {reason}",
                         issues=[DiagnosisIssue(kind="engine_failure", message=reason)])
    # what is left of the deadline, less what building the answer takes
    end = due.earlier(finish_reserve_s(len(inst.tasks), inst.chart is not None))
    budget = min(DIAGNOSIS_MAX_S, end.left())
    if budget < DIAGNOSIS_MIN_S:
        return Diagnosis(summary=f"No plan: {reason} (not diagnosed: the time limit was spent searching)",
                         issues=[DiagnosisIssue(kind="engine_failure", message=reason)])
    end = Deadline.after(budget)

    def solve(m: Mission, limit: float) -> bool:
        # the diagnosis only asks "is there a plan": no bound, no nested diagnosis
        out = plan_mission(m, engine=helper, time_limit_s=min(limit, end.left()), diagnose=False, bound=False,
                           deadline=end)
        return out.plan.status == "solved"

    # an engine that failed where the default one succeeds is not a property of the mission
    if result.status in ("error", "timeout") and solve(mission, min(0.5 * budget, 5.0)):
        kind = "too_large_for_engine" if "objects" in reason else "engine_failure"
        return Diagnosis(
            summary=f"{reason} The '{helper}' engine does find a plan for this mission.",
            issues=[DiagnosisIssue(kind=kind, message=reason)],
        )
    return diagnosis.post_diagnose(mission, solve, end.left(), reason)


def progress_printer(prefix: str = "") -> ProgressFn:
    def show(imp: Improvement) -> None:
        print(f"{prefix}{imp.t_s:7.2f} s  makespan {imp.makespan_s:9.1f} s", flush=True)

    return show
