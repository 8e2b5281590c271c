"""An exact makespan optimum for small missions (CP-SAT), to calibrate the bound and the search.

One circuit per vehicle over its terminal (start -> ... -> depot, node 0) and the nodes of the
tasks it may do (a sample: one node; a survey: one node per direction), each optional; every task
is done exactly once by one vehicle in one direction; a vehicle's arcs sum to its route time
(travel / speed + the task's own time and its communicate on the arc leaving it) <= M, and its
energy to at most its battery. Minimise M. This is the fleet engine's own model of a plan, so
waits at shared places (the decoder's re-timing) are not in it: a plan's makespan can exceed the
optimum by those waits. Times are rounded up to 1/100 s per arc, so the optimum found is at most
that much per arc above the true one; CP-SAT's bound when it stops early is a proven lower bound.

    .venv/bin/python bench/exact.py t20v3-s1 --time-limit 60
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "backend"))

from pierside.core.engines.fleet.model import ENERGY_TOL_WH, FleetModel  # noqa: E402

TIME_SCALE = 100
ENERGY_SCALE = 10_000


def exact_makespan(model: FleetModel, time_limit_s: float = 60.0, workers: int = 2,
                   hint: list[list[int]] | None = None) -> dict[str, Any]:
    """{status, makespan_s (best found, None if none), bound_s (proven)}; OPTIMAL means makespan_s is optimal."""
    from ortools.sat.python import cp_model

    V, T = model.n_vehicles, model.n_tasks
    ok = model.usable()
    D = model.dist
    cm = cp_model.CpModel()
    horizon = 0
    visit: dict[tuple[int, int], Any] = {}  # (v, node) -> literal
    arc_lits: dict[tuple[int, int, int], Any] = {}
    times: list[Any] = []
    for v in range(V):
        nodes = [n for t in range(T) if ok[v, t] for n in ((2 * t, 2 * t + 1) if model.is_survey[t] else (2 * t,))]
        if not nodes:
            continue
        sp, wpm = float(model.speed[v]), float(model.wh_per_m[v])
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
    if hint:
        for v, r in enumerate(hint):
            for (vv, n), lit in visit.items():
                if vv == v:
                    cm.add_hint(lit, n in r)
    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = time_limit_s
    solver.parameters.num_workers = workers
    status = solver.solve(cm)
    name = solver.status_name(status)
    found = status in (cp_model.OPTIMAL, cp_model.FEASIBLE)
    return {"status": name, "makespan_s": solver.objective_value / TIME_SCALE if found else None,
            "bound_s": solver.best_objective_bound / TIME_SCALE if found or status == cp_model.UNKNOWN else None}


def main(argv: list[str] | None = None) -> int:
    import missions as bench_missions

    from pierside.core.instance import compile_mission
    from pierside.models.mission import Mission

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("missions", nargs="+")
    ap.add_argument("--time-limit", type=float, default=60.0)
    args = ap.parse_args(argv)
    for name in args.missions:
        m = bench_missions.suite([name])[name]
        model = FleetModel.from_instance(compile_mission(Mission.model_validate(m)))
        print(name, exact_makespan(model, args.time_limit), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
