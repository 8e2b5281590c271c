"""A covering bound on the makespan: every task in some vehicle's route, each route within M.

For a makespan m, call a set S of tasks possible for vehicle v when

    max over t in S of radial[v, t] / speed_v  +  sum over t in S of (task_s[v, t] + communicate_s)  <=  m

(`radial`: v's least travel out to and back from t, so every real route of v within m flies a
possible set). A plan with makespan <= m gives every vehicle a possible set, together covering
every task. So if, for some prices mu_t >= 0,

    sum_t mu_t  >  sum_v max { mu(S) : S possible for v }

no plan has makespan <= m: each vehicle's set is worth at most its best, and together they
must be worth all of it. The best set per vehicle is a knapsack (tasks by radial, the farthest
one fixing the travel), solved exactly by dynamic programming over capacity with the weights
rounded down and the capacity up, so its maximum is over a superset of the possible sets and
never too small: the inequality, checked with the knapsacks themselves, is a proof whatever
found the prices. The prices come from the linear program "cover every task with at most one
possible set per vehicle, fractionally" (column generation: GLOP's duals price the knapsacks,
whose best sets enter as columns), whose duals give the inequality when no cover exists.

This is the set-covering (Dantzig-Wolfe) relaxation of the per-vehicle radial terms; where the
assignment relaxation's LP lets every far task be split between all vehicles, each paying a
fraction of the trip out, here a vehicle pays its whole trip out for any set. Measured on the
bench missions (30 s, one core, in `compute_bound`): t100v8 6831 s in 1.9 s, where the
assignment relaxation's probes prove 6327-6465 s in 30 s; t200v10 8395 s in 14 s (8271-8312 s;
its covering LP ends near 8400 s); t50v5 5523 s in 0.5 s (5574 s, and the probes starting from
it 5688 s). Wentges' smoothing of the prices halved the rounds (t200v10 at 8312 s: 41 rounds,
3.3 s, against 71 rounds, 7.8 s). It knows no edges, pairs or batteries (t50v5-tight 5665 s against 6190 s), so
`compute_bound` takes the better of the two and hands this one to the relaxation as its floor.

`cover_bound` searches m upwards from a proven bound: a proof raises it and doubles the step (up
to MAX_STEP), a fractional cover found halves the interval, no answer in a test's time (half the
time left) halves the step; the columns found stay for the next test.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .model import FleetModel

CELLS = 1500  # knapsack capacity cells per m: weights lose < m / CELLS each by rounding down
COLUMNS_PER_ROUND = 10  # per vehicle and round: the best sets for this many farthest tasks
STEP = 0.005  # the first step above the proven bound (relative), doubled on each proof up to
MAX_STEP = 0.08  # this: a test far above the answer is a slow "covered" (t200v10: 15 s lost)
GAP = 0.002  # stop when the interval or the step is this narrow (relative)
TEST_SHARE = 0.7  # of the time left, at most, per test of an m (at least TEST_MIN_S)
TEST_MIN_S = 0.5
CERTIFY_TOL = 1e-6
SMOOTHING = 0.5  # weight of the best prices so far in the prices the knapsacks are asked at


class Knapsacks:
    """Per vehicle its usable tasks by radial time, their service times, and the pricing DP."""

    def __init__(self, model: FleetModel, radial: np.ndarray) -> None:
        ok = model.usable()
        self.order: list[np.ndarray] = []
        self.reach: list[np.ndarray] = []  # out-and-back seconds, ascending
        self.work: list[np.ndarray] = []  # task + communicate seconds, same order
        for v in range(model.n_vehicles):
            ts = np.flatnonzero(ok[v])
            order = ts[np.argsort(radial[v, ts], kind="stable")]
            self.order.append(order)
            self.reach.append(radial[v, order] / float(model.speed[v]))
            self.work.append(model.task_s[v, order] + model.comm_s)

    def load(self, v: int, tasks: tuple[int, ...]) -> float:
        """Seconds the set needs at least: the farthest out-and-back plus all the work."""
        pos = np.flatnonzero(np.isin(self.order[v], tasks))
        return float(self.reach[v][pos.max()] + self.work[v][pos].sum())

    def best(self, v: int, mu: np.ndarray, m: float, n_sets: int) -> tuple[float, list[tuple[float, tuple[int, ...]]]]:
        """(max mu(S) over the (rounded) possible sets of v at m, the best sets for up to n_sets farthest tasks)."""
        order, reach, work = self.order[v], self.reach[v], self.work[v]
        n = len(order)
        if n == 0:
            return 0.0, []
        q = m / CELLS
        C = int(math.ceil(m / q)) + 1
        wi = np.floor(work / q).astype(np.int64)
        prices = mu[order]
        dp = np.zeros(C)  # dp[c]: the best price of a set of the tasks so far weighing <= c
        took = np.zeros((n, C), dtype=bool)
        vals = np.full(n, -np.inf)
        caps = np.zeros(n, dtype=np.int64)
        for k in range(n):
            # task k the farthest: the others (earlier, no farther) get what its trip out leaves
            cap = int(math.ceil((m - reach[k]) / q)) - int(wi[k])
            if cap >= 0:
                caps[k] = min(cap, C - 1)
                vals[k] = prices[k] + dp[caps[k]]
            w = int(wi[k])
            if w < C:
                cand = dp[: C - w] + prices[k]
                take = cand > dp[w:]
                took[k, w:] = take
                dp[w:] = np.where(take, cand, dp[w:])
        sets = []
        for k in np.argsort(-vals, kind="stable")[:n_sets]:
            if not np.isfinite(vals[k]):
                break
            chosen, c = [int(order[k])], int(caps[k])
            for j in range(k - 1, -1, -1):
                if took[j, c]:
                    chosen.append(int(order[j]))
                    c -= int(wi[j])
            sets.append((float(vals[k]), tuple(sorted(chosen))))
        return max(0.0, float(vals.max())), sets


class CoverLP:
    """Column generation for "a fractional cover with makespan <= m?", columns kept across m."""

    def __init__(self, model: FleetModel, radial: np.ndarray) -> None:
        self.model = model
        self.ks = Knapsacks(model, radial)
        self.pool: dict[tuple[int, tuple[int, ...]], float] = {}  # (vehicle, tasks) -> load (s)
        self.rounds = 0

    def proves_above(self, m: float, t_end: float, stop: threading.Event | None) -> bool | None:
        """True: no plan has makespan <= m (checked certificate); False: a fractional cover
        exists; None: no answer in time (or the LP failed)."""
        from ortools.linear_solver import pywraplp

        T, V = self.model.n_tasks, self.model.n_vehicles
        q = m / CELLS
        lp = pywraplp.Solver.CreateSolver("GLOP")
        if lp is None:
            return None
        inf = lp.infinity()
        cover = [lp.Constraint(1.0, inf) for _ in range(T)]
        once = [lp.Constraint(-inf, 1.0) for _ in range(V)]
        objective = lp.Objective()
        for t in range(T):  # slack per task: the LP is always feasible, its optimum > 0 iff no cover
            s = lp.NumVar(0.0, inf, "")
            cover[t].SetCoefficient(s, 1.0)
            objective.SetCoefficient(s, 1.0)
        objective.SetMinimization()

        def add(v: int, tasks: tuple[int, ...]) -> None:
            lam = lp.NumVar(0.0, inf, "")
            once[v].SetCoefficient(lam, 1.0)
            for t in tasks:
                cover[t].SetCoefficient(lam, 1.0)

        for v in range(V):
            for k, t in enumerate(self.ks.order[v]):
                self.pool.setdefault((v, (int(t),)), float(self.ks.reach[v][k] + self.ks.work[v][k]))
        for (v, tasks), load in self.pool.items():
            if load <= m + (len(tasks) + 1) * q:  # everything the rounded knapsacks admit at m
                add(v, tasks)
        centre: np.ndarray | None = None
        best_gap = -math.inf
        while True:
            left = t_end - time.perf_counter()
            if left <= 0.0 or (stop is not None and stop.is_set()):
                return None
            lp.SetTimeLimit(max(1, int(left * 1000)))
            if lp.Solve() != pywraplp.Solver.OPTIMAL:
                return None
            self.rounds += 1
            if lp.Objective().Value() <= 1e-9:  # covered by sets the rounded knapsacks admit: no proof
                return False
            mu_lp = np.array([max(0.0, c.dual_value()) for c in cover])
            pi = [c.dual_value() for c in once]
            # price at a point between the LP's duals and the best prices so far (Wentges'
            # smoothing: the LP's duals jump about, and most of their columns are wasted)
            tries = [mu_lp] if centre is None else [SMOOTHING * centre + (1.0 - SMOOTHING) * mu_lp, mu_lp]
            for mu in tries:
                worth, found = 0.0, []
                for v in range(V):
                    top, sets = self.ks.best(v, mu, m, COLUMNS_PER_ROUND)
                    worth += top
                    found.extend((v, tasks) for _, tasks in sets)
                gap = float(mu.sum()) - worth  # > 0: a proof, whatever found these prices
                if gap > CERTIFY_TOL:
                    return True
                if gap > best_gap:
                    centre, best_gap = mu, gap
                added = 0
                for v, tasks in found:
                    if float(mu_lp[list(tasks)].sum()) > -pi[v] + 1e-7 and (v, tasks) not in self.pool:
                        self.pool[v, tasks] = self.ks.load(v, tasks)
                        add(v, tasks)
                        added += 1
                if added:
                    break
            else:  # not a column the LP lacks, at its own duals: it covers
                return False


def cover_bound(
    model: FleetModel,
    radial: np.ndarray,
    lo_s: float,
    time_limit_s: float,
    stop: threading.Event | None = None,
    on_bound: Callable[[float], None] | None = None,
    detail: dict[str, Any] | None = None,
) -> float:
    """The highest m proven (no plan has makespan <= m) searching up from `lo_s`, a proven bound."""
    if model.n_tasks == 0 or not math.isfinite(lo_s):
        return lo_s
    t_end = time.perf_counter() + max(0.0, time_limit_s)
    lp = CoverLP(model, radial)
    lo, hi, step = lo_s, math.inf, STEP  # lo only ever a proven bound
    proofs = 0
    while hi - lo > GAP * lo and step >= GAP:
        left = t_end - time.perf_counter()
        if left <= 0.05 or (stop is not None and stop.is_set()):
            break
        m = min(lo + step * max(lo, 1.0), 0.5 * (lo + hi))  # steps of at least 1 s from a bound near 0
        answer = lp.proves_above(m, time.perf_counter() + max(min(left, TEST_MIN_S), TEST_SHARE * left), stop)
        if answer is None:  # no answer in its time: a smaller step is quicker to prove (its columns stay)
            step *= 0.5
        elif answer:
            lo, step, proofs = m, min(MAX_STEP, 2.0 * step), proofs + 1
            if on_bound is not None:
                on_bound(lo)
        else:
            hi = m
    if detail is not None:
        detail["cover"] = (round(lo, 1), proofs, lp.rounds, len(lp.pool))
    return lo
