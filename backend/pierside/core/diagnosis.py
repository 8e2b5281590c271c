"""Why a mission has no plan, and what would give it one.

Before search: facts that need no planner (no vehicle carries the payload, no vehicle can reach
a task and report back on its energy, two vehicles starting on one spot). After a failed search,
when every task is feasible alone: which single tasks, once dropped, let the mission solve, and
how much more battery would — both checked by actually planning the relaxed mission.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from ..models.mission import Mission
from ..models.plan import Diagnosis, DiagnosisIssue, Relaxation
from .geo import distance_m
from .instance import SAME_PLACE_M, Instance

# solve(mission, time_limit_s) -> True when a valid plan was found
Solver = Callable[[Mission, float], bool]

SURVEY_PAYLOADS = ("sidescan", "multibeam", "edgetech")


def _carried(inst: Instance) -> set[str]:
    return {p for v in inst.vehicles.values() if v.available for p in v.payloads if not p.startswith("held-")}


def _chart_diagnosis(inst: Instance) -> Diagnosis | None:
    """What the chart forbids (contract v1.2): named by task or vehicle and by area or depth."""
    if not inst.chart_issues:
        return None
    issues: list[DiagnosisIssue] = []
    relax: list[Relaxation] = []
    for ci in inst.chart_issues:
        issues.append(DiagnosisIssue(kind=ci.kind, task=ci.task, vehicle=ci.vehicle, area=ci.area,  # type: ignore[arg-type]
                                     depth_m=ci.depth_m, need_m=ci.need_m, message=ci.message))
        if ci.kind == "too_shallow" and ci.depth_m is not None:
            lower = math.floor(max(0.0, ci.depth_m) * 10) / 10
            who = [ci.vehicle] if ci.vehicle else [v.id for v in inst.vehicles.values() if v.available
                                                    and v.min_depth > lower and ci.task in _payload_tasks(inst, v.id)]
            for vid in who[:3]:
                relax.append(Relaxation(kind="lower_min_depth", vehicle=vid, min_depth_m=lower, task=ci.task,
                                        message=f"Lower {vid}'s min_depth_m to {lower:g} m"))
        if ci.kind == "in_keep_out" and ci.vehicle:
            relax.append(Relaxation(kind="move_point", vehicle=ci.vehicle,
                                    message=f"Move {ci.vehicle}'s depot or position out of {ci.area!r}"))
        if ci.task:
            if ci.kind == "in_keep_out":
                relax.append(Relaxation(kind="move_point", task=ci.task,
                                        message=f"Move {ci.task} out of keep-out area {ci.area!r}"))
            relax.append(Relaxation(kind="drop_task", task=ci.task, message=f"Drop task {ci.task}"))
    bad = sorted({ci.task for ci in inst.chart_issues if ci.task})
    return Diagnosis(summary=_summary(issues), issues=issues, relaxations=relax, infeasible_tasks=bad)


def _payload_tasks(inst: Instance, vid: str) -> set[str]:
    payloads = inst.mission.vehicle(vid).payloads
    return {t.id for t in inst.mission.tasks if t.payload in payloads}


def pre_diagnose(inst: Instance) -> Diagnosis | None:
    chart = _chart_diagnosis(inst)
    if chart is not None:
        return chart
    issues: list[DiagnosisIssue] = []
    relax: list[Relaxation] = []
    bad: list[str] = []
    carried = _carried(inst)
    for tid, task in inst.tasks.items():
        capable = [v for v in inst.vehicles if inst.capable(v, tid)]
        if not capable:
            bad.append(tid)
            parked = [v.id for v in inst.vehicles.values() if not v.available and task.payload in v.payloads]
            if parked:
                issues.append(DiagnosisIssue(
                    kind="vehicle_unavailable", task=tid, vehicle=parked[0],
                    message=f"Task {tid} needs {task.payload}; only {', '.join(parked)} carries it, and it is marked unavailable.",
                ))
                relax.append(Relaxation(kind="enable_vehicle", vehicle=parked[0], task=tid,
                                        message=f"Make {parked[0]} available"))
            else:
                issues.append(DiagnosisIssue(
                    kind="no_vehicle_with_payload", task=tid,
                    message=f"Task {tid} needs {task.payload}, and no available vehicle carries it.",
                ))
                for alt in _alternatives(task.payload, task.is_survey, carried):
                    relax.append(Relaxation(kind="change_payload", task=tid, payload=alt,
                                            message=f"Do {tid} with {alt} instead of {task.payload}"))
            relax.append(Relaxation(kind="drop_task", task=tid, message=f"Drop task {tid}"))
            continue
        # the first vehicle that can afford the round trip settles it (500 tasks x 20 vehicles:
        # 10,000 round trips in Python took ~0.2 s of the time limit; most tasks need one)
        if not any(inst.round_trip(v, tid)[1] <= inst.vehicles[v].battery_wh for v in capable):
            costs = {v: inst.round_trip(v, tid)[1] for v in capable}
            bad.append(tid)
            v = min(capable, key=lambda c: costs[c] - inst.vehicles[c].battery_wh)
            need, have = costs[v], inst.vehicles[v].battery_wh
            issues.append(DiagnosisIssue(
                kind="not_enough_energy", task=tid, vehicle=v, need_wh=round(need, 2), have_wh=round(have, 2),
                message=(f"Task {tid} needs {need:.1f} Wh to reach, do and report back, even on its best "
                         f"vehicle {v}, which has {have:.1f} Wh."),
            ))
            relax.append(Relaxation(kind="raise_battery", vehicle=v, battery_wh=_round_up(need * 1.02),
                                    message=f"Raise {v}'s battery to {_round_up(need * 1.02):g} Wh"))
            relax.append(Relaxation(kind="drop_task", task=tid, message=f"Drop task {tid}"))
    active = [inst.vehicles[v] for v in inst.active_vehicles]
    for i, a in enumerate(active):
        for b in active[i + 1 :]:
            if distance_m(inst.lonlat(a.start), inst.lonlat(b.start)) < SAME_PLACE_M:
                issues.append(DiagnosisIssue(
                    kind="shared_start", vehicle=b.id,
                    message=f"{a.id} and {b.id} start on the same spot; at most one vehicle may be at a place.",
                ))
    if not issues:
        return None
    return Diagnosis(summary=_summary(issues), issues=issues, relaxations=relax, infeasible_tasks=bad)


def _alternatives(payload: str, survey: bool, carried: set[str]) -> list[str]:
    kinds = [p for p in sorted(carried) if p != payload]
    if survey:
        # a survey wants an imaging sensor with a useful swath; sonars first
        kinds.sort(key=lambda p: (p not in SURVEY_PAYLOADS, p))
    return kinds[:3]


def _round_up(x: float) -> float:
    step = 10.0 if x > 100 else 1.0
    return math.ceil(x / step) * step


def _summary(issues: list[DiagnosisIssue]) -> str:
    tasks = sorted({i.task for i in issues if i.task})
    if tasks:
        return f"No plan: {len(tasks)} task(s) cannot be done as stated ({', '.join(tasks[:6])}). " + issues[0].message
    return "No plan: " + issues[0].message


def post_diagnose(mission: Mission, solve: Solver, budget_s: float, reason: str) -> Diagnosis:
    """Each task is feasible alone but the whole found no plan: look for the relaxations that work."""
    t_end = time.monotonic() + budget_s
    relax: list[Relaxation] = []
    per_try = max(0.3, min(2.0, budget_s / max(4, len(mission.tasks) + 4)))
    droppable: list[str] = []
    for t in mission.tasks:
        if time.monotonic() > t_end or len(droppable) >= 5:
            break
        rest = mission.model_copy(update={"tasks": [x for x in mission.tasks if x.id != t.id]})
        if rest.tasks and solve(rest, per_try):
            droppable.append(t.id)
            relax.append(Relaxation(kind="drop_task", task=t.id, verified=True,
                                    message=f"Drop task {t.id}: the rest then has a plan"))
    factor = _battery_factor(mission, solve, per_try, t_end)
    if factor is not None:
        for v in mission.vehicles:
            if v.available:
                relax.append(Relaxation(
                    kind="raise_battery", vehicle=v.id, battery_wh=_round_up(v.battery_wh * factor), verified=True,
                    message=f"Raise {v.id}'s battery to {_round_up(v.battery_wh * factor):g} Wh (all batteries ×{factor:.2f})",
                ))
    # a task only one vehicle can do is that vehicle's for sure; among the tasks whose removal
    # helps, the ones with a choice of vehicle are those that "cannot be allocated" (the paper)
    capable = {t.id: [v.id for v in mission.vehicles if v.available and t.payload in v.payloads]
               for t in mission.tasks}
    flexible = [t for t in droppable if len(capable[t]) > 1] or droppable
    parts = [f"No plan found ({reason}), though every task is feasible on its own."]
    if flexible:
        parts.append(f"{', '.join(flexible)} cannot be allocated with the energy left.")
    if droppable:
        parts.append(f"Dropping any one of {', '.join(droppable)} makes it solvable.")
    if factor is not None:
        parts.append(f"Batteries {factor:.2f}× larger make it solvable.")
    issues = [DiagnosisIssue(kind="jointly_infeasible", message=" ".join(parts))]
    relax.sort(key=lambda r: (r.kind != "drop_task", r.task not in flexible))
    return Diagnosis(summary=" ".join(parts), issues=issues, relaxations=relax, infeasible_tasks=flexible)


def _battery_factor(mission: Mission, solve: Solver, per_try: float, t_end: float) -> float | None:
    def scaled(f: float) -> Mission:
        return mission.model_copy(update={"vehicles": [
            v.model_copy(update={"battery_wh": v.battery_wh * f}) for v in mission.vehicles
        ]})

    hi = 4.0
    if time.monotonic() > t_end or not solve(scaled(hi), per_try):
        return None
    lo = 1.0
    for _ in range(5):
        if time.monotonic() > t_end:
            break
        mid = (lo + hi) / 2
        if solve(scaled(mid), per_try):
            hi = mid
        else:
            lo = mid
    return hi
