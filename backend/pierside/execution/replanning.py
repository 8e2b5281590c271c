"""A replan's mission, and a vehicle's way home, built from a fleet's state now.

The executive (`manager`) decides who takes work and when to switch; here is what it plans from,
the same for the simulated fleet and real vehicles (it reads only the `Fleet` boundary):

- `replan_doc`: the fleet's mission as it is now (positions, batteries rounded down to the mWh,
  a vehicle out of battery or not taking work marked unavailable), its tasks those not delivered;
  data on board a vehicle that takes work is that vehicle's hand-over (`SampleTask.held_by`, a
  millisecond where it is: the plan carries the data home); data on board one that takes no work
  is left out and said so (`left`), never a task for another vehicle to collect again. A task of
  the request's `tasks` whose data is delivered or held is the same: not a task to do again.
- `basis`: what a proposal was planned from (delivered and held data, who is stopped, failed or
  out of battery), to be held against the fleet when the proposal is confirmed.
- `assignments`: per vehicle, what a plan gives it.
- `home_doc`: the mission of one vehicle's way home (`core.home` plans it).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from typing import Any

from ..models.execution import ReplanAssignment
from ..models.mission import Mission, SampleTask, Task
from ..models.plan import PlanDocument
from .fleet import Fleet

# a held task's hand-over: long enough to be a real step, short enough to cost nothing
HELD_SAMPLE_S = 0.001
# a vehicle whose part is not to be given work by default
OUT_OF_WORK = ("failed", "battery_empty")
_SUFFIX = re.compile(r"\s*\((replan|home of [^)]*) at \d+ s\)$")


def task_docs(known: dict[str, dict[str, Any]], mission: Mission) -> dict[str, dict[str, Any]]:
    """Every task document an execution has had (`known`), the current mission's winning; a held
    task's hand-over is not a task's document."""
    return {**known, **{t.id: t.model_dump(mode="json", exclude_none=True) for t in mission.tasks
                        if not (isinstance(t, SampleTask) and t.held_by)}}


def _fleet_now(fleet: Fleet, doc: dict[str, Any]) -> None:
    """The mission document's vehicles where the fleet is now, with what their batteries hold."""
    for v in doc["vehicles"]:
        lon, lat = fleet.lonlat(v["id"])
        v["position"] = [round(lon, 8), round(lat, 8)]
        v["battery_wh"] = max(0.0, math.floor(fleet.battery_wh(v["id"]) * 1000.0) / 1000.0)


def replan_doc(fleet: Fleet, takers: set[str], stopped: set[str], known: dict[str, dict[str, Any]],
               tasks: list[Task] | None = None) -> tuple[dict[str, Any], list[dict[str, str]]]:
    """The replan's mission document and the held tasks it leaves out ({task, vehicle, message})."""
    m = fleet.mission
    doc = m.model_dump(mode="json", by_alias=True, exclude_none=True)
    delivered = fleet.delivered()
    views = fleet.vehicle_views()
    _fleet_now(fleet, doc)
    working: set[str] = set()
    for v in doc["vehicles"]:
        if views[v["id"]]["status"] == "battery_empty" or v["battery_wh"] <= 1e-3 or v["id"] not in takers:
            v["available"] = False
        elif v.get("available", True):
            working.add(v["id"])
    positions = {v["id"]: v["position"] for v in doc["vehicles"]}
    docs = task_docs(known, m)
    holder = {tid: vid for vid, tids in fleet.held().items() for tid in tids - delivered}
    hand: dict[str, dict[str, Any]] = {}
    left: list[dict[str, str]] = []
    for tid, vid in sorted(holder.items()):
        if vid in working and tid in docs:
            # on board already: an instantaneous hand-over where the holder is (SampleTask.held_by)
            hand[tid] = {"id": tid, "type": "sample", "payload": docs[tid]["payload"], "point": positions[vid],
                         "duration_s": HELD_SAMPLE_S, "held_by": vid}
        else:
            status = views[vid]["status"]
            why = ("its part failed" if status == "failed" else "its battery is empty" if status == "battery_empty"
                   else "stopped" if vid in stopped else "taking no work")
            left.append({"task": tid, "vehicle": vid, "message": f"{tid}: held by {vid}, {why}: bring it home to deliver"})
    given = [t.model_dump(mode="json", exclude_none=True) for t in (m.tasks if tasks is None else tasks)]
    new_tasks: list[dict[str, Any]] = []
    seen: set[str] = set()
    for d in given:
        tid = d["id"]
        if tid in seen or tid in delivered or (tid in holder and tid not in hand):
            continue  # delivered, or held by a vehicle that takes no work: not collected again
        seen.add(tid)
        new_tasks.append(hand.get(tid, d))
    # data held on board must still be delivered, whatever replaces the remaining tasks
    new_tasks += [d for tid, d in hand.items() if tid not in seen]
    doc["tasks"] = new_tasks
    doc["name"] = f"{_SUFFIX.sub('', m.name)[:160]} (replan at {int(fleet.t)} s)"
    return doc, left


def home_doc(fleet: Fleet, vehicle: str, known: dict[str, dict[str, Any]]) -> tuple[dict[str, Any], list[str]]:
    """The mission of `vehicle`'s way home: the fleet as it is, only that vehicle available, its
    tasks the hand-overs of the data it holds; and those tasks."""
    m = fleet.mission
    doc = m.model_dump(mode="json", by_alias=True, exclude_none=True)
    _fleet_now(fleet, doc)
    for v in doc["vehicles"]:
        v["available"] = v["id"] == vehicle
    docs = task_docs(known, m)
    lon, lat = fleet.lonlat(vehicle)
    held = [tid for tid in sorted(fleet.held().get(vehicle, set()) - fleet.delivered()) if tid in docs]
    doc["tasks"] = [{"id": tid, "type": "sample", "payload": docs[tid]["payload"],
                     "point": [round(lon, 8), round(lat, 8)], "duration_s": HELD_SAMPLE_S, "held_by": vehicle}
                    for tid in held]
    doc["name"] = f"{_SUFFIX.sub('', m.name)[:160]} (home of {vehicle} at {int(fleet.t)} s)"
    return doc, held


def basis(fleet: Fleet, stopped: Iterable[str]) -> dict[str, Any]:
    """What a proposal is planned from, and must still hold when it is switched to."""
    views = fleet.vehicle_views()
    return {"delivered": sorted(fleet.delivered()),
            "held": {v: sorted(t) for v, t in sorted(fleet.held().items()) if t},
            "stopped": sorted(stopped),
            "out": sorted(v for v, x in views.items() if x["status"] in OUT_OF_WORK)}


def assignments(fleet: Fleet, plan: PlanDocument, mission: Mission, takers: set[str]) -> list[ReplanAssignment]:
    """Per vehicle of the mission, what the plan gives it: the tasks it collects, the held data it
    delivers, its steps and when its part ends."""
    handed = {t.id for t in mission.tasks if isinstance(t, SampleTask) and t.held_by}
    views = fleet.vehicle_views()
    out = []
    for v in mission.vehicles:
        steps = [s for s in plan.steps if s.vehicle == v.id]
        out.append(ReplanAssignment(
            vehicle=v.id, takes_work=v.id in takers, status=views[v.id]["status"] if v.id in views else None,
            tasks=sorted({s.task for s in steps if s.action in ("survey", "sample") and s.task and s.task not in handed}),
            delivers=sorted({s.task for s in steps if s.action == "communicate" and s.task in handed}),
            steps=len(steps), end_s=round(max(s.end_s for s in steps), 3) if steps else None))
    return out


def gets_text(given: list[ReplanAssignment], left: list[dict[str, str]]) -> str:
    """What each vehicle gets, in words (the proposal's message)."""
    bits = []
    for a in given:
        what = ", ".join(a.tasks) or "no task"
        if a.delivers:
            what += f" (delivers {', '.join(a.delivers)})"
        if not a.takes_work:
            what = f"nothing ({a.status or 'idle'}, takes no work)"
        bits.append(f"{a.vehicle}: {what}")
    text = "; ".join(bits)
    if left:
        text += "; left: " + "; ".join(x["message"] for x in left)
    return text
