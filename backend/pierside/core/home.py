"""A vehicle's way home: a plan of its own from where it is to its depot, delivering what it holds.

An operator brings home a vehicle that was stopped or whose part failed (the others go on with
their parts). Its plan is made here, not by an engine: there is nothing to choose. The hand-over
of each task whose data it holds (the replan's held sample: an instantaneous step where it is,
`SampleTask.held_by`), one move to its depot along the chart's way round the keep-out areas
(`Instance.move_path`, as every engine's moves; straight without a chart), and a communicate per
task at the depot. Durations and energies come from the same `Instance` and `decode.build_steps`
as any plan (a long move ends with DUNE's PopUp), and the rule checker must accept the plan: a
vehicle whose battery cannot bring it home, or a depot the chart cuts off, is refused in the
checker's words rather than sent.
"""

from __future__ import annotations

import time
from datetime import UTC, datetime

from ..models.mission import Mission, SampleTask
from ..models.plan import PlanDocument
from .checker import check_plan
from .decode import build_steps, makespan
from .engines.base import RawStep
from .instance import compile_mission

ENGINE = "home"


class NoWayHome(ValueError):
    """The plan home breaks the mission's rules (the checker's words)."""


def home_plan(mission: Mission, vehicle: str, plan_id: str, mission_id: str) -> PlanDocument:
    """The plan that brings `vehicle` from its position to its depot with every held task of the
    mission (its `held_by` samples) delivered there. NoWayHome when the rules refuse it."""
    t0 = time.monotonic()
    inst = compile_mission(mission)
    v = inst.vehicles[vehicle]
    here = v.start
    raw: list[RawStep] = []
    held = [t.id for t in mission.tasks if isinstance(t, SampleTask) and t.held_by == vehicle]
    for tid in held:  # the hand-over where it is: its data counts as gathered from now on
        loc = inst.tasks[tid].locs[0]
        raw.append(RawStep(vehicle, "sample", tid, loc, loc, 0.0))
        here = loc
    if here != v.depot:
        raw.append(RawStep(vehicle, "move", None, here, v.depot, 0.0))
    for tid in held:
        raw.append(RawStep(vehicle, "communicate", tid, v.depot, v.depot, 0.0))
    steps = build_steps(inst, raw)
    plan = PlanDocument(
        id=plan_id, mission_id=mission_id, status="solved", engine=ENGINE, makespan_s=round(makespan(steps), 3),
        solve_time_s=round(time.monotonic() - t0, 4), locations={n: loc.lonlat for n, loc in inst.locations.items()},
        steps=steps, created_at=datetime.now(UTC).isoformat(timespec="seconds"),
        message=(f"{vehicle} home to its depot" + (f", delivering {', '.join(held)}" if held else "")),
    )
    report = check_plan(mission, plan)
    if not report.valid:
        raise NoWayHome(f"{vehicle} cannot be brought home: " + "; ".join(report.problems[:3]))
    plan.check = report
    return plan
