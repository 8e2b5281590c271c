"""Plan a mission: compile, diagnose, solve with an engine, decode, check. Never raises.

This is the one door to planning for the API, the CLI and the benchmark. Whatever the engine,
a plan reaches the caller as `solved` only after the rule checker passed it.
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from dataclasses import dataclass, field
from datetime import UTC, datetime

from ..models.mission import Mission
from ..models.plan import Diagnosis, DiagnosisIssue, PlanDocument
from . import diagnosis
from .checker import check_plan
from .decode import DecodeError, build_steps, makespan
from .engines import registry
from .engines.base import EngineResult, Improvement, ProgressFn
from .instance import Instance, compile_mission
from .working_z import working_z_notes

DIAGNOSIS_BUDGET_S = 8.0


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
) -> PlanOutcome:
    t0 = time.monotonic()
    pid = plan_id or new_plan_id()
    try:
        return _plan(mission, engine, time_limit_s, mission_id, pid, on_progress, diagnose, bound, t0)
    except Exception as e:  # the last line of defence: a bug here is an error plan, not a crash
        doc = PlanDocument(id=pid, mission_id=mission_id, status="error", engine=engine,
                           message=f"internal error while planning: {type(e).__name__}: {e}",
                           solve_time_s=round(time.monotonic() - t0, 4), created_at=_now())
        return PlanOutcome(doc, {})


def _plan(
    mission: Mission,
    engine: str,
    time_limit_s: float,
    mission_id: str,
    pid: str,
    on_progress: ProgressFn | None,
    diagnose: bool,
    with_bound: bool,
    t0: float,
) -> PlanOutcome:

    def finish(status: str, name: str, message: str | None = None, **kw) -> PlanOutcome:
        doc = PlanDocument(
            id=pid, mission_id=mission_id, status=status, engine=name, message=message,
            solve_time_s=round(time.monotonic() - t0, 4), created_at=_now(), **kw,
        )
        return PlanOutcome(doc, pddl)

    pddl: dict[str, str] = {}
    name = registry.auto_engine() if engine == "auto" else engine
    if name is None:
        return finish("error", engine, "no planning engine can run on this server")
    try:
        inst = compile_mission(mission)
    except ValueError as e:
        return finish("error", name, f"cannot compile the mission: {e}")
    locations = {n: loc.lonlat for n, loc in inst.locations.items()}

    if not mission.tasks:
        return finish("solved", name, "nothing to do: the mission has no tasks",
                      makespan_s=0.0, locations=locations, lower_bound_s=0.0)
    pre = diagnosis.pre_diagnose(inst)
    if pre is not None:
        return finish("unsolvable", name, pre.summary, locations=locations, diagnosis=pre)

    try:
        eng = registry.get(name)
    except KeyError:
        return finish("error", name, f"unknown engine {name!r}")
    # the bound is independent of the engine: compute it beside the search (CP-SAT frees the GIL)
    bound_box: list[float | None] = [None]
    bounder = threading.Thread(target=lambda: bound_box.__setitem__(0, _lower_bound(inst)), daemon=True,
                               name="lower-bound")
    if with_bound:
        bounder.start()
    try:
        result = eng.solve(inst, time_limit_s, on_progress)
    except Exception as e:  # an engine bug must not escape the core
        result = EngineResult("error", message=f"engine {name} failed: {type(e).__name__}: {e}")
    pddl = dict(result.pddl)
    if "plan" in pddl:
        # the engine's own text keeps its clock; "plan" is written from the re-timed steps on demand
        pddl["engine_plan"] = pddl.pop("plan")
    if with_bound:
        bounder.join(timeout=5.0)
    bound = bound_box[0]
    if result.lower_bound_s is not None and math.isfinite(result.lower_bound_s):
        bound = max(bound or 0.0, result.lower_bound_s)
    common = {"locations": locations, "lower_bound_s": bound, "first_plan_s": result.first_plan_s,
              "improvements": [{"t_s": round(i.t_s, 4), "makespan_s": round(i.makespan_s, 3)}
                               for i in result.improvements]}

    if result.status == "solved":
        try:
            steps = build_steps(inst, result.steps)
        except DecodeError as e:
            return finish("error", name, f"engine {name} returned a plan that does not fit the mission: {e}", **common)
        doc = PlanDocument(id=pid, mission_id=mission_id, status="solved", engine=name,
                           makespan_s=round(makespan(steps), 3), solve_time_s=0.0, steps=steps, **common)
        report = check_plan(mission, doc)
        if not report.valid:
            return finish("error", name, "the engine's plan breaks the rules: " + "; ".join(report.problems[:5]),
                          check=report, **common)
        return finish("solved", name, result.message, makespan_s=doc.makespan_s, steps=steps, check=report,
                      notes=working_z_notes(mission, steps), **common)

    diag = _diagnose_failure(mission, inst, result, time_limit_s) if diagnose else None
    return finish(result.status, name, result.message, diagnosis=diag, **common)


def _lower_bound(inst: Instance) -> float | None:
    try:
        from .engines.fleet.bound import lower_bound
    except ImportError:
        return None
    try:
        b = float(lower_bound(inst))
    except Exception:
        return None
    return b if math.isfinite(b) else None


def _diagnose_failure(mission: Mission, inst: Instance, result: EngineResult, time_limit_s: float) -> Diagnosis:
    reason = result.message or result.status
    helper = registry.auto_engine()
    if helper is None:
        return Diagnosis(summary=f"No plan: {reason}",
                         issues=[DiagnosisIssue(kind="engine_failure", message=reason)])

    def solve(m: Mission, limit: float) -> bool:
        # the diagnosis only asks "is there a plan": no bound, no nested diagnosis
        out = plan_mission(m, engine=helper, time_limit_s=limit, diagnose=False, bound=False)
        return out.plan.status == "solved"

    # an engine that failed where the default one succeeds is not a property of the mission
    if result.status in ("error", "timeout") and solve(mission, min(time_limit_s, 5.0)):
        kind = "too_large_for_engine" if "objects" in reason else "engine_failure"
        return Diagnosis(
            summary=f"{reason} The '{helper}' engine does find a plan for this mission.",
            issues=[DiagnosisIssue(kind=kind, message=reason)],
        )
    return diagnosis.post_diagnose(mission, solve, DIAGNOSIS_BUDGET_S, reason)


def progress_printer(prefix: str = "") -> ProgressFn:
    def show(imp: Improvement) -> None:
        print(f"{prefix}{imp.t_s:7.2f} s  makespan {imp.makespan_s:9.1f} s", flush=True)

    return show
