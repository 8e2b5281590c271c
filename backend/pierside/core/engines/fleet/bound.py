"""Lower bounds on the makespan.

Every plan is, per vehicle, one walk start -> tasks -> depot plus its `communicate`s (extra
sorties never help, see `construct`); waits at shared places only add time. So for any plan,
with S_v the tasks vehicle v does, k = |S_v| > 0:

    makespan >= time_v = travel_v / speed_v + sum_{t in S_v} (task_s[v,t] + communicate_s)

and the bounds below only under-estimate travel_v.

1. Single task (`trivial_bound`): the vehicle that does t flies start -> t -> depot at least
   (triangle inequality), so makespan >= min over capable v (whose battery allows that round
   trip) of round_trip(v, t), for every t.

2. Exclusive walks (`exclusive_tasks`, `path_bound`): the tasks only v can do (no other vehicle
   carries the payload, or can afford the round trip) are all on v's route. Adding a sample to a
   walk never shortens it (triangle inequality); a survey s may, by at most the distance between
   its ends, d_s (it carries the vehicle from its entry to its exit in its own time, which is at
   least d_s / speed). So v's travel is at least the shortest walk W start -> all of them -> depot
   less d_s for each other survey s it does. The walk is a TSP path, solved exactly by CP-SAT
   (`add_circuit`, a survey = two optional nodes, one per direction), or CP-SAT's proven bound
   when time runs out. makespan >= W / speed + the exclusive tasks' own time and communicates
   (a survey's time pays for its d_s). Until a bench plan of t12v3 came in 3.8 s under the bound
   the relaxation below took W whole whatever else v did: a carried stretch counted twice, as
   the walk's travel and as the survey's time (`carry_credit`). In the
   generated missions this is often the binding bound: one vehicle is the only one with, say, a
   camera, and its walk through the camera contacts is the makespan.

3. Assignment relaxation (`assignment_bound`, a MIP solved by CP-SAT). Write the walk as edges
   e_0 = start -> first, e_i = t_i -> t_{i+1}, e_k = last -> depot. Each node t has exactly one
   incoming edge (from the start or another task v can do), and one outgoing edge (to another
   task or the depot). With, per vehicle v and task t (minimised over t's orientations o):
       in[v,t]  = min over predecessors p of dist(p, entry_o(t))
       out[v,t] = min over successors q of dist(exit_o(t), q)
       io[v,t]  = min over o of (in_o + out_o) / 2
       ds[v] = min over t of dist(start, t),  dd[v] = min over t of dist(t, depot)
   we have, for every v with k > 0:
       travel_v >= sum in[v,t] + dd[v]                  (incoming edges, plus the last leg)
       travel_v >= sum out[v,t] + ds[v]                 (outgoing edges, plus the first leg)
       travel_v >= sum io[v,t] + (ds[v] + dd[v]) / 2    (each edge split half/half between its ends)
       travel_v >= exclusive walk of v - sum of d_s x[v,s] over the other surveys s   (2.)
   and, for a pair of tasks i, j far apart (`pair_travel`: start -> one -> the other -> depot,
   each leg a shortest path in the graph of tasks, where surveys on the way carry the vehicle),
       travel_v >= pair(v, i, j) * (x[v,i] + x[v,j] - 1)
   which the out-and-back terms miss: they see only the farther of the two. Only pairs whose
   route is over 5 % longer than that, the 25 T with the most seconds over it (more rows slow the
   probes down where the relaxation does not close). Measured (bench/run.py's bound, 20-30 s):
   t10v3 4231.7 -> 4766.9 s (optimum 4958.4), t20v3-s2 6281.5 -> 6376.7, t20v3-s3 6256.1 ->
   6404.0, t50v5-tight 5712.5 (the relaxation without them, solved) -> 6183-6194, t100v8-tight
   7793.0 -> 7914.6; t50v5, t100v8 and t200v10 within the probes' noise (+-1 %).
   Binary x[v,t] (v does t; only capable v whose round trip fits the battery), y[v] >= x[v,t],
   sum_v x[v,t] = 1, makespan M >= each travel bound / speed + sum x (task_s + communicate_s),
   M >= x[v,t] * round_trip(v,t), and energy: wh_per_m[v] * (each travel bound) + sum x task_wh
   <= battery[v]. Every real plan gives a feasible point of this MIP with M <= its makespan,
   so the MIP's optimum, and any proven bound on it (CP-SAT's best objective bound when the
   time runs out), is a lower bound. Coefficients are rounded in the safe direction (times and
   energies down, batteries up), so integer scaling cannot make the bound invalid; it can make
   it lower than the real optimum by up to 1/100 s per term. An infeasible MIP proves the
   mission unsolvable: no assignment of the tasks fits the batteries.

   Beside the per-vehicle forms, the fleet's shared travel (`routes_travel_bounds`): for all
   tasks and per payload group, the total travel of exactly k routes through them is at least a
   Held-Karp style Lagrangian bound over spanning forests; u[v] (v does one of the group's tasks)
   counts the routes exactly (y[v] <= sum x[v, .]: a vehicle is used only if it does a task), and
   the bound as a function of the count enters by the lines of its lower convex hull, less d_s
   for each survey outside a payload's group that one of the group's vehicles does.

   Solving: CP-SAT with linearization level 2 (its LP with the MIP's cuts) optimises for
   OPTIMISE_SHARE of the time (small missions close there); then probes: "is there a point with
   M <= m?" for m stepping up from the proven bound (`_solve_relaxation`). From 50 tasks CP-SAT's
   objective bound stalls (t50v5: ~4800 s whether it has 5 or 30 s) while the decision problem
   is proven infeasible quickly well above it: t50v5 5083 s in 5 s, 5307 s in 30 s; t100v8
   6197 s / 6442 s (optimisation alone: 6075 s). SCIP (in OR-Tools) was tried on the same model:
   5207-5293 s on t50v5 in 30 s, less than the probes, and less than CP-SAT in 5 s.

   What it misses: the MIP's own optimum is above what the probes prove in seconds (t50v5:
   CP-SAT's best assignment of the relaxation ~5660 s, proven 5083 s in 5 s): its LP splits
   every far task between all vehicles, each paying a fifth of the trip out. And travel inside a
   vehicle's region beyond its farthest task (the detours) is seen only through the fleet total.

4. Covering (`cover.py`, up to COVER_MAX_TASKS): no vehicle's set of tasks may need more than M
   of its farthest out-and-back plus their work, and the sets must cover every task; column
   generation on that covering LP, each proof checked with exact knapsacks. It runs between the
   relaxation's optimisation and its probes, from the bound proven by then, and the probes start
   from what it proves. t100v8: 6831 s at 30 s, where the probes alone reach 6327-6465 s.

`lower_bound` = the max of all four (the trivial one alone if OR-Tools is missing or fails).
"""

from __future__ import annotations

import atexit
import contextlib
import math
import threading
import time
import weakref
from collections.abc import Callable
from typing import Any

import numpy as np

from ...dune_timing import POPUP_AFTER_M, POPUP_S
from .cover import cover_bound
from .model import FleetModel

TIME_SCALE = 100.0  # CP-SAT works in 1/100 s
ENERGY_SCALE = 1000.0  # and in mWh
PATH_BOUND_MAX_NODES = 80  # beyond this the circuit model (nodes^2 arcs) is not worth building
LAGRANGE_SHARE = 0.1  # of the bound's time, at most, for the fleet travel's subgradient steps
OPTIMISE_SHARE = 0.3  # of the relaxation's time for CP-SAT's optimisation; the rest for probes on M
PROBE_SHARE = 0.5  # of the time left, per probe
PROBE_MIN_S = 0.5
PROBE_LINEARIZATION = 1
PROBE_GAP = 0.002  # stop probing when the interval or the step is this narrow (relative)
# the first step above the proven bound (relative), doubled on each proof: from 1 % rather than
# 2 % the proofs come sooner and go further (30 s: t100v8 6465 against 6400 s, t200v10 8312
# against 8271 s); it must stay above PROBE_GAP, or one timeout ends the probing
PROBE_STEP = 0.01
# pair terms (`pair_travel`): only pairs whose route is this much longer than the farther one's
# out-and-back, the PAIR_BUDGET * T with the most seconds over it; none beyond PAIRS_MAX_TASKS
# (more rows slowed the probes where the relaxation does not close: t100v8 6400 s with 2,500 rows,
# 6288 s with 6,000, 6328 s with none, 30 s each)
PAIR_GAIN = 0.05
PAIR_BUDGET = 25
PAIRS_MAX_TASKS = 250
# the covering bound (`cover`), run between the relaxation's optimisation and its probes: its
# share of the time left then (the probes, which start from it, get the rest), and where its LP
# is not worth building
COVER_SHARE = 0.7
COVER_MAX_TASKS = 300
BOUND_WORKERS = 1  # CP-SAT workers: one core beside the search (the bench may give it more)


def trivial_bound(model: FleetModel) -> float:
    """max over tasks of min over usable vehicles of the round trip (inf if some task has none)."""
    if model.n_tasks == 0:
        return 0.0
    secs, _ = model.round_trips()
    secs = np.where(model.usable(), secs, np.inf)
    return float(secs.min(axis=0).max()) if model.n_vehicles else math.inf


def carry_credit(model: FleetModel) -> np.ndarray:
    """(T,) metres a route can be shorter for doing task t: a survey carries the vehicle from its
    entry to its exit in its own time, so leaving it out of a route lengthens the route by at most
    the distance between its ends (triangle inequality; `dist_high`, never less than the real
    distance); a sample, whose two ends are one point, by nothing."""
    a = np.array([ls[0] for ls in model.task_locs], dtype=np.int64)
    b = np.array([ls[-1] for ls in model.task_locs], dtype=np.int64)
    return np.where(model.is_survey, model.dist_high[a, b], 0.0) if model.n_tasks else np.zeros(0)


def edge_minima(model: FleetModel) -> dict[str, np.ndarray]:
    """Per vehicle and task the minimal incoming / outgoing / half-half edge lengths (metres)."""
    V, T = model.n_vehicles, model.n_tasks
    ok = model.usable()
    D = model.dist
    nin, nout = model.node_in, model.node_out
    big = np.inf
    inn = np.full((V, T), big)
    inn_task = np.full((V, T), big)  # incoming from another task only (not the start)
    out = np.full((V, T), big)
    io = np.full((V, T), big)
    ds = np.zeros(V)
    dd = np.zeros(V)
    task_of_node = np.arange(2 * T) // 2
    for v in range(V):
        tasks = np.flatnonzero(ok[v])
        if tasks.size == 0:
            continue
        nodes = np.stack((2 * tasks, 2 * tasks + 1), axis=1).reshape(-1)
        # predecessors: start and every other usable task's exits; successors: entries and depot
        pred = D[nout[nodes][:, None], nin[nodes][None, :]]  # (N, N): from node a's exit to node b's entry
        same = task_of_node[nodes][:, None] == task_of_node[nodes][None, :]
        pred = np.where(same, big, pred)
        from_start = D[model.start[v], nin[nodes]]
        to_depot = D[nout[nodes], model.depot[v]]
        in_n = np.minimum(pred.min(axis=0), from_start)  # (N,) incoming per node
        out_n = np.minimum(pred.min(axis=1), to_depot)  # (N,) outgoing per node
        in_n2, out_n2 = in_n.reshape(-1, 2), out_n.reshape(-1, 2)
        inn[v, tasks] = in_n2.min(axis=1)
        inn_task[v, tasks] = pred.min(axis=0).reshape(-1, 2).min(axis=1)
        out[v, tasks] = out_n2.min(axis=1)
        io[v, tasks] = ((in_n2 + out_n2) / 2).min(axis=1)
        ds[v] = from_start.min()
        dd[v] = to_depot.min()
    return {"in": inn, "in_task": inn_task, "out": out, "io": io, "ds": ds, "dd": dd}


def exclusive_tasks(model: FleetModel) -> list[list[int]]:
    """Per vehicle, the tasks no other vehicle can do (capability, or energy for the round trip)."""
    ok = model.usable()
    only = ok.sum(axis=0) == 1
    return [[int(t) for t in np.flatnonzero(ok[v] & only)] for v in range(model.n_vehicles)]


def path_bound(
    model: FleetModel, v: int, tasks: list[int], time_limit_s: float = 0.5, stop: threading.Event | None = None
) -> tuple[float, str]:
    """A lower bound (metres) on the shortest walk start -> all of `tasks` -> depot for vehicle v.

    An exact TSP path by CP-SAT (`add_circuit`; a survey is two optional nodes, one per
    direction, exactly one visited); when time runs out, CP-SAT's proven bound. Coefficients are
    rounded down, so the result never exceeds the true optimum.
    """
    if not tasks:
        return 0.0, "empty"
    try:
        from ortools.sat.python import cp_model
    except Exception as e:  # noqa: BLE001
        return 0.0, f"no CP-SAT: {e}"
    D = model.dist
    s, d = int(model.start[v]), int(model.depot[v])
    nodes: list[int] = []  # model node ids; graph node k+1 is nodes[k], graph node 0 the terminal
    for t in tasks:
        nodes.extend((2 * t, 2 * t + 1) if model.is_survey[t] else (2 * t,))
    if len(nodes) > PATH_BOUND_MAX_NODES:
        return 0.0, "too large"
    if len(tasks) == 1:
        n0 = nodes
        return min(float(D[s, model.node_in[n]] + D[model.node_out[n], d]) for n in n0), "OPTIMAL"
    cm = cp_model.CpModel()
    arcs = []
    cost = []
    lits: dict[tuple[int, int], Any] = {}
    for i in range(len(nodes) + 1):
        for j in range(len(nodes) + 1):
            if i == j:
                continue
            if i and j and nodes[i - 1] >> 1 == nodes[j - 1] >> 1:
                continue
            a = s if i == 0 else int(model.node_out[nodes[i - 1]])
            b = d if j == 0 else int(model.node_in[nodes[j - 1]])
            lit = cm.new_bool_var(f"a{i}_{j}")
            lits[i, j] = lit
            arcs.append((i, j, lit))
            cost.append(int(math.floor(float(D[a, b]) * TIME_SCALE)))
    skip: dict[int, Any] = {}
    for k, n in enumerate(nodes, start=1):
        if model.is_survey[n >> 1]:
            skip[k] = cm.new_bool_var(f"s{k}")
            arcs.append((k, k, skip[k]))
    for k, n in enumerate(nodes, start=1):
        if model.is_survey[n >> 1] and n & 1 == 0:
            cm.add(skip[k] + skip[k + 1] == 1)
    cm.add_circuit(arcs)
    cm.minimize(sum(c * lit for c, (_, _, lit) in zip(cost, arcs, strict=False)))
    status, bnd, _ = _run(cm, time_limit_s, stop)
    if status == "INFEASIBLE":
        return math.inf, status
    return max(0.0, bnd / TIME_SCALE), status


def _run(
    cm: Any, time_limit_s: float, stop: threading.Event | None, linearization: int = 1
) -> tuple[str, float, float]:
    """(status, best proven objective bound, best objective found or inf) of a CP-SAT solve."""
    from ortools.sat.python import cp_model

    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = max(0.02, float(time_limit_s))
    solver.parameters.num_workers = BOUND_WORKERS
    solver.parameters.random_seed = 0
    solver.parameters.linearization_level = linearization
    watcher = None
    done = threading.Event()
    if stop is not None:

        def watch() -> None:
            while not done.wait(0.01):
                if stop.is_set():
                    solver.stop_search()
                    return

        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
    try:
        status = solver.solve(cm)
    finally:
        done.set()
    name = solver.status_name(status)
    if status == cp_model.INFEASIBLE:
        return name, math.inf, math.inf
    found = solver.objective_value if status in (cp_model.OPTIMAL, cp_model.FEASIBLE) else math.inf
    bnd = solver.best_objective_bound
    return name, (bnd if math.isfinite(bnd) else 0.0), found



def task_gaps(model: FleetModel) -> tuple[np.ndarray, np.ndarray]:
    """(T, T) least distance between two tasks' ends, and (V, T) from a vehicle's start/depot to a task's."""
    D = model.dist
    a = np.array([ls[0] for ls in model.task_locs], dtype=np.int64)
    b = np.array([ls[-1] for ls in model.task_locs], dtype=np.int64)
    td = np.minimum.reduce([D[a][:, a], D[a][:, b], D[b][:, a], D[b][:, b]])
    homes = np.minimum.reduce([D[model.start][:, a], D[model.start][:, b], D[model.depot][:, a], D[model.depot][:, b]])
    return td, homes


def routes_travel_bounds(td: np.ndarray, root: np.ndarray, max_routes: int, time_s: float = 0.2,
                         iterations: int = 200) -> np.ndarray:
    """out[k-1]: a lower bound (metres) on the total travel of exactly k routes from home visiting all the tasks.

    Contract every start and depot into one root: each route leaves it and comes back once, so k
    routes have 2k root edges, each ending at a task (a task ends at most two of them), and what
    is left of the routes without their root edges is a forest of k paths spanning all tasks.
    Relax "every task has degree 2" with Lagrange multipliers lam (any sign): edge costs become
    c(i, j) + lam_i + lam_j, root edges c(r, i) + lam_i, and for every lam
        travel >= (lightest forest of T - k edges) + 2 * (the k smallest root costs) - 2 * sum(lam)
    (a real set of routes is one such structure, whose modified cost is its travel + 2 sum lam).
    lam = 0 is the plain spanning-forest bound; subgradient steps on the degrees (Held-Karp)
    raise it by ~20 % on the benchmark missions. Every iterate is a valid bound for every k, so
    the best per k is kept. `td` are least task-to-task distances, `root` least home-to-task ones.
    """
    T = td.shape[0]
    K = max(1, min(max_routes, T))
    if T == 0:
        return np.zeros(K)
    if T == 1:
        return np.full(K, 2.0 * float(root[0]))
    C0 = np.asarray(td, dtype=float).copy()
    np.fill_diagonal(C0, np.inf)
    root = np.asarray(root, dtype=float)
    lam = np.zeros(T)
    best = np.full(K, -np.inf)
    ks = np.arange(1, K + 1)
    theta, stale, target_best = 1.0, 0, -np.inf
    t_end = time.perf_counter() + time_s
    for _ in range(max(1, iterations)):
        w, a, b = _mst(C0 + lam[:, None] + lam[None, :])
        order = np.argsort(w)  # the forest of k paths keeps the T - k lightest tree edges
        cw = np.concatenate(([0.0], np.cumsum(w[order])))
        rc = root + lam
        ro = np.argsort(rc)
        cr = np.cumsum(rc[ro])
        val = cw[T - ks] + 2.0 * cr[ks - 1] - 2.0 * float(lam.sum())
        best = np.maximum(best, val)
        # the step serves k = K (plans use the whole fleet); the other k are bounds all the same
        k = K
        g = np.full(T, -2.0)
        kept = order[: T - k]
        np.add.at(g, a[kept], 1.0)
        np.add.at(g, b[kept], 1.0)
        g[ro[:k]] += 2.0
        if val[k - 1] > target_best + 1e-9:
            target_best, stale = float(val[k - 1]), 0
        else:
            stale += 1
            if stale >= 8:
                theta, stale = 0.5 * theta, 0
        norm = float(g @ g)
        if norm == 0.0 or theta < 1e-3 or time.perf_counter() > t_end:
            break
        lam = lam + theta * 0.05 * max(target_best, 1.0) / norm * g
    return best


def _mst(C: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Prim on a dense symmetric matrix (n >= 2): the minimum spanning tree's (lengths, ends a, ends b)."""
    n = C.shape[0]
    inside = np.zeros(n, dtype=bool)
    inside[0] = True
    best = C[0].copy()
    best[0] = np.inf
    parent = np.zeros(n, dtype=np.int64)
    w = np.empty(n - 1)
    a = np.empty(n - 1, dtype=np.int64)
    b = np.empty(n - 1, dtype=np.int64)
    for i in range(n - 1):
        j = int(np.argmin(best))
        w[i], a[i], b[i] = best[j], parent[j], j
        inside[j] = True
        best[j] = np.inf
        row = np.where(inside, np.inf, C[j])
        closer = row < best
        best[closer] = row[closer]
        parent[closer] = j
    return w, a, b


def end_legs(model: FleetModel) -> tuple[np.ndarray, np.ndarray]:
    """(V, T) metres from each vehicle's start to each task and (V, T) from each task to its depot, at least.

    Not the direct distances: a survey on the way carries the vehicle from its entry to its exit
    as part of the task, not as travel. So shortest paths in the graph of tasks as single nodes
    (an edge: the least distance between two tasks' ends), one Dijkstra per vehicle and end,
    all vehicles at once.
    """
    td, _ = task_gaps(model)
    D = model.dist
    a = np.array([ls[0] for ls in model.task_locs], dtype=np.int64)
    b = np.array([ls[-1] for ls in model.task_locs], dtype=np.int64)
    return tuple(_dijkstra(td, np.minimum(D[ends][:, a], D[ends][:, b])) for ends in (model.start, model.depot))


def radial_travel(model: FleetModel) -> np.ndarray:
    """(V, T) metres vehicle v travels at least on any route through task t, from start to depot."""
    from_start, to_depot = end_legs(model)
    return from_start + to_depot


def task_paths(model: FleetModel) -> np.ndarray:
    """(T, T) metres at least between two tasks on any route: Floyd-Warshall in `end_legs`' graph."""
    G, _ = task_gaps(model)
    G = np.array(G, dtype=float)
    np.fill_diagonal(G, 0.0)
    for k in range(G.shape[0]):
        np.minimum(G, G[:, k, None] + G[None, k, :], out=G)
    return G


def pair_travel(from_start: np.ndarray, to_depot: np.ndarray, G: np.ndarray) -> np.ndarray:
    """(T, T) metres a vehicle travels at least on a route through both tasks i and j.

    The route goes start -> one of them -> the other -> depot, each leg no shorter than its
    shortest path in the graph of tasks (`end_legs`, `task_paths`; surveys on the way carry
    the vehicle, the tasks' own ends are points): the better order of the two. `from_start`,
    `to_depot` are the vehicle's rows of `end_legs`.
    """
    one = from_start[:, None] + G + to_depot[None, :]  # i first, then j
    return np.minimum(one, one.T)


def _dijkstra(C: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Shortest paths on a dense graph C (n, n), from S sources whose direct distances are first (S, n)."""
    S, n = first.shape
    dist = first.copy()
    done = np.zeros((S, n), dtype=bool)
    rows = np.arange(S)
    for _ in range(n):
        j = np.where(done, np.inf, dist).argmin(axis=1)
        done[rows, j] = True
        np.minimum(dist, dist[rows, j][:, None] + C[j], out=dist)
    return dist


def fleet_groups(model: FleetModel, ok: np.ndarray) -> list[tuple[list[int], list[int]]]:
    """(vehicles, tasks) groups for the fleet travel bound: all tasks, and per payload.

    The tasks needing payload p can only be done by the vehicles that may do them, so those
    vehicles' routes together visit them all; skipping the others' samples never shortens them,
    skipping a survey s by at most d_s (`carry_credit`: the relaxation takes that off).
    """
    T = model.n_tasks
    groups = [(list(range(model.n_vehicles)), list(range(T)))]
    for p in sorted(set(model.task_payload)):
        tasks = [t for t in range(T) if model.task_payload[t] == p]
        vehicles = sorted({int(v) for t in tasks for v in np.flatnonzero(ok[:, t])})
        if tasks and vehicles and len(vehicles) < model.n_vehicles:
            groups.append((vehicles, tasks))
    return groups


def assignment_bound(
    model: FleetModel,
    time_limit_s: float = 1.0,
    stop: threading.Event | None = None,
    exclusive_walks: list[tuple[list[int], float]] | None = None,
    fleet_travel: list[tuple[list[int], list[int], np.ndarray]] | None = None,
    detail: dict[str, Any] | None = None,
    on_bound: Callable[[float], None] | None = None,
    dune: bool = False,
    floor_s: float = 0.0,
    lift: Callable[[float], float] | None = None,
) -> tuple[float, str]:
    """(bound, solver status) of the assignment relaxation; (0, reason) when it cannot run.

    Each vehicle has a travel-time variable tr[v] (1/100 s), at least each of its edge forms,
    its exclusive walk (`exclusive_walks[v]`: its exclusive tasks and the walk's metres), and its least travel out to and back from each task it does
    (`radial_travel`); then M >= tr[v] + its tasks' and communicates' time. `fleet_travel`,
    when given, is (vehicles, tasks, bounds): bounds[k-1] lower-bounds the total travel (metres)
    of exactly k routes visiting those tasks (`routes_travel_bounds`), k the number of the
    vehicles doing one of them. So sum_v speed_v * tr[v] >= bounds[k-1]: the load and the trips
    out to it must be shared, which no single vehicle's bound sees. `detail` receives each
    solver's (status, bound). `floor_s`: a bound already proven for every plan (the trivial and
    exclusive-walk ones), where the probes on M start: what comes back is that, or a probe's
    proof above it, and both bound every plan.

    `dune`: bound the decoded plan, with DUNE's PopUps (`core.dune_timing`): every move into a
    task longer than POPUP_AFTER_M ends with one (POPUP_S). A task whose every possible
    predecessor task is farther than that is entered by such a move unless it comes first from
    a near start: pop[v] >= sum of those x[v,t] - (1 if v's start is near some task), and
    pop[v] >= y[v] if every task is far from v's start (the first move is long). Not valid for
    the engines' own makespans while their model leaves PopUps out: the search stops on the bound.
    """
    try:
        from ortools.sat.python import cp_model
    except Exception as e:  # noqa: BLE001
        return 0.0, f"no CP-SAT: {e}"
    V, T = model.n_vehicles, model.n_tasks
    if T == 0:
        return 0.0, "no tasks"
    ok = model.usable()
    if not ok.any(axis=0).all():
        return math.inf, "INFEASIBLE"
    em = edge_minima(model)
    secs, _ = model.round_trips()
    from_start, to_depot = end_legs(model)
    radial = from_start + to_depot  # (V, T) metres: start -> t -> depot at least
    G = task_paths(model) if T <= PAIRS_MAX_TASKS else None
    pairs: list[tuple[np.ndarray, ...]] = []  # per vehicle: (seconds over radial, i, j, seconds)
    carry = carry_credit(model)
    cm = cp_model.CpModel()
    fl = math.floor

    def tcoef(x: float) -> int:
        return int(fl(x * TIME_SCALE))

    # every per-task term is at most that task's round trip: one vehicle doing everything fits
    rt = np.where(ok, secs, 0.0)
    horizon = int(math.ceil((float(rt.max(axis=0).sum()) + float(rt.max())) * TIME_SCALE)) + 10
    if exclusive_walks is not None:
        horizon += int(math.ceil(max(w / float(model.speed[v]) for v, (_, w) in enumerate(exclusive_walks)) * TIME_SCALE))
    M = cm.new_int_var(0, horizon, "M")
    x: dict[tuple[int, int], Any] = {}
    for v in range(V):
        for t in np.flatnonzero(ok[v]):
            x[v, int(t)] = cm.new_bool_var(f"x{v}_{t}")
    for t in range(T):
        cm.add_exactly_one([x[v, t] for v in range(V) if (v, t) in x])
    tr: dict[int, Any] = {}
    for v in range(V):
        if stop is not None and stop.is_set():  # building this model is GIL-bound Python: leave at once
            return 0.0, "stopped"
        ts = [int(t) for t in np.flatnonzero(ok[v])]
        if not ts:
            continue
        y = cm.new_bool_var(f"y{v}")
        tr[v] = cm.new_int_var(0, horizon, f"tr{v}")
        sp = float(model.speed[v])
        wpm = float(model.wh_per_m[v])
        for t in ts:
            cm.add_implication(x[v, t], y)
            cm.add(tcoef(radial[v, t] / sp) * x[v, t] <= tr[v])
        cm.add(y <= sum(x[v, t] for t in ts))  # used means doing a task
        svc = {t: float(model.task_s[v, t]) + model.comm_s for t in ts}
        popups: Any = 0
        if dune:
            far = [t for t in ts if em["in_task"][v, t] > POPUP_AFTER_M]
            start_far = bool(em["ds"][v] > POPUP_AFTER_M)
            pop = cm.new_int_var(0, len(ts), f"pop{v}")
            cm.add(pop >= sum(x[v, t] for t in far) - (0 if start_far else 1) * y)
            if start_far:
                cm.add(pop >= y)
            popups = tcoef(POPUP_S) * pop
        cm.add(tr[v] + sum(tcoef(svc[t]) * x[v, t] for t in ts) + popups <= M)
        if G is not None:
            idx = np.array(ts)
            sub = pair_travel(from_start[v], to_depot[v], G)[np.ix_(idx, idx)]
            i, j = np.triu_indices(len(ts), 1)
            over = sub[i, j] - np.maximum(radial[v, idx[i]], radial[v, idx[j]])
            keep = over > PAIR_GAIN * sub[i, j]
            pairs.append((over[keep] / sp, np.full(int(keep.sum()), v), idx[i[keep]], idx[j[keep]], sub[i, j][keep] / sp))
        forms = [
            ({t: em["in"][v, t] for t in ts}, em["dd"][v]),
            ({t: em["out"][v, t] for t in ts}, em["ds"][v]),
            ({t: em["io"][v, t] for t in ts}, (em["ds"][v] + em["dd"][v]) / 2),
        ]
        if exclusive_walks is not None and exclusive_walks[v][1] > 0:
            # the walk through v's exclusive tasks, less what each other survey it does may save
            mine, walk = set(exclusive_walks[v][0]), exclusive_walks[v][1]
            forms.append(({t: (0.0 if t in mine else -float(carry[t])) for t in ts}, walk))
        cap = int(math.ceil(float(model.battery_wh[v]) * ENERGY_SCALE))
        for per_task, fixed in forms:
            cm.add(sum(tcoef(per_task[t] / sp) * x[v, t] for t in ts) + tcoef(fixed / sp) * y <= tr[v])
            cm.add(
                sum(int(fl((per_task[t] * wpm + float(model.task_wh[v, t])) * ENERGY_SCALE)) * x[v, t] for t in ts)
                + int(fl(fixed * wpm * ENERGY_SCALE)) * y
                <= cap
            )
    for vehicles, members, bounds in fleet_travel or []:
        group = [v for v in vehicles if v in tr]
        if not group:
            continue
        # u[v]: v does at least one of the group's tasks, so sum u is exactly the number of
        # routes through the group (each skipping the other tasks is no longer, by the triangle
        # inequality) and bounds[k-1] holds for k = sum u
        u = {}
        for v in group:
            mine = [x[v, t] for t in members if (v, t) in x]
            if not mine:
                continue
            u[v] = cm.new_bool_var(f"u{id(bounds)}_{v}")
            for lit in mine:
                cm.add_implication(lit, u[v])
            cm.add(u[v] <= sum(mine))
        if not u:
            continue
        need = np.asarray(bounds, dtype=float)[: len(u)]
        # speed_v * tr_v / 100 is metres; tr_v is the true travel time rounded down, by < 1/100 s
        coef = {v: int(math.ceil(float(model.speed[v]) * 100.0)) for v in u}
        slack = sum(coef.values())
        count = sum(u.values())
        # need[k-1] as a function of the count k, by the lines of its lower convex hull: each
        # line is below every point, so each is valid, and linear in u (no one-hot choice of k)
        # less what the group's vehicles may save by the surveys outside it that they do
        inside = set(members)
        terms = [(int(math.ceil(float(carry[t]) * 1e4)), x[v, t]) for v in u for t in range(T)
                 if (v, t) in x and t not in inside and carry[t] > 0]
        credit: Any = 0
        if terms:  # one variable, read by every hull line
            credit = cm.new_int_var(0, sum(c for c, _ in terms), f"carry{id(bounds)}")
            cm.add(credit == sum(c * lit for c, lit in terms))
        for alpha, beta in _hull_lines(need):
            cm.add(sum(coef[v] * tr[v] for v in u) + slack + credit
                   >= int(fl(alpha * 1e4)) + int(fl(beta * 1e4)) * count)
    if pairs:
        # a vehicle doing both tasks of a pair travels at least their pair route: the
        # out-and-back terms see only the farther task, however far apart the two are
        over, pv, pi, pj, secs = (np.concatenate(c) for c in zip(*pairs, strict=True))
        top = np.argsort(-over, kind="stable")[: PAIR_BUDGET * T]
        for k in top:
            c = tcoef(float(secs[k]))
            v, i, j = int(pv[k]), int(pi[k]), int(pj[k])
            cm.add(tr[v] >= c * x[v, i] + c * x[v, j] - c)
        if detail is not None:
            detail["pairs"] = int(top.size)
    cm.minimize(M)
    floor = max(0, int(math.floor(floor_s * TIME_SCALE)))
    return _solve_relaxation(cm, time_limit_s, stop, {} if detail is None else detail, on_bound, floor, lift)


def _hull_lines(values: np.ndarray) -> list[tuple[float, float]]:
    """(alpha, beta) with alpha + beta * k <= values[k-1] for every k = 1..len: the lower hull's edges."""
    pts = [(float(k + 1), float(y)) for k, y in enumerate(values) if math.isfinite(y)]
    if not pts:
        return []
    hull: list[tuple[float, float]] = []
    for p in pts:
        while len(hull) >= 2:
            (x1, y1), (x2, y2) = hull[-2], hull[-1]
            if (y2 - y1) * (p[0] - x1) >= (p[1] - y1) * (x2 - x1):  # hull[-1] is not below the chord
                hull.pop()
            else:
                break
        hull.append(p)
    if len(hull) == 1:
        return [(hull[0][1], 0.0)]
    lines = []
    for (x1, y1), (x2, y2) in zip(hull, hull[1:], strict=False):
        beta = (y2 - y1) / (x2 - x1)
        lines.append((y1 - beta * x1, beta))
    return lines


def _solve_relaxation(
    cm: Any,
    time_limit_s: float,
    stop: threading.Event | None,
    detail: dict[str, Any],
    on_bound: Callable[[float], None] | None = None,
    floor: int = 0,
    lift: Callable[[float], float] | None = None,
) -> tuple[float, str]:
    """CP-SAT's optimisation first (it proves infeasibility and closes small missions), then probes.

    `lift`, between the two: given the bound proven so far (s), another proven bound at least as
    high (the covering bound, which starts from it: the higher it starts, the fewer of its slow
    tests far below the answer), where the probes then start.

    From 50 tasks CP-SAT's objective bound stalls (t50v5: ~4800 s after 5 s) while the decision
    question "is there a point with M <= m?" is answered INFEASIBLE in 0.4-3 s up to m = 5300 s
    (t100v8: 6300 s in 2 s, against 6075 s). So the time left goes to probes on m between
    the proven bound and the best point found: steps up from the proven bound, doubled after
    each INFEASIBLE (a proof of M > m), halved when a probe finds no answer in its time (proofs
    just above the bound are the quick ones). Every INFEASIBLE is a proof on the same MIP.
    """
    t0 = time.perf_counter()
    name, bnd, found = _run(cm, OPTIMISE_SHARE * time_limit_s, stop, linearization=2)
    detail["cpsat"] = (name, round(bnd / TIME_SCALE, 1))
    if name == "INFEASIBLE":
        return math.inf, name
    lo = max(int(math.floor(bnd)), floor)  # M >= lo holds for every plan: proven by CP-SAT or given
    if lift is not None and not (stop is not None and stop.is_set()):
        lo = max(lo, int(math.floor(lift(lo / TIME_SCALE) * TIME_SCALE)))
        if on_bound is not None:
            on_bound(lo / TIME_SCALE)
    if name == "OPTIMAL" or (stop is not None and stop.is_set()):
        return max(0.0, max(bnd, lo) / TIME_SCALE), name
    proto = cm.Proto()
    m_index = proto.objective.vars[0]  # the objective is M alone
    top = list(proto.variables[m_index].domain)[-1]  # the repeated field: index it only as a list
    hi = int(min(found, top)) if math.isfinite(found) else int(top)
    probes = 0
    step = max(1, int(PROBE_STEP * lo))
    while hi - lo > max(1, int(PROBE_GAP * lo)) and step >= max(1, int(PROBE_GAP * lo)):
        left = time_limit_s - (time.perf_counter() - t0)
        if left < 0.05 or (stop is not None and stop.is_set()):
            break
        m = min(lo + step, hi - 1)
        status = _probe(proto, m_index, m, min(left, max(PROBE_MIN_S, PROBE_SHARE * left)), stop)
        probes += 1
        if status == "INFEASIBLE":  # proven: M > m
            lo = m + 1
            step *= 2
            if on_bound is not None:
                on_bound(lo / TIME_SCALE)
        elif status in ("FEASIBLE", "OPTIMAL"):  # a point with M <= m: nothing above it to prove
            hi = m
            step = max(1, (hi - lo) // 2)
        else:  # no answer in the probe's time: a smaller step is easier to prove
            step //= 2
    detail["probes"] = (probes, round(lo / TIME_SCALE, 1))
    return max(0.0, max(bnd, lo) / TIME_SCALE), name


def _probe(proto: Any, m_index: int, m_max: int, time_limit_s: float, stop: threading.Event | None) -> str:
    """CP-SAT's status for the relaxation with M <= m_max and no objective (a decision problem)."""
    from ortools.sat.python import cp_model

    cm = cp_model.CpModel()
    cm.Proto().copy_from(proto)
    cm.Proto().clear_objective()
    cm.add(cm.get_int_var_from_proto_index(m_index) <= m_max)
    name, _, _ = _run(cm, time_limit_s, stop, linearization=PROBE_LINEARIZATION)
    return name


def compute_bound(
    model: FleetModel,
    time_limit_s: float = 1.0,
    stop: threading.Event | None = None,
    on_bound: Callable[[float], None] | None = None,
    dune: bool = False,
) -> tuple[float, dict[str, Any]]:
    """max(trivial, assignment relaxation with exclusive-task walks), and how it was obtained.

    `dune`: a bound on decoded plans, with DUNE's forced PopUps (see `assignment_bound`).

    Half the time goes to the exclusive walks (shared by the vehicles that have some), the rest
    to the assignment MIP. Any failure of the solver leaves the trivial bound.
    """
    t0 = time.perf_counter()
    info: dict[str, Any] = {}
    lb = trivial_bound(model)
    info["trivial"] = lb
    if not math.isfinite(lb) or model.n_tasks == 0:
        info["status"] = "INFEASIBLE" if not math.isfinite(lb) else "no tasks"
        return lb, info
    try:
        excl = exclusive_tasks(model)
        who = [v for v in range(model.n_vehicles) if excl[v]]
        paths = [0.0] * model.n_vehicles
        for k, v in enumerate(who):
            left = 0.5 * time_limit_s - (time.perf_counter() - t0)
            if left <= 0.01 or (stop is not None and stop.is_set()):
                break
            paths[v], _ = path_bound(model, v, excl[v], left / (len(who) - k), stop)
            if not math.isfinite(paths[v]):
                info["status"] = "INFEASIBLE"
                return math.inf, info
            secs = paths[v] / float(model.speed[v]) + sum(
                float(model.task_s[v, t]) + model.comm_s for t in excl[v]
            )
            lb = max(lb, secs)
            if on_bound is not None:
                on_bound(lb)
        info["exclusive"] = lb
        left = max(0.05, time_limit_s - (time.perf_counter() - t0))
        if stop is not None and stop.is_set():
            info["status"] = "stopped"
            return lb, info
        travel = []
        td, homes = task_gaps(model)
        groups = fleet_groups(model, model.usable())
        for vehicles, tasks in groups:
            root = homes[vehicles][:, tasks].min(axis=0)
            lag_s = LAGRANGE_SHARE * time_limit_s / len(groups)
            travel.append((vehicles, tasks, routes_travel_bounds(td[np.ix_(tasks, tasks)], root, len(vehicles), lag_s)))
        info["fleet_travel_m"] = [round(float(b[-1]), 1) for _, _, b in travel]
        left = max(0.05, time_limit_s - (time.perf_counter() - t0))
        lift = None
        if model.n_tasks <= COVER_MAX_TASKS:
            radial = radial_travel(model)
            t_relaxed = time.perf_counter() + left  # when the relaxation (and its probes) must be done

            def lift(lo_s: float) -> float:
                share = COVER_SHARE * (t_relaxed - time.perf_counter())
                return cover_bound(model, radial, max(lb, lo_s), share, stop, on_bound, info)

        ab, status = assignment_bound(model, left, stop, list(zip(excl, paths, strict=True)), travel, info,
                                      on_bound=None if on_bound is None else lambda b: on_bound(max(lb, b)),
                                      dune=dune, floor_s=lb, lift=lift)
        info["assignment"], info["status"] = ab, status
        lb = max(lb, ab)
    except Exception as e:  # noqa: BLE001 - the bound is a bonus, never a failure
        info["error"] = f"{type(e).__name__}: {e}"
    return lb, info


class BoundJob:
    """The bound computed beside a search, cut off at a deadline if need be.

    `value` is always a proven bound: the trivial one at once, raised as the exclusive walks and
    the assignment relaxation finish. `status` says how far it got: "running", "complete" (every
    part ran its course), "timeout" (stopped by `stop()` before it finished: `value` is what was
    proven by then), "infeasible" (no assignment fits the batteries: the mission is unsolvable)
    or "error". One job per Instance may be shared (`shared_job`): the planner starts it, the
    fleet engine reads the same one rather than solving the relaxation twice.
    """

    def __init__(self, model: FleetModel, budget_s: float) -> None:
        self.model = model
        self.budget_s = max(0.05, float(budget_s))
        self.value = trivial_bound(model)
        self.status = "running"
        self.info: dict[str, Any] = {}
        self.done = threading.Event()
        self._stop = threading.Event()
        self._go = threading.Event()
        self._hold_s = 0.0
        self._thread = threading.Thread(target=self._work, name="lower-bound", daemon=True)

    def start(self, hold_s: float = 0.0) -> BoundJob:
        """Start; with `hold_s` > 0 the work waits that long at most for `release()`.

        Building the relaxation is Python that holds the GIL (~0.5 s at 500 tasks x 20
        vehicles): run beside the first construction it slows the first plan down, so the
        planner holds it until the engine's first plan.
        """
        self._hold_s = max(0.0, float(hold_s))
        if self._hold_s == 0.0:
            self._go.set()
        _LIVE.add(self)
        self._thread.start()
        return self

    def release(self) -> None:
        self._go.set()

    def _work(self) -> None:
        try:
            t = time.monotonic()
            self._go.wait(self._hold_s)
            self._go.set()  # the hold is over: `released` says so
            if self._stop.is_set():
                return
            budget = max(0.05, self.budget_s - (time.monotonic() - t))
            lb, info = compute_bound(self.model, budget, self._stop, on_bound=self._raise)
            self.info = info
            self._raise(lb)
            if info.get("status") == "INFEASIBLE" or not math.isfinite(lb):
                self.status = "infeasible"
            elif "error" in info:
                self.status = "error"
            else:
                self.status = "timeout" if self._stop.is_set() else "complete"
        except Exception as e:  # noqa: BLE001 - the bound is a bonus, never a failure
            self.info = {"error": f"{type(e).__name__}: {e}"}
            self.status = "error"
        finally:
            self.done.set()

    def _raise(self, lb: float) -> None:
        if lb > self.value:
            self.value = lb

    @property
    def infeasible(self) -> bool:
        return self.status == "infeasible"

    @property
    def released(self) -> bool:
        """Whether the work has begun (or may: released, or its hold is over)."""
        return self._go.is_set() or self._stop.is_set()

    def stop(self) -> None:
        """Stop now (CP-SAT is interrupted within ~50 ms); a job not done by then is a timeout."""
        self._stop.set()
        self._go.set()  # a job still held leaves at once
        if not self.done.is_set():
            self.status = "timeout"

    def stop_and_wait(self, timeout_s: float = 0.2) -> None:
        """Stop, and let the thread leave CP-SAT (an interpreter exiting under it would abort)."""
        self.stop()
        self.done.wait(timeout_s)

    def wait(self, timeout_s: float) -> bool:
        return self.done.wait(max(0.0, timeout_s))


_LIVE: weakref.WeakSet[BoundJob] = weakref.WeakSet()  # started jobs (a running thread keeps its job)


@atexit.register
def _stop_at_exit() -> None:
    """Stop every job and let its thread leave CP-SAT before the interpreter goes.

    The planner answers without waiting for a stopped bound (its deadline comes first); a
    process that exits right after (the CLI, a benchmark's fresh process) would otherwise
    abort inside CP-SAT ("terminate called without an active exception": seen at 1,000 tasks).
    """
    jobs = list(_LIVE)
    for job in jobs:
        job.stop()
    for job in jobs:
        job.done.wait(1.0)


_JOBS: dict[int, tuple[weakref.ref, BoundJob]] = {}
_JOBS_LOCK = threading.Lock()


def start_shared_job(inst: Any, model: FleetModel, budget_s: float, hold_s: float = 0.0) -> BoundJob:
    """Start the bound for `inst` and remember it, so an engine planning `inst` finds it.

    The engine also reads the job's `model` rather than building its own (the distance matrix
    alone takes ~0.2 s at 500 tasks). `hold_s`: see `BoundJob.start`.
    """
    job = BoundJob(model, budget_s)
    with _JOBS_LOCK:
        for k in [k for k, (ref, _) in _JOBS.items() if ref() is None]:
            del _JOBS[k]
        with contextlib.suppress(TypeError):
            _JOBS[id(inst)] = (weakref.ref(inst), job)
    return job.start(hold_s)


def shared_job(inst: Any) -> BoundJob | None:
    with _JOBS_LOCK:
        hit = _JOBS.get(id(inst))
    if hit is not None and hit[0]() is inst:
        return hit[1]
    return None


def lower_bound(model: FleetModel, time_limit_s: float = 1.0, dune: bool = False) -> float:
    """The best makespan bound we can prove in `time_limit_s` (blocking); `dune`: of decoded plans."""
    return compute_bound(model, time_limit_s, dune=dune)[0]
