"""The state-of-the-art peer: PyVRP (hybrid genetic search / iterated local search) for these missions.

PyVRP minimises costs, not a makespan, so the makespan comes by bisection on the routes' maximum
duration (every vehicle's `shift_duration`): a first solve minimises the total route time with no
limit (an upper bound), then each step asks for routes no longer than the middle of what is
proven feasible (`hi`, the longest route of the best solution so far) and the lower end (`lo`, the
single-task bound at first, then each limit PyVRP could not meet in its slice: a heuristic
verdict, not a proof). Each step starts from the best solution so far.

The missions map onto PyVRP's data as the OR-Tools peer does onto its routing model:
- one vehicle type per vehicle, each with its own routing profile: duration = leg / speed plus
  the task's own time and its `communicate` on the arcs leaving a task; "distance" = energy
  (moves at the vehicle's Wh/m, tasks at their own) with `max_distance` = battery;
- start and end depots per vehicle (its position, its depot);
- a sample is one client, a survey two (one per direction) in a required group: exactly one;
- payload capability: arcs into a task the vehicle cannot do cost more energy than its battery.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np

from .base import EngineResult, Improvement, ProgressFn
from .fleet.bound import trivial_bound
from .fleet.model import ENERGY_TOL_WH, FleetModel
from .fleet.steps import routes_to_steps
from .peer_nodes import PeerNodes, RoutingPeer

TIME_SCALE = 100  # 1/100 s
ENERGY_SCALE = 10_000  # 1/10 mWh
FIRST_SHARE = 0.25  # of the limit for the first, unconstrained solve
MIN_SLICE_S = 0.15
BISECT_STOP = 0.002  # stop when the bracket is within 0.2 % of the best makespan
# Building its per-vehicle duration and energy matrices (V x N^2 each) and PyVRP's first pass
# (its neighbourhoods and a first local search, which no MaxRuntime interrupts) take about this
# many matrix entries a second here (measured: t1000v30, 30 x 1460^2 = 64 M entries, took 7.8 s to
# build and 10.2 s more in the first solve, answering after 21 s on a 10-s limit). A mission over
# ENTRIES_PER_S x the limit is refused at once, saying why, instead of answering late.
ENTRIES_PER_S = 2_500_000


class PyVrpEngine(RoutingPeer):
    name = "pyvrp"
    label = "PyVRP"
    modules = ("pyvrp",)
    description = (
        "PyVRP (hybrid genetic search) peer: per-vehicle profiles for speed, energy as distance "
        "against the battery, makespan by bisection on the routes' maximum duration"
    )

    def _solve(self, m: FleetModel, nodes: PeerNodes, limit: float, on_progress: ProgressFn | None,
               t0: float) -> EngineResult:
        import pyvrp
        from pyvrp.stop import MaxRuntime

        V = m.n_vehicles
        ok = m.usable()
        node_task, node_code, groups = nodes.task, nodes.code, nodes.groups
        N = nodes.n
        entries = V * N * N
        if entries > ENTRIES_PER_S * limit:
            return EngineResult("error", message=(
                f"mission too large for the PyVRP peer in {limit:g} s ({V} vehicles x {N} nodes: {entries / 1e6:.0f} M "
                f"matrix entries, about {entries / ENTRIES_PER_S:.0f} s to build and start its search here); "
                "use the fleet engine or a longer time limit"))
        tasks = node_task
        is_task = tasks >= 0
        big = int(np.ceil(float(m.battery_wh.max()) * ENERGY_SCALE)) * 4 + 1
        durations, energies = [], []
        for v in range(V):
            leg = nodes.leg(m, v)  # its PopUps at its class's speed
            svc_s = np.zeros(N)
            svc_wh = np.zeros(N)
            svc_s[is_task] = m.task_s[v, tasks[is_task]] + m.comm_s
            svc_wh[is_task] = m.task_wh[v, tasks[is_task]]
            dur = np.ceil((leg / m.speed[v] + svc_s[:, None]) * TIME_SCALE).astype(np.int64)
            en = np.ceil((leg * m.wh_per_m[v] + svc_wh[:, None]) * ENERGY_SCALE).astype(np.int64)
            cannot = np.zeros(N, dtype=bool)
            cannot[is_task] = ~ok[v, tasks[is_task]]
            en[:, cannot] = big
            np.fill_diagonal(dur, 0)
            np.fill_diagonal(en, 0)
            durations.append(dur)
            energies.append(en)
        locations = [pyvrp.Location(0.0, 0.0) for _ in range(N)]
        depots = [pyvrp.Depot(i) for i in range(2 * V)]
        group_of = {}
        client_groups = []
        for g in groups:
            if len(g) > 1:
                for n in g:
                    group_of[n] = len(client_groups)
                client_groups.append(pyvrp.ClientGroup([n - 2 * V for n in g], required=True))
        clients = [pyvrp.Client(n, required=n not in group_of, group=group_of.get(n)) for n in range(2 * V, N)]
        caps = [max(0, int(math.floor((float(m.battery_wh[v]) - ENERGY_TOL_WH) * ENERGY_SCALE))) for v in range(V)]

        def vehicle_types(shift: int | None) -> list:
            return [
                pyvrp.VehicleType(
                    1, start_depot=v, end_depot=V + v, profile=v, max_distance=caps[v],
                    unit_distance_cost=0, unit_duration_cost=1,
                    **({} if shift is None else {"shift_duration": shift}),
                )
                for v in range(V)
            ]

        data = pyvrp.ProblemData(locations, clients, depots, vehicle_types(None), energies, durations, client_groups)
        # PyVRP warns when its penalties cannot grow beyond a bound: our large energy entries for
        # arcs a vehicle may not take are meant to be prohibitive
        warnings.filterwarnings("ignore", module="pyvrp")

        improvements: list[Improvement] = []
        first: list[float] = []
        best_routes: list[list[int]] | None = None
        best_ms = math.inf

        best_visits: list[list[int]] = []

        def visits_of(sol) -> list[list[int]]:  # noqa: ANN001 - client indices per vehicle
            visits: list[list[int]] = [[] for _ in range(V)]
            for r in sol.routes():
                visits[r.vehicle_type()] = [a.idx for a in r if a.is_client()]
            return visits

        def consider(res) -> bool:  # noqa: ANN001
            nonlocal best_routes, best_ms, best_visits
            sol = res.best
            if not sol.is_feasible() or not sol.is_complete():
                return False
            visits = visits_of(sol)
            routes = [[node_code[2 * V + c] for c in vs] for vs in visits]
            if m.feasible(routes):
                return False
            ms = m.makespan(routes)
            if ms < best_ms - 1e-6:
                best_routes, best_ms, best_visits = routes, ms, visits
                now = time.perf_counter() - t0
                if not first:
                    first.append(now)
                imp = Improvement(now, ms)
                improvements.append(imp)
                if on_progress is not None:
                    on_progress(imp)
            return True

        def left() -> float:
            return limit - (time.perf_counter() - t0) - 0.05

        if left() < MIN_SLICE_S:
            return EngineResult("timeout", message=(
                f"PyVRP peer: building its {V} matrices of {N} x {N} took {time.perf_counter() - t0:.1f} s of the "
                f"{limit:g} s; no time was left to search"))
        res = pyvrp.solve(data, MaxRuntime(max(MIN_SLICE_S, min(left(), FIRST_SHARE * limit))), seed=0,
                          collect_stats=False, display=False)
        consider(res)
        initial = res.best
        lo = int(trivial_bound(m) * TIME_SCALE)
        while best_routes is None and left() > MIN_SLICE_S:  # keep looking for a first complete plan
            res = pyvrp.solve(data, MaxRuntime(left()), seed=1, collect_stats=False, display=False,
                              initial_solution=initial)
            consider(res)
            initial = res.best
        while best_routes is not None and left() > MIN_SLICE_S:
            hi = int(math.ceil(best_ms * TIME_SCALE))
            if hi - lo <= BISECT_STOP * hi:
                break
            mid = (lo + hi) // 2
            steps_left = max(1, math.ceil(math.log2(max(2.0, (hi - lo) / max(1.0, BISECT_STOP * hi)))))
            slice_s = max(MIN_SLICE_S, left() / steps_left)
            data = data.replace(vehicle_types=vehicle_types(mid))
            # the best routes so far, evaluated under the new limit (a solution keeps the data
            # it was made with: handed over as it is, it would look feasible)
            initial = pyvrp.Solution(data, [pyvrp.Route(data, vs, v) for v, vs in enumerate(best_visits) if vs])
            res = pyvrp.solve(data, MaxRuntime(min(slice_s, left())), seed=0, collect_stats=False, display=False,
                              initial_solution=initial)
            if not (consider(res) and best_ms * TIME_SCALE <= mid + V):
                lo = mid
        if best_routes is None:
            return EngineResult("timeout", message=f"PyVRP found no complete plan within the batteries in {limit:g} s")
        return EngineResult("solved", routes_to_steps(m, best_routes), first_plan_s=first[0],
                            improvements=improvements)
