"""Anytime improvement: ruin & recreate (large-neighbourhood search) with simulated annealing.

Each iteration removes a few tasks and puts them back with the slack-first insertion of
`construct` (regret-2 or a sorted order, with "blinks": each position skipped with 1 %
probability, as in SISR), then polishes the changed routes (2-opt with survey flips, or-opt).
Ruins, chosen at random:

- strings (Christiaens & Vanden Berghe's SISR): around a seed task, cut a short run of
  consecutive tasks out of each of a few nearby routes. Relocations, swaps, 2-opt* and cross
  exchanges between neighbouring routes are all special cases of cut-and-reinsert;
- critical: the objective is the makespan, so the longest route gives up a few of its tasks
  (random, or a string), plus strings near one of them, and must be re-balanced;
- random: a few tasks anywhere (diversification).

The objective is `makespan + 0.01 * sum of route times` (+ a large penalty per task that
could not be placed, so tight-battery missions first search for a complete plan): the sum
term makes routes below the makespan short too, which gives the next move towards the
makespan room to work with. Acceptance is simulated annealing on it, with a temperature
decaying geometrically over the time limit from 1 % to 0.05 % of the first makespan (relative,
so the same at any mission size). Everything random comes from one seeded generator, so a run
with a fixed iteration count (`max_iters`) is deterministic; with a time limit, only the number
of iterations depends on the machine.

Stopping: the time limit; the lower bound reached (to its rounding: 1/100 s per task); or stagnation: no better
makespan for max(STALL_MIN_S, STALL_FRAC * elapsed) seconds once at least STALL_AFTER_S have
passed. On the bench missions improvements keep coming in the first seconds and become rare
after that; a long limit (an operator asking for 60 s) should not be used up for nothing, but a
10 s run should be allowed to use its time, hence only after 10 s and at 50 % of elapsed.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable

import numpy as np

from .construct import Solution, _penalty, insert_tasks, polish
from .model import FleetModel

STALL_AFTER_S = 10.0
STALL_MIN_S = 3.0
STALL_FRAC = 0.5
T0_FRAC = 0.01
TF_FRAC = 0.0005
BLINK = 0.01

ImproveFn = Callable[[float, Solution], None]


class Search:
    def __init__(self, model: FleetModel, *, seed: int = 0) -> None:
        self.m = model
        self.rng = random.Random(seed)
        self.nprng = np.random.default_rng(seed)
        self.allowed = model.allowed()
        self.penalty = _penalty(model)
        T = model.n_tasks
        # task-to-task proximity: the nearest of their locations
        if T:
            locs = [list(ls) for ls in model.task_locs]
            a = np.array([ls[0] for ls in locs])
            b = np.array([ls[-1] for ls in locs])
            D = model.dist
            td = np.minimum.reduce([D[a][:, a], D[a][:, b], D[b][:, a], D[b][:, b]])
            self.neighbours = np.argsort(td, axis=1, kind="stable")
            secs, _ = model.round_trips()
            fin = np.where(np.isfinite(secs), secs, 0.0)
            self.far = fin.max(axis=0)  # round trip, a proxy for distance from home
            self.size = np.where(np.isfinite(secs), model.task_s, 0.0).max(axis=0)
        else:
            self.neighbours = np.zeros((0, 0), dtype=np.int64)
            self.far = self.size = np.zeros(0)
        self.cbar = max(2.0, min(10.0, T / 5.0))
        self.iterations = 0

    # -- ruins ---------------------------------------------------------------------------------
    def _where(self, sol: Solution) -> dict[int, int]:
        return {n >> 1: v for v, r in enumerate(sol.routes) for n in r}

    def ruin_strings(self, sol: Solution, seed_task: int | None = None, owner: dict[int, int] | None = None) -> set[int]:
        owner = owner if owner is not None else self._where(sol)
        if not owner:
            return set()
        rng = self.rng
        if seed_task is None:
            seed_task = rng.choice(list(owner))
        used = [len(r) for r in sol.routes if r]
        avg = sum(used) / len(used)
        lmax = max(1.0, min(10.0, avg))
        ksmax = 4.0 * self.cbar / (1.0 + lmax) - 1.0
        ks = int(rng.uniform(1.0, max(1.0, ksmax) + 1.0))
        removed: set[int] = set()
        ruined: set[int] = set()
        for t in self.neighbours[seed_task]:
            t = int(t)
            if len(ruined) >= ks:
                break
            v = owner.get(t)
            if v is None or v in ruined or t in removed:
                continue
            r = sol.routes[v]
            lmax_r = min(float(len(r)), lmax)
            ln = int(rng.uniform(1.0, lmax_r + 1.0))
            pos = next(i for i, n in enumerate(r) if (n >> 1) == t)
            first = rng.randint(max(0, pos - ln + 1), min(pos, len(r) - ln))
            removed.update(n >> 1 for n in r[first : first + ln])
            ruined.add(v)
        return removed

    def ruin_critical(self, sol: Solution) -> set[int]:
        times = sol.times()
        v = max(range(len(times)), key=times.__getitem__)
        r = sol.routes[v]
        if not r:
            return set()
        rng = self.rng
        k = rng.randint(1, max(1, min(len(r), int(math.ceil(self.cbar / 2)))))
        if rng.random() < 0.5:
            first = rng.randint(0, len(r) - k)
            removed = {n >> 1 for n in r[first : first + k]}
        else:
            removed = {n >> 1 for n in rng.sample(r, k)}
        if rng.random() < 0.7:
            owner = self._where(sol)
            for t in removed:
                owner.pop(t, None)
            removed |= self.ruin_strings(sol, rng.choice(sorted(removed)), owner)
        return removed

    def ruin_random(self, sol: Solution) -> set[int]:
        owner = self._where(sol)
        if not owner:
            return set()
        k = self.rng.randint(1, max(1, int(round(self.cbar))))
        return set(self.rng.sample(sorted(owner), min(k, len(owner))))

    # -- one iteration -------------------------------------------------------------------------
    def neighbour(self, cur: Solution) -> Solution:
        rng = self.rng
        cand = cur.copy()
        u = rng.random()
        if u < 0.45:
            removed = self.ruin_strings(cand)
        elif u < 0.85:
            removed = self.ruin_critical(cand)
        else:
            removed = self.ruin_random(cand)
        before = [list(r) for r in cand.routes]
        cand.remove_tasks(removed)
        todo = sorted(cand.unassigned)
        w = rng.random()
        mode = "order"
        if w < 0.3:
            mode = "regret"
        elif w < 0.6:
            rng.shuffle(todo)
        elif w < 0.85:
            todo.sort(key=lambda t: -self.size[t])
        elif w < 0.95:
            todo.sort(key=lambda t: -self.far[t])
        else:
            todo.sort(key=lambda t: self.far[t])
        insert_tasks(cand, todo, mode=mode, usable=self.allowed, rng=self.nprng, blink=BLINK)
        changed = [v for v in range(len(cand.routes)) if cand.routes[v] != before[v]]
        polish(cand, changed)
        return cand

    def run(
        self,
        init: Solution,
        *,
        time_limit_s: float,
        on_improve: ImproveFn | None = None,
        bound: Callable[[], float | None] | None = None,
        max_iters: int | None = None,
        stall: bool = True,
        t_start: float | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> Solution:
        """Improve `init` until the time limit (or `max_iters`, the bound, stagnation). Returns the best."""
        t0 = time.perf_counter() if t_start is None else t_start
        deadline = t0 + time_limit_s
        cur = init.copy()
        best = init.copy()
        cur_key = best_key = cur.key(self.penalty)
        last_imp = time.perf_counter()
        M0 = max(best.makespan, 1.0)
        T0, Tf = T0_FRAC * M0, TF_FRAC * M0
        if self.m.n_tasks == 0:
            return best
        # the bound is computed with coefficients rounded down to 1/100 s: allow that much per term
        bound_tol = 0.01 * (self.m.n_tasks + 2) + 1e-6 * best.makespan
        it = 0
        while True:
            now = time.perf_counter()
            if now >= deadline or (max_iters is not None and it >= max_iters):
                break
            if should_stop is not None and should_stop():
                break
            lb = bound() if bound is not None else None
            if lb is not None and (math.isinf(lb) or (best.complete and best.makespan <= lb + bound_tol)):
                break  # optimal, or proven infeasible
            el = now - t0
            if stall and max_iters is None and el > STALL_AFTER_S and now - last_imp > max(STALL_MIN_S, STALL_FRAC * el):
                break
            it += 1
            frac = min(1.0, el / max(time_limit_s, 1e-9)) if max_iters is None else it / max_iters
            temp = T0 * (Tf / T0) ** frac
            cand = self.neighbour(cur)
            ck = cand.key(self.penalty)
            cu, bu = len(cand.unassigned), len(best.unassigned)
            cms = cand.makespan
            better = cu < bu or (cu == bu and cms < best.makespan - 1e-6)
            if better or (cu == bu and cms <= best.makespan + 1e-6 and ck < best_key - 1e-9):
                best, best_key = cand.copy(), ck
                if better:
                    last_imp = time.perf_counter()
                    if on_improve is not None:
                        on_improve(last_imp - t0, best)
            if ck < cur_key - temp * math.log(max(self.rng.random(), 1e-300)):
                cur, cur_key = cand, ck
        self.iterations = it
        return best
