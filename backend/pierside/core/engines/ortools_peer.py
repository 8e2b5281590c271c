"""The general-purpose peer: OR-Tools' vehicle routing solver set up for these missions.

What an engineer would reach for first: `pywrapcp` routing with
- multi-depot open routes: vehicle v starts at its current position and ends at its depot;
- one node per sample task; two nodes per survey (one per direction) in a disjunction, so the
  solver visits exactly one of them and so picks the direction;
- vehicle-specific transit times (speed) with the task's service time on its outgoing arcs
  (duration of the task + one `communicate` at the depot, which every task needs);
- energy as a second dimension with per-vehicle capacity = battery (moves at the vehicle's
  Wh/m, tasks at their own energy);
- capability (payload) through each node's allowed vehicles (`VehicleVar(i).SetValues`);
- makespan as the objective: a large global span cost on the time dimension, plus the total
  time as arc cost so unbalanced slack is not free;
- first solution by parallel cheapest insertion, then guided local search until the time limit.

Every task is in a disjunction with a large penalty, so the solver always has a (possibly
partial) solution to improve; a final solution that still drops a task is no plan.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .base import EngineResult, Improvement, ProgressFn
from .fleet.model import ENERGY_TOL_WH, FleetModel
from .fleet.steps import routes_to_steps
from .peer_nodes import PeerNodes, RoutingPeer

TIME_SCALE = 100  # 1/100 s
ENERGY_SCALE = 10_000  # 1/10 mWh
SPAN_COEFF = 100
MAX_MATRIX_ENTRIES = 40_000_000  # per-vehicle time and energy matrices, V * N^2 each


class OrToolsEngine(RoutingPeer):
    name = "ortools"
    label = "OR-Tools"
    modules = ("ortools", "ortools.constraint_solver.pywrapcp")
    description = (
        "OR-Tools vehicle routing (multi-depot, per-vehicle speeds and batteries, payload "
        "capability, makespan via global span cost, guided local search)"
    )

    def __init__(self, first_solution: str = "PARALLEL_CHEAPEST_INSERTION") -> None:
        self.first_solution = first_solution

    def _solve(self, m: FleetModel, nodes: PeerNodes, limit: float, on_progress: ProgressFn | None,
               t0: float) -> EngineResult:
        from ortools.constraint_solver import pywrapcp, routing_enums_pb2

        V = m.n_vehicles
        ok = m.usable()
        node_task, node_code, groups = nodes.task, nodes.code, nodes.groups
        N = nodes.n
        if V * N * N > MAX_MATRIX_ENTRIES:
            return EngineResult(
                "error",
                message=f"mission too large for the OR-Tools peer ({V} vehicles x {N} nodes); use the fleet engine",
            )
        tasks = node_task
        is_task = tasks >= 0
        svc_s = np.zeros((V, N))
        svc_wh = np.zeros((V, N))
        svc_s[:, is_task] = m.task_s[:, tasks[is_task]] + m.comm_s
        svc_wh[:, is_task] = m.task_wh[:, tasks[is_task]]
        time_mats, energy_mats = [], []
        for v in range(V):
            leg = nodes.leg(m, v)  # its PopUps at its class's speed
            tm = np.ceil((leg / m.speed[v] + svc_s[v][:, None]) * TIME_SCALE)
            em = np.ceil((leg * m.wh_per_m[v] + svc_wh[v][:, None]) * ENERGY_SCALE)
            tm[v, V + v] = 0  # an unused vehicle stays where it is
            em[v, V + v] = 0
            time_mats.append(tm.astype(np.int64).tolist())
            energy_mats.append(em.astype(np.int64).tolist())
        # a route leaves each node at most once, by an arc no longer than that node's longest
        horizon = max(sum(max(row) for row in tm) for tm in time_mats) + 1

        manager = pywrapcp.RoutingIndexManager(N, V, list(range(V)), list(range(V, 2 * V)))
        routing = pywrapcp.RoutingModel(manager)
        # plain Python transit callbacks over precomputed matrices: measured faster here than
        # RegisterTransitMatrix (same search, about 3x more of it in the same time)
        idx_to_node = [manager.IndexToNode(i) for i in range(routing.Size() + V)]

        def make(mat: list[list[int]]):
            return lambda i, j: mat[idx_to_node[i]][idx_to_node[j]]

        t_cbs = [routing.RegisterTransitCallback(make(time_mats[v])) for v in range(V)]
        e_cbs = [routing.RegisterTransitCallback(make(energy_mats[v])) for v in range(V)]
        for v in range(V):
            routing.SetArcCostEvaluatorOfVehicle(t_cbs[v], v)
        routing.AddDimensionWithVehicleTransits(t_cbs, 0, horizon, True, "Time")
        time_dim = routing.GetDimensionOrDie("Time")
        time_dim.SetGlobalSpanCostCoefficient(SPAN_COEFF)
        caps = [max(0, int(math.floor((float(m.battery_wh[v]) - ENERGY_TOL_WH) * ENERGY_SCALE))) for v in range(V)]
        routing.AddDimensionWithVehicleTransitAndCapacity(e_cbs, 0, caps, True, "Energy")

        penalty = horizon * (SPAN_COEFF + 1) * 10
        for t, group in enumerate(groups):
            allowed = [int(v) for v in np.flatnonzero(ok[:, t])]
            for node in group:
                routing.VehicleVar(manager.NodeToIndex(node)).SetValues([-1, *allowed])
            routing.AddDisjunction([manager.NodeToIndex(n) for n in group], penalty, 1)

        improvements: list[Improvement] = []
        first: list[float] = []

        def makespan_now() -> float:
            return max(time_dim.CumulVar(routing.End(v)).Value() for v in range(V)) / TIME_SCALE

        def at_solution() -> None:
            try:
                dropped = sum(
                    1 for g in groups if all(routing.NextVar(manager.NodeToIndex(n)).Value() == manager.NodeToIndex(n) for n in g)
                )
                if dropped:
                    return
                ms = makespan_now()
            except Exception:  # noqa: BLE001 - progress is a bonus
                return
            now = time.perf_counter() - t0
            if not first:
                first.append(now)
            if not improvements or ms < improvements[-1].makespan_s - 1e-6:
                imp = Improvement(now, ms)
                improvements.append(imp)
                if on_progress is not None:
                    on_progress(imp)

        routing.AddAtSolutionCallback(at_solution)
        params = pywrapcp.DefaultRoutingSearchParameters()
        params.first_solution_strategy = getattr(routing_enums_pb2.FirstSolutionStrategy, self.first_solution)
        params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
        remaining = limit - (time.perf_counter() - t0) - 0.05
        params.time_limit.FromMilliseconds(max(50, int(remaining * 1000)))
        sol = routing.SolveWithParameters(params)
        if sol is None:
            status = routing.status()
            timeout = status in (routing_enums_pb2.RoutingSearchStatus.ROUTING_FAIL_TIMEOUT,)
            return EngineResult(
                "timeout" if timeout else "unsolvable",
                message=f"OR-Tools found no solution (status {status})",
                improvements=improvements,
            )
        routes: list[list[int]] = []
        for v in range(V):
            r, i = [], routing.Start(v)
            while not routing.IsEnd(i):
                node = manager.IndexToNode(i)
                if node_task[node] >= 0:
                    r.append(node_code[node])
                i = sol.Value(routing.NextVar(i))
            routes.append(r)
        done = {n >> 1 for r in routes for n in r}
        missing = [m.task_ids[t] for t in range(m.n_tasks) if t not in done]
        if missing:
            return EngineResult(
                "unsolvable",
                message=(
                    f"OR-Tools could not fit tasks {', '.join(missing[:8])}{'…' if len(missing) > 8 else ''} "
                    f"within the vehicles' batteries in {limit:g} s"
                ),
                improvements=improvements,
            )
        return EngineResult(
            "solved",
            routes_to_steps(m, routes),
            first_plan_s=first[0] if first else time.perf_counter() - t0,
            improvements=improvements,
        )
