"""Solutions, insertion and route polishing, and the first plan (regret-2 insertion).

A solution is one open route per vehicle: start -> nodes -> depot, every `communicate` at the
depot at the end. One sortie per vehicle is enough: batteries never recharge and data can be
delivered any time after a task, so an intermediate visit home only adds travel (distances obey
the triangle inequality); dropping it and delivering everything at the end never finishes later
and never spends more energy.

Insertion is vectorised per route with numpy: for a route with positions p = 0..k (between its
start, its k nodes and its depot) and any set of nodes, `delta[p, n]` is the extra distance of
putting n at p; the best position of a task on a route is a min over that matrix. Because a
vehicle's time and energy are both its distance times a constant plus the tasks' own, the
cheapest position in distance is also the cheapest in time and in energy.

The insertion score for min-max is "slack first": with M the longest route now,
`score = max(0, new_time - M) + alpha * (new_time - old_time)`, so a task goes where it lengthens
no route beyond the makespan, and among those where it costs least. Regret-2 picks, at each step,
the task whose best and second-best vehicles differ most (tasks with one option first).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .model import ENERGY_TOL_WH, FleetModel

INF = float("inf")
NP_POLISH_MIN = 1000  # routes at least this long are polished with numpy
ALPHA = 0.01  # weight of the route's own growth in the insertion score (tie-break below the makespan)


@dataclass
class Solution:
    model: FleetModel
    routes: list[list[int]]
    dist: list[float] = field(default_factory=list)
    svc_s: list[float] = field(default_factory=list)
    svc_wh: list[float] = field(default_factory=list)
    unassigned: set[int] = field(default_factory=set)

    @classmethod
    def empty(cls, model: FleetModel) -> Solution:
        V = model.n_vehicles
        return cls(model, [[] for _ in range(V)], [0.0] * V, [0.0] * V, [0.0] * V, set(range(model.n_tasks)))

    @classmethod
    def from_routes(cls, model: FleetModel, routes: list[list[int]]) -> Solution:
        s = cls(model, [list(r) for r in routes])
        s.dist = [model.route_dist(v, r) for v, r in enumerate(s.routes)]
        s.svc_s = [model.service_s(v, r) for v, r in enumerate(s.routes)]
        s.svc_wh = [model.service_wh(v, r) for v, r in enumerate(s.routes)]
        done = {n >> 1 for r in s.routes for n in r}
        s.unassigned = set(range(model.n_tasks)) - done
        return s

    def copy(self) -> Solution:
        return Solution(
            self.model, [list(r) for r in self.routes], list(self.dist), list(self.svc_s), list(self.svc_wh),
            set(self.unassigned),
        )

    def time(self, v: int) -> float:
        if not self.routes[v]:
            return 0.0
        return self.dist[v] / float(self.model.speed[v]) + self.svc_s[v]

    def energy(self, v: int) -> float:
        if not self.routes[v]:
            return 0.0
        return self.dist[v] * float(self.model.wh_per_m[v]) + self.svc_wh[v]

    def times(self) -> list[float]:
        return [self.time(v) for v in range(len(self.routes))]

    @property
    def makespan(self) -> float:
        return max(self.times(), default=0.0)

    @property
    def complete(self) -> bool:
        return not self.unassigned

    def refresh(self, v: int) -> None:
        m, r = self.model, self.routes[v]
        self.dist[v] = m.route_dist(v, r)
        self.svc_s[v] = m.service_s(v, r)
        self.svc_wh[v] = m.service_wh(v, r)

    def set_route(self, v: int, nodes: list[int], dist: float | None = None) -> None:
        self.routes[v] = nodes
        if dist is None:
            self.refresh(v)
        else:
            self.dist[v] = dist

    def remove_tasks(self, tasks: set[int]) -> None:
        for v, r in enumerate(self.routes):
            if any((n >> 1) in tasks for n in r):
                self.routes[v] = [n for n in r if (n >> 1) not in tasks]
                self.refresh(v)
        self.unassigned |= tasks

    def insert(self, v: int, pos: int, node: int, ddist: float) -> None:
        m, t = self.model, node >> 1
        self.routes[v].insert(pos, node)
        self.dist[v] += ddist
        self.svc_s[v] += float(m.task_s[v, t]) + m.comm_s
        self.svc_wh[v] += float(m.task_wh[v, t])
        self.unassigned.discard(t)

    def key(self, penalty: float) -> float:
        """The search's objective: makespan + alpha * total route time + penalty per missing task."""
        ts = self.times()
        return max(ts, default=0.0) + ALPHA * sum(ts) + penalty * len(self.unassigned)


# -- insertion ---------------------------------------------------------------------------------
def route_positions(model: FleetModel, v: int, route: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(prev_out, next_in, base) location arrays of the k+1 insertion positions of a route."""
    s, d = int(model.start[v]), int(model.depot[v])
    if not route:
        return np.array([s]), np.array([d]), np.zeros(1)
    r = np.asarray(route, dtype=np.int64)
    prev = np.concatenate(([s], model.node_out[r]))
    nxt = np.concatenate((model.node_in[r], [d]))
    return prev, nxt, model.cost_of(v)[prev, nxt]


def best_insertions(
    model: FleetModel,
    v: int,
    route: list[int],
    tasks: np.ndarray,
    rng: np.random.Generator | None = None,
    blink: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For each task: (extra metres, position, node) of its cheapest insertion into v's route."""
    prev, nxt, base = route_positions(model, v, route)
    nodes = np.stack((2 * tasks, 2 * tasks + 1), axis=1).reshape(-1)  # (2K,)
    dm = model.cost_of(v)
    delta = dm[prev[:, None], model.node_in[nodes][None, :]] + dm[model.node_out[nodes][None, :], nxt[:, None]]
    delta -= base[:, None]
    if blink > 0.0 and rng is not None and delta.shape[0] > 1:
        delta = delta + (rng.random(delta.shape) < blink) * 1e9
    P = delta.shape[0]
    flat = delta.T.reshape(len(tasks), 2 * P)  # per task: orientation 0 positions, then orientation 1
    j = flat.argmin(axis=1)
    best = flat[np.arange(len(tasks)), j]
    best = np.where(best >= 0.5e9, best - 1e9, best)  # everything blinked: the true delta
    pos = j % P
    node = 2 * tasks + j // P
    return best, pos, node


def insert_tasks(
    sol: Solution,
    tasks: list[int],
    *,
    mode: str = "regret",
    usable: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    blink: float = 0.0,
    alpha: float | None = None,
    stop_at: float | None = None,
) -> None:
    """Insert `tasks` into `sol` one by one (regret-2 order, or in the given order when mode="order").

    Tasks that fit nowhere (capability, energy) stay in `sol.unassigned`, and so do those not
    inserted yet when `time.perf_counter()` passes `stop_at` (a deadline cuts a long construction).
    """
    m = sol.model
    if not tasks:
        return
    alpha = ALPHA if alpha is None else alpha
    V = m.n_vehicles
    ok = m.allowed() if usable is None else usable
    todo = np.asarray(tasks, dtype=np.int64)
    K = len(todo)
    bd = np.full((K, V), INF)
    bp = np.zeros((K, V), dtype=np.int64)
    bn = np.zeros((K, V), dtype=np.int64)
    for v in range(V):
        if ok[v, todo].any():
            bd[:, v], bp[:, v], bn[:, v] = best_insertions(m, v, sol.routes[v], todo, rng, blink)
    speed, wpm, bat = m.speed, m.wh_per_m, m.battery_wh - ENERGY_TOL_WH
    ts = m.task_s[:, todo].T + m.comm_s  # (K, V)
    tw = m.task_wh[:, todo].T
    okk = ok[:, todo].T
    # Only the route that took a task changes at a step, so the (K, V) arrays of new times and
    # feasibility are kept and updated one column at a time (the same arithmetic as a full
    # recompute, so the same choices); rows of inserted tasks are dropped now and then. This
    # loop is the search's recreate step as well as the first plan: most of the engine's time.
    rows = np.arange(K)  # row -> index into todo
    dist = np.asarray(sol.dist, dtype=float)
    svc_s = np.asarray(sol.svc_s, dtype=float)
    svc_wh = np.asarray(sol.svc_wh, dtype=float)
    cur_t = np.array(sol.times(), dtype=float)
    new_t = (dist[None, :] + bd) / speed[None, :] + svc_s[None, :] + ts
    new_e = (dist[None, :] + bd) * wpm[None, :] + svc_wh[None, :] + tw
    feas = okk & (new_e <= bat[None, :]) & np.isfinite(bd)
    alive = np.ones(K, dtype=bool)
    n_alive = K
    order_i = 0
    for step in range(K):
        if stop_at is not None and step % 8 == 7 and time.perf_counter() > stop_at:
            break
        if n_alive <= len(rows) // 2 and len(rows) > 16:  # drop the inserted rows
            keep = np.flatnonzero(alive)
            rows, bd, bp, bn, ts, tw, okk = rows[keep], bd[keep], bp[keep], bn[keep], ts[keep], tw[keep], okk[keep]
            new_t, new_e, feas, alive = new_t[keep], new_e[keep], feas[keep], alive[keep]
            order_i = 0  # in order mode every row before order_i was done: none is left
        R = len(rows)
        M = cur_t.max() if V else 0.0
        score = np.where(feas, np.maximum(new_t - M, 0.0) + alpha * (new_t - cur_t[None, :]), INF)
        if mode == "regret":
            if V > 1:
                two = np.partition(score, 1, axis=1)[:, :2]
                b1, b2 = two[:, 0], two[:, 1]
            else:
                b1 = score[:, 0]
                b2 = np.full(R, INF)
            fin1 = np.isfinite(b1)
            if not fin1.any():
                break
            # one option left: most urgent; among those, the costliest first
            fin2 = np.isfinite(b2)
            reg = np.where(fin2, np.where(fin2, b2, 0.0) - np.where(fin1, b1, 0.0), 1e12 + b1)
            reg = np.where(fin1, reg, -INF)
            k = int(reg.argmax())
        else:
            # rows stay in the given order (compaction keeps it): the next alive one
            while order_i < R and not alive[order_i]:
                order_i += 1
            if order_i >= R:
                break
            k = order_i
            order_i += 1
            if not np.isfinite(score[k]).any():
                alive[k] = False
                feas[k] = False
                n_alive -= 1
                continue
        v = int(score[k].argmin())
        sol.insert(v, int(bp[k, v]), int(bn[k, v]), float(bd[k, v]))
        alive[k] = False
        feas[k] = False
        n_alive -= 1
        dist[v], svc_s[v], svc_wh[v] = sol.dist[v], sol.svc_s[v], sol.svc_wh[v]
        cur_t[v] = sol.time(v)
        rest = np.flatnonzero(alive)
        if rest.size:
            bd[rest, v], bp[rest, v], bn[rest, v] = best_insertions(m, v, sol.routes[v], todo[rows[rest]], rng, blink)
            new_t[:, v] = (dist[v] + bd[:, v]) / speed[v] + svc_s[v] + ts[:, v]
            new_e[:, v] = (dist[v] + bd[:, v]) * wpm[v] + svc_wh[v] + tw[:, v]
            feas[:, v] = okk[:, v] & (new_e[:, v] <= bat[v]) & np.isfinite(bd[:, v]) & alive


# -- route polishing (2-opt with orientation flips, or-opt) -------------------------------------
def polish_route(model: FleetModel, v: int, route: list[int], max_passes: int = 50) -> tuple[list[int], float]:
    """Shorten one route (start and depot fixed): 2-opt and or-opt until no move helps.

    Reversing a stretch of a route flies each task in it the other way round (node ^ 1): for a
    survey that flips its orientation, for a sample nothing changes. Costs between task places
    are symmetric (only arcs into a depot differ, and those are boundary edges), so only the two
    boundary edges change.
    """
    r = list(route)
    n = len(r)
    if n == 0:
        return r, 0.0
    D, nin, nout = model.D_of(v), model.node_in, model.node_out
    s, dpt = int(model.start[v]), int(model.depot[v])
    eps = 1e-9
    for _ in range(max_passes):
        improved = False
        ins = [int(nin[x]) for x in r]
        outs = [int(nout[x]) for x in r]
        # 2-opt: reverse r[i..j]
        for i in range(n):
            a = s if i == 0 else outs[i - 1]
            Da = D[a]
            ii = ins[i]
            for j in range(i, n):
                b = dpt if j == n - 1 else ins[j + 1]
                oj = outs[j]
                d = Da[oj] + D[ii][b] - Da[ii] - D[oj][b]
                if d < -eps:
                    r[i : j + 1] = [x ^ 1 for x in reversed(r[i : j + 1])]
                    improved = True
                    break
            if improved:
                break
        if improved:
            continue
        # or-opt: move r[i..i+L-1] elsewhere, either way round
        for L in (1, 2, 3):
            if n <= L:
                break
            for i in range(n - L + 1):
                a = s if i == 0 else outs[i - 1]
                b = dpt if i + L == n else ins[i + L]
                fi, lo = ins[i], outs[i + L - 1]
                gain = D[a][fi] + D[lo][b] - D[a][b]
                if gain <= eps:
                    continue
                for p in range(n + 1):  # insert between p-1 and p of the original route
                    if i <= p <= i + L:
                        continue
                    c = s if p == 0 else outs[p - 1]
                    e = dpt if p == n else ins[p]
                    base = D[c][e]
                    fwd = D[c][fi] + D[lo][e] - base
                    rev = D[c][lo] + D[fi][e] - base
                    if fwd < gain - eps or rev < gain - eps:
                        seg = r[i : i + L]
                        if rev < fwd:
                            seg = [x ^ 1 for x in reversed(seg)]
                        rest = r[:i] + r[i + L :]
                        q = p if p < i else p - L
                        r = rest[:q] + seg + rest[q:]
                        improved = True
                        break
                if improved:
                    break
            if improved:
                break
        if not improved:
            break
    return r, model.route_dist(v, r)


def polish_route_np(model: FleetModel, v: int, route: list[int], max_moves: int = 200) -> tuple[list[int], float]:
    """`polish_route` vectorised: all 2-opt and or-opt moves scored at once, best one applied."""
    r = np.asarray(route, dtype=np.int64)
    n = len(r)
    if n == 0:
        return [], 0.0
    D = model.cost_of(v)
    s, dpt = int(model.start[v]), int(model.depot[v])
    eps = 1e-9
    for _ in range(max_moves):
        ins, outs = model.node_in[r], model.node_out[r]
        a = np.concatenate(([s], outs[:-1]))  # before node i
        b = np.concatenate((ins[1:], [dpt]))  # after node j
        # 2-opt: reverse r[i..j]
        d2 = D[a[:, None], outs[None, :]] + D[ins[:, None], b[None, :]]
        d2 -= (D[a, ins])[:, None] + (D[outs, b])[None, :]
        d2[np.tril_indices(n, -1)] = np.inf
        k2 = int(d2.argmin())
        best, move = d2.flat[k2], ("2opt", k2 // n, k2 % n, 0)
        # or-opt: move r[i..i+L-1] between c_p and e_p (p = 0..n in the original route)
        c = np.concatenate(([s], outs))
        e = np.concatenate((ins, [dpt]))
        base = D[c, e]
        for L in (1, 2, 3):
            if n <= L:
                break
            i = np.arange(n - L + 1)
            fi, lo = ins[i], outs[i + L - 1]
            gain = D[a[i], fi] + D[lo, b[i + L - 1]] - D[a[i], b[i + L - 1]]
            fwd = D[c[None, :], fi[:, None]] + D[lo[:, None], e[None, :]] - base[None, :]
            rev = D[c[None, :], lo[:, None]] + D[fi[:, None], e[None, :]] - base[None, :]
            dd = np.minimum(fwd, rev) - gain[:, None]
            p = np.arange(n + 1)[None, :]
            dd[(p >= i[:, None]) & (p <= i[:, None] + L)] = np.inf
            k = int(dd.argmin())
            if dd.flat[k] < best:
                ii, pp = divmod(k, n + 1)
                best, move = dd.flat[k], ("or", ii, pp, L if fwd[ii, pp] <= rev[ii, pp] else -L)
        if best >= -eps:
            break
        kind, i0, j0, L = move
        lst = r.tolist()
        if kind == "2opt":
            lst[i0 : j0 + 1] = [x ^ 1 for x in reversed(lst[i0 : j0 + 1])]
        else:
            ln = abs(L)
            seg = lst[i0 : i0 + ln]
            if L < 0:
                seg = [x ^ 1 for x in reversed(seg)]
            rest = lst[:i0] + lst[i0 + ln :]
            q = j0 if j0 < i0 else j0 - ln
            lst = rest[:q] + seg + rest[q:]
        r = np.asarray(lst, dtype=np.int64)
    out = r.tolist()
    return out, model.route_dist(v, out)


def polish(sol: Solution, vehicles: list[int] | None = None) -> None:
    for v in range(len(sol.routes)) if vehicles is None else vehicles:
        if len(sol.routes[v]) > 1 or (sol.routes[v] and sol.model.is_survey[sol.routes[v][0] >> 1]):
            fn = polish_route_np if len(sol.routes[v]) >= NP_POLISH_MIN else polish_route
            r, d = fn(sol.model, v, sol.routes[v])
            if d < sol.dist[v] - 1e-9:
                sol.set_route(v, r, d)


# -- the first plan ----------------------------------------------------------------------------
def construct(model: FleetModel, *, seed: int = 0, time_budget_s: float = 0.15,
              stop_at: float | None = None, on_best: Callable[[Solution], None] | None = None) -> Solution:
    """A first solution: regret-2 insertion, polished; a few variants if the budget allows.

    Returns the best by (missing tasks, makespan, total time). Deterministic for a seed; the
    budget only limits how many variants are tried after the first. `stop_at` (perf_counter)
    is a hard deadline: a first variant not finished by then comes back incomplete. `on_best`
    hears each new best at once (the first plan is not held back by the variants).
    """
    t0 = time.perf_counter()
    usable = model.allowed()
    tasks = [t for t in range(model.n_tasks)]
    rng = np.random.default_rng(seed)
    penalty = _penalty(model)
    best: Solution | None = None
    variants: list[tuple[str, float, list[int]]] = [("regret", ALPHA, tasks)]
    # far-first order (by round trip), and regret variants that weigh route growth more or less
    secs, _ = model.round_trips()
    rt = np.where(np.isfinite(secs), secs, 0).max(axis=0) if model.n_vehicles else np.zeros(model.n_tasks)
    variants.append(("order", ALPHA, [int(t) for t in np.argsort(-rt, kind="stable")]))
    variants.append(("regret", 0.3, tasks))
    variants.append(("regret", 1.0, tasks))
    for k, (mode, alpha, order) in enumerate(variants):
        if k > 0 and time.perf_counter() - t0 > time_budget_s:
            break
        sol = Solution.empty(model)
        insert_tasks(sol, list(order), mode=mode, usable=usable, rng=rng, alpha=alpha, stop_at=stop_at)
        if stop_at is not None and time.perf_counter() > stop_at:
            if best is None or sol.key(penalty) < best.key(penalty):
                best = sol
            break
        polish(sol)
        if sol.unassigned:  # retry the missing ones now that routes are shorter
            insert_tasks(sol, sorted(sol.unassigned), mode="regret", usable=usable, rng=rng, stop_at=stop_at)
        if best is None or sol.key(penalty) < best.key(penalty):
            best = sol
            if on_best is not None:
                on_best(sol)
    assert best is not None
    return best


def _penalty(model: FleetModel) -> float:
    secs, _ = model.round_trips()
    fin = secs[np.isfinite(secs)]
    return 10.0 * (float(fin.sum()) + 1.0) * (1.0 + ALPHA * model.n_vehicles)
