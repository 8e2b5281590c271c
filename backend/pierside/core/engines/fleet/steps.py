"""Routes -> the engine protocol's RawSteps (shared by the fleet engine and the OR-Tools peer)."""

from __future__ import annotations

from dataclasses import dataclass

from ... import dune_timing
from ..base import RawStep
from .model import FleetModel


def move_s(model: FleetModel, v: int, a: int, b: int) -> float:
    """A move's seconds as the decoder times it (never less): transit, the way back to a loiter's
    point first, and the PopUp at its end if any."""
    return (float(model.high_of(v)[a, b]) / float(model.speed[v]) + model.popup_s * bool(model.popup_of(v)[a, b])
            + model.exit_s(v) * bool(model.exits[a, b]))


def routes_to_steps(model: FleetModel, routes: list[list[int]]) -> list[RawStep]:
    """Per vehicle, in order: moves, surveys / samples, the move home, then one communicate per task.

    Start times are the back-to-back estimates from t = 0 (the decoder re-times them exactly and
    adds waits at shared places).
    """
    out: list[RawStep] = []
    names = model.loc_names
    for v, route in enumerate(routes):
        if not route:
            continue
        vid = model.vehicle_ids[v]
        here, t = int(model.start[v]), 0.0

        def move(a: int, b: int, t: float, vid: str = vid, v: int = v) -> float:
            d = move_s(model, v, a, b)
            out.append(RawStep(vid, "move", None, names[a], names[b], t, d))
            return t + d

        for node in route:
            task = node >> 1
            a, b = int(model.node_in[node]), int(model.node_out[node])
            if here != a:
                t = move(here, a, t)
            dur = float(model.task_s[v, task])
            tid = model.task_ids[task]
            if model.is_survey[task]:
                out.append(RawStep(vid, "survey", tid, names[a], names[b], t, dur))
            else:
                out.append(RawStep(vid, "sample", tid, names[a], names[a], t, dur))
            t += dur
            here = b
        depot = int(model.depot[v])
        if here != depot:
            t = move(here, depot, t)
        for node in route:
            out.append(RawStep(vid, "communicate", model.task_ids[node >> 1], names[depot], names[depot], t, model.comm_s))
            t += model.comm_s
    return out


@dataclass
class Timed:
    """One action of a schedule: what, where, when."""

    vehicle: int
    action: str  # move | survey | sample | communicate
    task: int  # -1 for moves
    frm: int
    to: int
    duration: float
    start: float = 0.0

    @property
    def end(self) -> float:
        return self.start + self.duration


class ScheduleError(ValueError):
    """The routes make one vehicle wait forever for another (it stays where the first must go)."""


def schedule(model: FleetModel, routes: list[list[int]], gap: float = 0.0) -> list[Timed]:
    """Earliest start times for the routes' actions with waits at shared places.

    The same reading as the plan decoder: per vehicle its actions in order, `gap` seconds apart;
    at each place the vehicles come in the order of their back-to-back arrival times, and a
    vehicle may only arrive (end its move) once the one before it there has left (started its
    next move). Raises ScheduleError when a vehicle must arrive where another stays for good.
    """
    acts: list[list[Timed]] = []

    for v, route in enumerate(routes):
        seq: list[Timed] = []
        if route:
            here = int(model.start[v])
            for node in route:
                task = node >> 1
                a, b = int(model.node_in[node]), int(model.node_out[node])
                if here != a:
                    seq.append(Timed(v, "move", -1, here, a, move_s(model, v, here, a)))
                kind = "survey" if model.is_survey[task] else "sample"
                seq.append(Timed(v, kind, task, a, b, float(model.task_s[v, task])))
                here = b
            depot = int(model.depot[v])
            if here != depot:
                seq.append(Timed(v, "move", -1, here, depot, move_s(model, v, here, depot)))
            seq.extend(Timed(v, "communicate", n >> 1, depot, depot, model.comm_s) for n in route)
        for st, nxt in zip(seq, seq[1:], strict=False):
            # the decoder times the way back from a PopUp's spot on the task after it: the move
            # arrives that much earlier (it matters where vehicles share a place)
            if st.action == "move" and nxt.action in ("survey", "sample") and model.popup_of(v)[st.frm, st.to]:
                back = min(st.duration, model.popup_s - dune_timing.POPUP_S)
                st.duration -= back
                nxt.duration += back
        t = 0.0
        for st in seq:
            st.start = t
            t = st.end + gap
        acts.append(seq)
    # stays: place -> [(vehicle, arriving action or None, leaving action or None, arrival time)]
    stays: dict[int, list[tuple[int, Timed | None, Timed | None, float]]] = {}
    for v, seq in enumerate(acts):
        here, arrived, t_arr = int(model.start[v]), None, 0.0
        for st in seq:
            if st.action in ("move", "survey"):
                stays.setdefault(here, []).append((v, arrived, st, t_arr))
                here, arrived, t_arr = st.to, st, st.end
        stays.setdefault(here, []).append((v, arrived, None, t_arr))
    after: dict[int, list[Timed]] = {}
    for occ in stays.values():
        occ.sort(key=lambda o: (o[3], o[1] is not None))
        for (v1, _, leave1, _), (v2, arrive2, _, _) in zip(occ, occ[1:], strict=False):
            if v1 == v2 or arrive2 is None:
                continue
            if leave1 is None:
                raise ScheduleError(
                    f"{model.vehicle_ids[v2]} must go to {model.loc_names[arrive2.to]}, "
                    f"where {model.vehicle_ids[v1]} stays"
                )
            after.setdefault(id(arrive2), []).append(leave1)
    n = sum(len(s) for s in acts)
    for _ in range(n + 2):
        changed = False
        for seq in acts:
            prev_end = -gap
            for st in seq:
                start = prev_end + gap
                for other in after.get(id(st), ()):
                    start = max(start, other.start + gap - st.duration)
                if start > st.start + 1e-9:
                    st.start, changed = start, True
                prev_end = st.end
        if not changed:
            return [st for seq in acts for st in seq]
    raise ScheduleError("the order at shared places is cyclic")
