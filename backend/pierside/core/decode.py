"""Engine output -> the plan document's steps, re-timed exactly.

Engines keep their own clocks (LPG-TD in 32-bit floats, the fleet engine in estimates), so we
keep only what they decided (who does what, in which order, and who goes first at a shared
place), recompute every duration and energy from the instance, and give each step the earliest
start that respects: the vehicle's previous step, and at every place the vehicle that was there
before having left before the next one arrives.

Durations include what DUNE takes beyond distance / speed (`dune_timing`): a move that the
export ends with a PopUp lasts its transit plus the PopUp, a sample lasts the run out to its
loiter circle plus the task's time on it, a move out of a loiter the way back to its point, the
step after a PopUp the way back from where it left the vehicle, and a path whose bends DUNE flies
slower than its length (reversals through short legs) DUNE's time for it; energy follows the
durations, as the contract says.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

from ..models.mission import SampleTask
from ..models.plan import PlanStep
from . import dune_timing
from .engines.base import RawStep
from .instance import Instance


class DecodeError(ValueError):
    """The engine's plan does not make sense for this mission (unknown names, broken chains)."""


@dataclass
class _Step:
    raw: RawStep
    order: int
    duration: float
    start: float = 0.0
    popup_s: float = 0.0  # move: planned PopUp at its end (included in duration)
    join_s: float = 0.0  # sample: planned run out to the loiter circle (included in duration)
    after_s: float = 0.0  # the way back from where a PopUp left the vehicle (included in duration)

    @property
    def end(self) -> float:
        return self.start + self.duration


def _duration(inst: Instance, s: RawStep) -> float:
    if s.vehicle not in inst.vehicles:
        raise DecodeError(f"unknown vehicle {s.vehicle!r}")
    for loc in (s.frm, s.to):
        if loc not in inst.locations:
            raise DecodeError(f"unknown location {loc!r}")
    if s.action == "move":
        return inst.move_s(s.vehicle, s.frm, s.to)
    task = inst.tasks.get(s.task or "")
    if task is None:
        raise DecodeError(f"{s.action} names unknown task {s.task!r}")
    if s.action == "survey":
        if not task.is_survey or {s.frm, s.to} != set(task.locs):
            raise DecodeError(f"survey of {task.id} must run between its entry and exit")
        return inst.survey_s(s.vehicle, task.id)
    if s.action == "sample":
        if task.is_survey or s.frm != task.locs[0] or s.to != s.frm:
            raise DecodeError(f"sample of {task.id} must be at its point")
        return task.sample_s
    if s.action == "communicate":
        if s.frm != s.to:
            raise DecodeError("communicate does not move")
        return inst.communicate_s
    raise DecodeError(f"unknown action {s.action!r}")


def retime(inst: Instance, raw: list[RawStep]) -> list[_Step]:
    steps = [_Step(r, i, _duration(inst, r)) for i, r in enumerate(raw)]
    by_vehicle: dict[str, list[_Step]] = defaultdict(list)
    for st in sorted(steps, key=lambda x: (x.raw.start, x.order)):
        by_vehicle[st.raw.vehicle].append(st)
    for seq in by_vehicle.values():
        _add_dune_time(inst, seq)

    # stays: (vehicle, place, arriving step or None for the start, leaving step or None, engine time)
    stays: dict[str, list[tuple[str, _Step | None, _Step | None, float]]] = defaultdict(list)
    for v, seq in by_vehicle.items():
        here, arrived, arrive_t = inst.vehicles[v].start, None, 0.0
        for st in seq:
            if st.raw.frm != here:
                raise DecodeError(f"{v} starts {st.raw.action} at {st.raw.frm} but is at {here}")
            if st.raw.action in ("move", "survey"):
                stays[here].append((v, arrived, st, arrive_t))
                here, arrived = st.raw.to, st
                arrive_t = st.raw.start + (st.raw.duration if st.raw.duration is not None else st.duration)
        stays[here].append((v, arrived, None, arrive_t))

    # after[i] = steps j whose start must come before the end of step i (j leaves the place i enters)
    leave_before: dict[int, list[_Step]] = defaultdict(list)
    for occ in stays.values():
        occ.sort(key=lambda o: (o[3], o[1] is not None))
        for (v1, _a1, leave1, _t1), (v2, arrive2, _l2, _t2) in zip(occ, occ[1:], strict=False):
            if v1 == v2 or arrive2 is None:
                continue
            if leave1 is None:
                raise DecodeError(f"{v2} arrives where {v1} stays until the end")
            leave_before[arrive2.order].append(leave1)

    # longest-path relaxation over the difference constraints; bounded passes
    for _ in range(len(steps) + 2):
        changed = False
        for seq in by_vehicle.values():
            prev_end = 0.0
            for st in seq:
                start = prev_end
                for other in leave_before.get(st.order, ()):
                    start = max(start, other.start - st.duration)
                if start > st.start + 1e-9:
                    st.start, changed = start, True
                prev_end = st.end
        if not changed:
            return steps
    raise DecodeError("the engine's ordering at shared places is cyclic")


def _held(inst: Instance, task_id: str | None) -> bool:
    task = inst.mission.task(task_id or "")
    return isinstance(task, SampleTask) and task.held_by is not None


def _add_dune_time(inst: Instance, seq: list[_Step]) -> None:
    """One vehicle's steps in order: add the PopUps and loiter run-outs the vehicle will do, and
    time moves and surveys as DUNE flies their paths (bends, a start on a loiter circle or after
    a PopUp), never shorter than the path at the vehicle's speed (the export paces those)."""
    popped = from_loiter = False  # what the vehicle's previous step left it doing
    for k, st in enumerate(seq):
        r = st.raw
        speed = inst.vehicles[r.vehicle].speed
        st.after_s = dune_timing.AFTER_POPUP_S if popped and r.action != "communicate" else 0.0
        if r.action in ("move", "survey"):
            # what the fleet model charges too (the way back to a loiter's point, after a PopUp);
            # DUNE's estimate on the path only where it is longer (a reversal through a short leg)
            out_of_loiter = from_loiter and r.action == "move"
            base = st.duration + st.after_s + (float(dune_timing.loiter_exit_s(speed)) if out_of_loiter else 0.0)
            path = _step_path(inst, r)
            dune = dune_timing.move_time(inst.frame.to_xy_array(path).tolist(), speed,
                                         from_loiter=out_of_loiter, after_popup=bool(st.after_s))
            st.duration = max(base, dune.at(speed))
        if r.action == "move":
            nxt = seq[k + 1].raw.action if k + 1 < len(seq) else None
            if dune_timing.needs_popup(inst.move_m(r.vehicle, r.frm, r.to), nxt):
                st.popup_s = dune_timing.POPUP_S
        elif r.action == "sample" and not _held(inst, r.task):
            # a held task's sample is instantaneous bookkeeping: the vehicle does not loiter for it
            st.join_s = dune_timing.loiter_join_s(speed) + st.after_s
        elif r.action == "sample":
            st.after_s = 0.0
        st.duration += st.popup_s + st.join_s
        if r.action != "sample" or st.join_s > 0:
            popped, from_loiter = st.popup_s > 0, st.join_s > 0


def _step_path(inst: Instance, r: RawStep) -> list[tuple[float, float]]:
    """The polyline a move or survey step follows, from `frm` to `to`."""
    if r.action == "move":
        return inst.move_path(r.vehicle, r.frm, r.to)
    task = inst.tasks[r.task or ""]
    pts = list(task.path) if r.frm == task.locs[0] else list(reversed(task.path))
    return [inst.lonlat(r.frm), *pts[1:-1], inst.lonlat(r.to)]


def build_steps(inst: Instance, raw: list[RawStep]) -> list[PlanStep]:
    out: list[PlanStep] = []
    for st in sorted(retime(inst, raw), key=lambda x: (x.start, x.raw.vehicle, x.order)):
        r = st.raw
        veh = inst.vehicles[r.vehicle]
        path = None
        if r.action == "move":
            energy = veh.move_w * st.duration / 3600.0
            path = inst.move_path(r.vehicle, r.frm, r.to)
        elif r.action == "survey":
            task = inst.tasks[r.task or ""]
            energy = (veh.move_w + task.power_w) * st.duration / 3600.0
            path = _step_path(inst, r)
        elif r.action == "sample":
            energy = inst.tasks[r.task or ""].power_w * st.duration / 3600.0
        else:
            energy = 0.0
        out.append(
            PlanStep(
                vehicle=r.vehicle,
                action=r.action,  # type: ignore[arg-type]
                task=r.task,
                **{"from": r.frm},
                to=r.to,
                start_s=st.start,
                duration_s=st.duration,
                energy_wh=round(energy, 9),
                path=path,
                popup_s=st.popup_s if r.action == "move" else None,
                loiter_join_s=st.join_s if r.action == "sample" else None,
            )
        )
    return out


def makespan(steps: list[PlanStep]) -> float:
    return max((s.start_s + s.duration_s for s in steps), default=0.0)
