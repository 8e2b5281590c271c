"""The covering bound (`fleet/cover.py`): its knapsacks are exact over a superset of the sets a
vehicle can fly within m, its proofs are below the proven optimum, and it sees what a vehicle
cannot share: four long tasks for three vehicles put two on one of them."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import ll, small_mission
from pierside.core.engines.fleet import cover as cover_mod
from pierside.core.engines.fleet.bound import compute_bound, radial_travel, trivial_bound
from pierside.core.engines.fleet.cover import Knapsacks, cover_bound
from pierside.core.engines.fleet.exact import exact_makespan
from pierside.core.engines.fleet.model import FleetModel
from pierside.core.instance import compile_mission
from pierside.models.mission import Mission


def cfg(n: int) -> settings:
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


def model_of(mission: dict) -> FleetModel:
    return FleetModel.from_instance(compile_mission(Mission.model_validate(mission)))


@cfg(15)
@given(st.tuples(st.integers(0, 10**6), st.integers(1, 3), st.integers(2, 7)), st.integers(0, 10**6),
       st.floats(0.3, 1.5))
def test_knapsack_is_the_best_set_of_a_superset_of_the_possible_ones(case: tuple[int, int, int], seed: int,
                                                                     scale: float) -> None:
    m = model_of(small_mission(*case))
    ks = Knapsacks(m, radial_travel(m))
    mu = np.random.default_rng(seed).uniform(0.0, 1.0, m.n_tasks)
    for v in range(m.n_vehicles):
        tasks = [int(t) for t in ks.order[v]]
        if not tasks:
            continue
        # on the edge: some set needs exactly the budget (rounding the wrong way loses it)
        rng = np.random.default_rng(seed + v)
        edge = tuple(int(t) for t in rng.choice(tasks, size=rng.integers(1, len(tasks) + 1), replace=False))
        budget = ks.load(v, edge) if scale < 0.9 else scale * max(ks.load(v, tuple(tasks)), 1.0)
        q = budget / cover_mod.CELLS
        possible = loose = 0.0
        for k in range(1, len(tasks) + 1):
            for S in itertools.combinations(tasks, k):
                load, worth = ks.load(v, S), float(mu[list(S)].sum())
                if load <= budget:
                    possible = max(possible, worth)
                if load <= budget + (k + 1) * q:
                    loose = max(loose, worth)
        top, sets = ks.best(v, mu, budget, 3)
        assert possible - 1e-9 <= top <= loose + 1e-9
        for value, S in sets:  # the sets it names are worth what it says, and fit the rounding
            assert abs(value - float(mu[list(S)].sum())) < 1e-9
            assert ks.load(v, S) <= budget + (len(S) + 1) * q


@cfg(10)
@given(st.tuples(st.integers(0, 10**6), st.integers(2, 3), st.integers(3, 6)))
def test_cover_bound_is_at_most_the_proven_optimum(case: tuple[int, int, int]) -> None:
    m = model_of(small_mission(*case))
    ex = exact_makespan(m, 20.0)
    assert ex["status"] == "OPTIMAL"
    info: dict = {}
    lb = cover_bound(m, radial_travel(m), trivial_bound(m), 2.0, detail=info)
    assert lb <= ex["makespan_s"] + 1e-6, info


def test_four_long_tasks_for_three_vehicles_put_two_on_one() -> None:
    # three alike vehicles at a pier, four 1,000 s camera samples 100 m out: one vehicle does two,
    # so M >= its trip out + 2,000 s; every single-task bound (and an LP splitting tasks) sees 1,000
    vehicles = [{"id": f"auv-{i}", "depot": ll(0, 10.0 * i), "speed_mps": 1.0, "battery_wh": 2000.0,
                 "payloads": ["camera"]} for i in range(3)]
    tasks = [{"id": f"c{k}", "type": "sample", "payload": "camera", "point": ll(100.0, 40.0 * k - 60.0),
              "duration_s": 1000.0} for k in range(4)]
    m = model_of({"name": "pigeons", "vehicles": vehicles, "tasks": tasks})
    radial = radial_travel(m)
    one = trivial_bound(m)
    two = float((radial / m.speed[:, None]).min() + 2 * (m.task_s.min() + m.comm_s))
    assert one < two - 900.0
    info: dict = {}
    lb = cover_bound(m, radial, one, 5.0, detail=info)
    assert two * (1 - 2 * cover_mod.GAP) <= lb, info
    best = exact_makespan(m, 10.0)
    assert lb <= best["makespan_s"] + 1e-6


def test_compute_bound_runs_the_cover_between_optimisation_and_probes() -> None:
    # t50v5-like sizes are slow for a unit test: a small random mission shows the wiring, the
    # relaxation's probes start from what the cover proved and the bound keeps the better one
    m = model_of(small_mission(7, 3, 8))
    lb, info = compute_bound(m, 3.0)
    assert "cover" in info, info
    assert lb >= info["cover"][0] - 1e-6
    assert lb <= exact_makespan(m, 20.0)["makespan_s"] + 1e-6


def test_cover_bound_claims_nothing_it_did_not_prove() -> None:
    # with no time it proves nothing, so it gives back what it was given, even a bound of 0 s
    m = model_of(small_mission(3, 2, 4))
    radial = radial_travel(m)
    assert cover_bound(m, radial, 0.0, 0.0) == 0.0
    assert cover_bound(m, radial, 0.5, 0.0) == 0.5
    lb = cover_bound(m, radial, 0.0, 2.0)  # from 0 s it still climbs, by steps of at least 1 s
    assert trivial_bound(m) * 0.5 < lb <= exact_makespan(m, 20.0)["makespan_s"] + 1e-6
