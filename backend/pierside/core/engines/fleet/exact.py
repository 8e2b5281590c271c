"""An exact makespan optimum for small missions (CP-SAT): the fleet engine's portfolio partner.

One circuit per vehicle over its terminal (start -> ... -> depot, node 0) and the nodes of the
tasks it may do (a sample: one node; a survey: one node per direction), each optional; every task
is done exactly once by one vehicle in one direction; a vehicle's arcs sum to its route time
(travel / speed + the task's own time and its communicate on the arc leaving it) <= M, and its
energy to at most its battery. Minimise M. This is the fleet engine's own model of a plan, so
waits at shared places (the decoder's re-timing) are not in it. Times are rounded up to 1/100 s
per arc, energies up: a route it finds fits the battery. Proven optimal in about a second up to
a dozen tasks (bench: t8v2, t10v3, t12v3), where the anytime search can stall a few percent
above the optimum; at 20 tasks it rarely closes in 30 s.
"""

from __future__ import annotations

import math
import threading
from typing import Any

from .model import ENERGY_TOL_WH, FleetModel

TIME_SCALE = 100
ENERGY_SCALE = 10_000


def exact_makespan(model: FleetModel, time_limit_s: float = 60.0, workers: int = 2,
                   stop: threading.Event | None = None) -> dict[str, Any]:
    """{status, makespan_s, bound_s, routes}: CP-SAT's best (None if none) and proven bound.

    OPTIMAL means makespan_s is the optimum of this model (routes as node lists per vehicle).
    `stop`, when set, interrupts the solve (its best so far comes back).
    """
    from ortools.sat.python import cp_model

    V, T = model.n_vehicles, model.n_tasks
    ok = model.usable()
    cm = cp_model.CpModel()
    horizon = 0
    visit: dict[tuple[int, int], Any] = {}  # (v, node) -> literal
    arc_lits: dict[tuple[int, int, int], Any] = {}
    nodes_of: dict[int, list[int]] = {}
    times: list[Any] = []
    for v in range(V):
        nodes = [n for t in range(T) if ok[v, t] for n in ((2 * t, 2 * t + 1) if model.is_survey[t] else (2 * t,))]
        if not nodes:
            continue
        nodes_of[v] = nodes
        sp, wpm, D = float(model.speed[v]), float(model.wh_per_m[v]), model.cost_of(v)
        s, dpt = int(model.start[v]), int(model.depot[v])
        arcs, tcost, ecost = [], [], []
        unused = cm.new_bool_var(f"unused{v}")
        arcs.append((0, 0, unused))
        tcost.append(0)
        ecost.append(0)
        for i, n in enumerate(nodes, start=1):
            lit = cm.new_bool_var(f"v{v}_{n}")
            visit[v, n] = lit
            arcs.append((i, i, lit.Not()))
            tcost.append(0)
            ecost.append(0)
        for i in range(len(nodes) + 1):
            for j in range(len(nodes) + 1):
                if i == j or (i and j and nodes[i - 1] >> 1 == nodes[j - 1] >> 1):
                    continue
                a = s if i == 0 else int(model.node_out[nodes[i - 1]])
                b = dpt if j == 0 else int(model.node_in[nodes[j - 1]])
                svc_s = 0.0 if i == 0 else float(model.task_s[v, nodes[i - 1] >> 1]) + model.comm_s
                svc_wh = 0.0 if i == 0 else float(model.task_wh[v, nodes[i - 1] >> 1])
                lit = cm.new_bool_var(f"a{v}_{i}_{j}")
                arc_lits[v, i, j] = lit
                arcs.append((i, j, lit))
                tcost.append(int(math.ceil((float(D[a, b]) / sp + svc_s) * TIME_SCALE)))
                ecost.append(int(math.ceil((float(D[a, b]) * wpm + svc_wh) * ENERGY_SCALE)))
        cm.add_circuit(arcs)
        route_t = sum(c * lit for c, (_, _, lit) in zip(tcost, arcs, strict=True) if c)
        cm.add(sum(c * lit for c, (_, _, lit) in zip(ecost, arcs, strict=True) if c)
               <= int(math.floor((float(model.battery_wh[v]) - ENERGY_TOL_WH) * ENERGY_SCALE)))
        times.append(route_t)
        horizon += sum(max(0, c) for c in tcost)
        # an unused vehicle visits nothing
        for n in nodes:
            cm.add_implication(unused, visit[v, n].Not())
    for t in range(T):
        lits = [visit[v, n] for v in range(V) for n in (2 * t, 2 * t + 1) if (v, n) in visit]
        cm.add_exactly_one(lits)
    M = cm.new_int_var(0, horizon, "M")
    for rt in times:
        cm.add(rt <= M)
    cm.minimize(M)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = max(0.05, time_limit_s)
    solver.parameters.num_workers = workers
    solver.parameters.random_seed = 0
    done = threading.Event()
    if stop is not None:

        def watch() -> None:
            while not done.wait(0.02):
                if stop.is_set():
                    solver.stop_search()
                    return

        threading.Thread(target=watch, daemon=True).start()
    try:
        status = solver.solve(cm)
    finally:
        done.set()
    name = solver.status_name(status)
    found = status in (cp_model.OPTIMAL, cp_model.FEASIBLE)
    routes: list[list[int]] | None = None
    if found:
        routes = [[] for _ in range(V)]
        for v, nodes in nodes_of.items():
            nxt = {i: j for (vv, i, j), lit in arc_lits.items() if vv == v and solver.boolean_value(lit)}
            i = nxt.get(0, 0)
            while i != 0:
                routes[v].append(nodes[i - 1])
                i = nxt[i]
    return {"status": name, "makespan_s": solver.objective_value / TIME_SCALE if found else None,
            "bound_s": solver.best_objective_bound / TIME_SCALE if found or status == cp_model.UNKNOWN else None,
            "routes": routes}
