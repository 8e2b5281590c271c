"""How much to trust a plan's durations: duration factors, Monte-Carlo evaluation, robust choice.

The paper (section V.C) closes on this: action durations are fixed a priori, execution drifts
(Table I), and "considering optimistic, realistic and pessimistic estimations of action
durations, and then evaluating corresponding plans might help". Here:

- `duration_factors(store)`: per action type, multipliers of the planned duration (actual /
  planned) for an optimistic, a realistic and a pessimistic reading. Learnt from the steps done in
  past executions kept in the store (10th percentile, median, 90th percentile of actual/planned),
  shrunk towards priors while there are few of them; the priors alone when there are none.
- `scenario_makespans(plan, factors)`: the plan's makespan under each reading (each vehicle runs
  its steps back to back with scaled durations, as the untimed executive does).
- `evaluate(plan, mission, runs, seeds, sea, deadline_s)`: Monte-Carlo over seeds of the
  simulated sea, as fast as possible (no real time): p50 and p90 of the makespan, how often every
  task's data is delivered, and how often before the deadline.
- `prefer_robust(candidates, mission)`: of several solved plans, the one with the best p90.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterable, Sequence
from typing import Any

from ..models.mission import Mission
from ..models.plan import PlanDocument
from .sea import SEA_STATES
from .simulator import FleetSimulator, StepRecord

log = logging.getLogger("pierside.execution")

ACTIONS = ("move", "survey", "sample", "communicate")
SCENARIOS = ("optimistic", "realistic", "pessimistic")

# actual / planned duration; from the simulated realistic sea and the paper's Table I magnitudes
PRIORS: dict[str, tuple[float, float, float]] = {
    "move": (1.0, 1.12, 1.45),
    "survey": (1.0, 1.05, 1.15),
    "sample": (1.0, 1.05, 1.35),
    "communicate": (1.0, 1.003, 1.01),
}
PRIOR_WEIGHT = 20  # learnt quantiles count as much as the prior after this many samples
MIN_PLANNED_S = 1.0
EVAL_DT_S = 4.0  # coarser than the live simulator: durations barely depend on dt (see simulator)


def _quantile(xs: Sequence[float], q: float) -> float:
    s = sorted(xs)
    if not s:
        return float("nan")
    pos = q * (len(s) - 1)
    lo, hi = math.floor(pos), math.ceil(pos)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def ratios_from_records(records: Iterable[StepRecord | dict[str, Any]]) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {a: [] for a in ACTIONS}
    for r in records:
        rec = StepRecord.from_dict(r) if isinstance(r, dict) else r
        dur = rec.actual_duration_s
        if rec.status != "done" or dur is None or rec.planned_duration_s < MIN_PLANNED_S:
            continue
        if rec.action in out:
            out[rec.action].append(dur / rec.planned_duration_s)
    return out


def factors_from_ratios(ratios: dict[str, list[float]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for a in ACTIONS:
        prior = PRIORS[a]
        xs = ratios.get(a) or []
        n = len(xs)
        if n == 0:
            out[a] = {"optimistic": prior[0], "realistic": prior[1], "pessimistic": prior[2], "samples": 0,
                      "source": "prior"}
            continue
        learnt = (_quantile(xs, 0.1), _quantile(xs, 0.5), _quantile(xs, 0.9))
        w = n / (n + PRIOR_WEIGHT)
        vals = [w * lv + (1 - w) * pv for lv, pv in zip(learnt, prior, strict=True)]
        vals[1] = max(vals[1], vals[0])
        vals[2] = max(vals[2], vals[1])
        out[a] = {"optimistic": round(vals[0], 4), "realistic": round(vals[1], 4),
                  "pessimistic": round(vals[2], 4), "samples": n, "source": "learnt"}
    return out


def duration_factors(store: Any | None = None) -> dict[str, dict[str, Any]]:
    """Per action type: {optimistic, realistic, pessimistic, samples, source} multipliers, from
    every finished execution in `store` (one pass; the executive keeps a `DurationLearner`)."""
    learner = DurationLearner()
    if store is not None:
        learner.load(store)
    return learner.factors()


class DurationLearner:
    """The learnt duration factors, kept up to date as executions finish instead of being
    recomputed from the whole history on every question."""

    def __init__(self) -> None:
        self._ratios: dict[str, list[float]] = {a: [] for a in ACTIONS}
        self._factors: dict[str, dict[str, Any]] | None = None

    def load(self, store: Any) -> None:
        """Read every finished execution's ratios once (call it off the event loop)."""
        try:
            rows = store.execution_ratios()
        except Exception:  # a store that cannot answer leaves the priors
            log.exception("the learnt duration factors could not be read; the priors stand")
            return
        for row in rows:
            self.add(row["ratios"] if "ratios" in row else ratios_from_records(row["records"]))

    def add(self, ratios: dict[str, list[float]]) -> None:
        for a in ACTIONS:
            self._ratios[a].extend(ratios.get(a) or [])
        self._factors = None

    def factors(self) -> dict[str, dict[str, Any]]:
        if self._factors is None:
            self._factors = factors_from_ratios(self._ratios)
        return self._factors


def live_factors(records: Iterable[StepRecord], min_samples: int = 3) -> dict[str, float]:
    """Realistic factors from the steps done so far in one execution (priors until `min_samples`)."""
    planned: dict[str, float] = {}
    actual: dict[str, float] = {}
    count: dict[str, int] = {}
    for r in records:
        dur = r.actual_duration_s
        if r.status != "done" or dur is None:
            continue
        planned[r.action] = planned.get(r.action, 0.0) + r.planned_duration_s
        actual[r.action] = actual.get(r.action, 0.0) + dur
        count[r.action] = count.get(r.action, 0) + 1
    out = {}
    for a in ACTIONS:
        if count.get(a, 0) >= min_samples and planned.get(a, 0.0) > 0:
            out[a] = actual[a] / planned[a]
        else:
            out[a] = PRIORS[a][1]
    return out


def scenario_makespans(plan: PlanDocument, factors: dict[str, dict[str, Any]] | None = None) -> dict[str, float]:
    """The plan's makespan under each reading of the durations (vehicles back to back)."""
    f = factors or factors_from_ratios({})
    out: dict[str, float] = {"planned": float(plan.makespan_s or 0.0)}
    for sc in SCENARIOS:
        ends: dict[str, float] = {}
        for s in sorted(plan.steps, key=lambda s: s.start_s):
            k = float(f.get(s.action, {}).get(sc, 1.0))
            ends[s.vehicle] = ends.get(s.vehicle, 0.0) + s.duration_s * k
        out[sc] = round(max(ends.values(), default=0.0), 3)
    return out


def evaluate(
    plan: PlanDocument,
    mission: Mission,
    runs: int = 50,
    seeds: Sequence[int] | None = None,
    sea: str = "realistic",
    deadline_s: float | None = None,
    *,
    timed: bool = False,
    padding_s: float = 0.0,
    dt: float = EVAL_DT_S,
) -> dict[str, Any]:
    """Simulate the plan `runs` times (seeds 1..runs unless given) without real time.

    deadline_s defaults to 1.1 x the planned makespan (of the padded schedule when timed)."""
    if sea not in SEA_STATES:
        raise ValueError(f"sea must be one of {', '.join(SEA_STATES)}")
    if plan.status != "solved":
        raise ValueError(f"plan {plan.id} is {plan.status}, not solved")
    seed_list = list(seeds) if seeds is not None else list(range(1, max(1, int(runs)) + 1))
    if not seed_list:
        raise ValueError("no seeds to run")
    t0 = time.perf_counter()
    task_ids = {t.id for t in mission.tasks}
    makespans: list[float] = []
    finish: list[float] = []  # when the last task's data was delivered (inf if never)
    all_delivered = 0
    ratios: dict[str, list[float]] = {a: [] for a in ACTIONS}
    deltas: dict[str, list[float]] = {a: [] for a in ACTIONS}
    planned = None
    for seed in seed_list:
        sim = FleetSimulator(plan, mission, sea=sea, seed=int(seed), timed=timed, padding_s=padding_s, dt=dt)
        if planned is None:
            planned = sim.planned_makespan()
        sim.run(until_s=max(7 * 86400.0, 20 * (planned or 0.0)))
        makespans.append(sim.actual_makespan())
        ok = task_ids <= set(sim.delivered_at)
        all_delivered += ok
        finish.append(max((sim.delivered_at[t] for t in task_ids), default=0.0) if ok else math.inf)
        for a, xs in ratios_from_records(sim.records.values()).items():
            ratios[a].extend(xs)
        for r in sim.records.values():
            if r.status == "done" and r.actual_duration_s is not None:
                deltas[r.action].append(r.actual_duration_s - r.planned_duration_s)
    planned = float(planned or 0.0)
    deadline = float(deadline_s) if deadline_s is not None else round(1.1 * planned, 3)
    n = len(seed_list)
    before = sum(1 for f in finish if f <= deadline + 1e-9)

    def stats(xs: list[float]) -> dict[str, float] | None:
        if not xs:
            return None
        m = sum(xs) / len(xs)
        sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1)) if len(xs) > 1 else 0.0
        return {"count": len(xs), "mean_s": round(m, 3), "std_s": round(sd, 3)}

    return {
        "plan_id": plan.id,
        "runs": n,
        "seeds": seed_list if n <= 100 else [seed_list[0], seed_list[-1]],
        "sea": sea,
        "timed": timed,
        "padding_s": padding_s,
        "planned_makespan_s": round(planned, 3),
        "p50_makespan_s": round(_quantile(makespans, 0.5), 3),
        "p90_makespan_s": round(_quantile(makespans, 0.9), 3),
        "mean_makespan_s": round(sum(makespans) / n, 3),
        "min_makespan_s": round(min(makespans), 3),
        "max_makespan_s": round(max(makespans), 3),
        "deadline_s": deadline,
        "p_all_delivered": round(all_delivered / n, 4),
        "p_all_delivered_before_deadline": round(before / n, 4),
        "discrepancy": {a: s for a in ACTIONS if (s := stats(deltas[a])) is not None},
        "factors": factors_from_ratios(ratios),
        "scenarios": scenario_makespans(plan),
        "elapsed_s": round(time.perf_counter() - t0, 3),
    }


def rank_robust(candidates: Sequence[PlanDocument], mission: Mission, *, runs: int = 30,
                sea: str = "realistic", seeds: Sequence[int] | None = None,
                deadline_s: float | None = None) -> list[tuple[PlanDocument, dict[str, Any]]]:
    """Solved candidates with their evaluation, best first: lowest p90, then p50, then makespan."""
    scored = []
    for plan in candidates:
        if plan.status != "solved":
            continue
        rep = evaluate(plan, mission, runs=runs, seeds=seeds, sea=sea, deadline_s=deadline_s)
        scored.append((plan, rep))
    scored.sort(key=lambda pr: (pr[1]["p90_makespan_s"], pr[1]["p50_makespan_s"], pr[0].makespan_s or 0.0))
    return scored


def prefer_robust(candidates: Sequence[PlanDocument], mission: Mission, *, runs: int = 30,
                  sea: str = "realistic", seeds: Sequence[int] | None = None) -> PlanDocument:
    """The candidate with the best p90 makespan in the simulated sea (the first one when none
    is solved). Same seeds for every candidate: a paired comparison."""
    if not candidates:
        raise ValueError("no candidate plans")
    ranked = rank_robust(candidates, mission, runs=runs, sea=sea, seeds=seeds)
    return ranked[0][0] if ranked else candidates[0]
