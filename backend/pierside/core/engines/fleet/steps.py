"""Routes -> the engine protocol's RawSteps (shared by the fleet engine and the OR-Tools peer)."""

from __future__ import annotations

from ..base import RawStep
from .model import FleetModel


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
        sp = float(model.speed[v])
        here, t = int(model.start[v]), 0.0

        def move(a: int, b: int, t: float, vid: str = vid, sp: float = sp) -> float:
            d = float(model.dist[a, b]) / sp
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
