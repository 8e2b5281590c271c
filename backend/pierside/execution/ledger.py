"""The step ledger: what a fleet's step records say, whoever keeps them (simulator or real vehicles).

A fleet keeps one `simulator.StepRecord` per plan step (keyed (plan number, step index)) and a
list of the plans switched in (`plans`, each with its `offset_s`). From those alone come the
progress, the makespans and the prediction the executive shows and alerts on; the functions here
are that arithmetic, so both fleets answer the same way: `FleetSimulator`'s methods call these
with its own records, plans, time and vehicle states (this module imports nothing of the
simulator at run time, so the simulator may import it).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # only for the hints: simulator.py may import this module without a cycle
    from .simulator import StepRecord


def part_of(plans: list[dict[str, Any]], vehicle: str) -> int:
    """The number of the plan whose part the vehicle runs now: the latest given to it (a plan with
    `vehicles` was given to those only, the others went on with theirs; none: to every vehicle)."""
    for no in range(len(plans) - 1, -1, -1):
        given = plans[no].get("vehicles")
        if given is None or vehicle in given:
            return no
    return 0


def current_plan_records(records: dict[tuple[int, int], StepRecord], plans: list[dict[str, Any]]) -> list[StepRecord]:
    """Every vehicle's records of the part it runs now (`part_of`)."""
    parts: dict[str, int] = {}
    out = []
    for r in records.values():
        no = parts.get(r.vehicle)
        if no is None:
            no = parts[r.vehicle] = part_of(plans, r.vehicle)
        if r.plan_no == no:
            out.append(r)
    return out


def progress(records: dict[tuple[int, int], StepRecord], plans: list[dict[str, Any]], delivered: set[str],
             tasks_total: int) -> dict[str, Any]:
    cur = current_plan_records(records, plans)
    done = sum(1 for r in cur if r.status == "done")
    return {"steps_done": done, "steps_total": len(cur),
            "fraction": round(done / len(cur), 4) if cur else 1.0,
            "delivered_tasks": sorted(delivered), "tasks_total": tasks_total}


def planned_makespan(records: dict[tuple[int, int], StepRecord], plans: list[dict[str, Any]]) -> float:
    offset = plans[-1]["offset_s"] if plans else 0.0
    return max((r.planned_end_s for r in current_plan_records(records, plans)), default=offset)


def actual_makespan(records: dict[tuple[int, int], StepRecord]) -> float:
    return max((r.actual_end_s for r in records.values() if r.actual_end_s is not None), default=0.0)


def predict(records: dict[tuple[int, int], StepRecord], plans: list[dict[str, Any]], t_now: float,
            vehicles: Iterable[str], active: Callable[[str], bool], *, timed: bool = False,
            factors: dict[str, float] | None = None) -> dict[str, Any]:
    """Predicted end of every vehicle's part: its remaining planned durations scaled by `factors`
    (per action type; default 1) after what it did; in a timed plan a step also waits for its start."""
    f = factors or {}
    cur = current_plan_records(records, plans)
    per: dict[str, dict[str, float]] = {}
    for vid in vehicles:
        recs = sorted((r for r in cur if r.vehicle == vid), key=lambda r: (r.planned_start_s, r.step))
        planned_end = max((r.planned_end_s for r in recs), default=t_now)
        t = t_now
        end = None
        for r in recs:
            k = f.get(r.action, 1.0)
            if r.status == "done":
                end = r.actual_end_s
                continue
            if r.status in ("abandoned", "cancelled"):
                continue
            if not active(vid):
                break
            if r.status == "running":
                elapsed = t - (r.actual_start_s or t)
                t += max(r.planned_duration_s * k - elapsed, 0.0)
            else:
                if timed:
                    t = max(t, r.planned_start_s)
                t += r.planned_duration_s * k
            end = t
        end = t_now if end is None else end
        per[vid] = {"predicted_end_s": round(end, 3), "planned_end_s": round(planned_end, 3),
                    "predicted_delay_s": round(end - planned_end, 3)}
    pm = max((p["predicted_end_s"] for p in per.values()), default=t_now)
    planned = planned_makespan(records, plans)
    return {"vehicles": per, "predicted_makespan_s": round(pm, 3), "planned_makespan_s": round(planned, 3),
            "predicted_delay_s": round(pm - planned, 3)}


def step_event(kind: str, rec: StepRecord, t: float) -> dict[str, Any]:
    """A step event, the same dict as `FleetSimulator._event` makes."""
    ev: dict[str, Any] = {
        "kind": kind, "vehicle": rec.vehicle, "action": rec.action, "task": rec.task, "step": rec.step,
        "plan_id": rec.plan_id, "planned_start_s": round(rec.planned_start_s, 3),
        "planned_end_s": round(rec.planned_end_s, 3), "actual_s": round(t, 3), "sim_time_s": round(t, 3),
    }
    if kind in ("end", "abandoned") and rec.actual_start_s is not None:
        dur = t - rec.actual_start_s
        ev.update(actual_start_s=round(rec.actual_start_s, 3), actual_duration_s=round(dur, 3),
                  planned_duration_s=round(rec.planned_duration_s, 3),
                  delta_s=round(dur - rec.planned_duration_s, 3),
                  late_s=round(t - rec.planned_end_s, 3))
    return ev


def stop_steps(records: Iterable[StepRecord], t: float, events: list[dict[str, Any]]) -> None:
    """A step in progress is abandoned (its data does not count); steps not started are cancelled."""
    for rec in records:
        if rec.status == "running":
            rec.status = "abandoned"
            rec.actual_end_s = t
            events.append(step_event("abandoned", rec, t))
        elif rec.status == "pending":
            rec.status = "cancelled"
