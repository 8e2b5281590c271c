"""The fleet engine's lower bound, term by term: each is below what it bounds.

- a pair's route (a vehicle doing both tasks) is at most every route through both, found by
  brute force, and pairs raise the bound where one vehicle has two tasks far apart;
- the fleet travel of exactly k routes (Held-Karp style Lagrangian over spanning forests) is at
  most the shortest k routes, found by brute force on tiny point sets;
- the lines that carry it into the relaxation are below every point;
- the probes on M (decision problems "a point with M <= m?") prove no more than a plan;
- the whole bound is at most CP-SAT's proven optimum of the engine's model on small missions;
- with DUNE's PopUps (`dune=True`) it is at most the decoded plans' makespans, and forced
  PopUps raise it.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import ll, small_mission
from pierside.core.decode import build_steps
from pierside.core.dune_timing import POPUP_S
from pierside.core.engines.fleet import bound as bound_mod
from pierside.core.engines.fleet.bound import (
    _hull_lines,
    compute_bound,
    end_legs,
    pair_travel,
    routes_travel_bounds,
    task_paths,
)
from pierside.core.engines.fleet.construct import construct
from pierside.core.engines.fleet.exact import exact_makespan
from pierside.core.engines.fleet.model import FleetModel
from pierside.core.engines.fleet.search import Search
from pierside.core.engines.fleet.steps import routes_to_steps
from pierside.core.instance import compile_mission
from pierside.models.mission import Mission


def cfg(n: int) -> settings:
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


def k_routes_optimum(td: np.ndarray, root: np.ndarray, k: int) -> float:
    """Least total travel of exactly k non-empty routes root -> tasks -> root covering every task."""
    T = td.shape[0]
    best = math.inf
    for labels in itertools.product(range(k), repeat=T):
        if len(set(labels)) != k or labels[0] != 0:  # route 0 holds task 0: one labelling per partition
            continue
        total = 0.0
        for r in range(k):
            members = [t for t in range(T) if labels[t] == r]
            total += min(root[p[0]] + sum(td[a, b] for a, b in zip(p, p[1:], strict=False)) + root[p[-1]]
                         for p in itertools.permutations(members))
            if total >= best:
                break
        best = min(best, total)
    return best


points_st = st.tuples(
    st.lists(st.tuples(st.floats(0, 1000), st.floats(0, 1000)), min_size=1, max_size=6),
    st.tuples(st.floats(0, 1000), st.floats(0, 1000)),
)


@cfg(60)
@given(points_st)
def test_fleet_travel_is_at_most_the_shortest_k_routes(case: tuple[list[tuple[float, float]], tuple[float, float]]) -> None:
    pts, home = case
    xy = np.array(pts)
    td = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    root = np.hypot(xy[:, 0] - home[0], xy[:, 1] - home[1])
    K = min(3, len(pts))
    bounds = routes_travel_bounds(td, root, K, time_s=5.0, iterations=300)
    assert bounds.shape == (K,)
    for k in range(1, K + 1):
        assert bounds[k - 1] <= k_routes_optimum(td, root, k) + 1e-6 * (1 + bounds[k - 1])


def test_fleet_travel_beats_the_spanning_forest() -> None:
    # five points on a line away from home: one route must go out and back (2 x 500 m); the
    # forest plus twice the nearest root edge (400 + 2 x 100 = 600 m) misses 400 m of it;
    # the subgradient steps make the far point pay for its second edge
    xy = np.array([[100.0 * (i + 1), 0.0] for i in range(5)])
    td = np.abs(xy[:, None, 0] - xy[None, :, 0])
    root = xy[:, 0].copy()
    bounds = routes_travel_bounds(td, root, 1, time_s=5.0, iterations=300)
    assert bounds[0] == pytest.approx(1000.0, abs=1.0)
    assert bounds[0] <= k_routes_optimum(td, root, 1) + 1e-6


@cfg(200)
@given(st.lists(st.floats(-1e4, 1e4), min_size=1, max_size=12))
def test_hull_lines_are_below_every_point(values: list[float]) -> None:
    v = np.array(values)
    lines = _hull_lines(v)
    assert lines
    for alpha, beta in lines:
        for k, y in enumerate(values, start=1):
            assert alpha + beta * k <= y + 1e-6 * (1 + abs(y))
    # and the hull goes through the first point
    assert max(a + b * 1 for a, b in lines) == pytest.approx(values[0], abs=1e-6 * (1 + abs(values[0])))


@cfg(6)
@given(st.integers(0, 10**6))
def test_probes_on_m_prove_no_more_than_a_plan(seed: int) -> None:
    # 30 tasks: CP-SAT's optimisation, given only its minimum (20 ms), does not close the
    # relaxation, so the probes on M do the work; what they prove stays below a real plan
    mission = small_mission(seed, 4, 30)
    kit = sorted({p for v in mission["vehicles"] for p in v["payloads"]})
    for v in mission["vehicles"]:  # every vehicle may do every task: no exclusive walk closes it
        v["payloads"] = kit
    m = FleetModel.from_instance(compile_mission(Mission.model_validate(mission)))
    best = Search(m, seed=1).run(construct(m, seed=1), time_limit_s=5.0, max_iters=40)
    raised: list[float] = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(bound_mod, "OPTIMISE_SHARE", 0.0)
        lb, info = compute_bound(m, 3.0, on_bound=raised.append)
    assert lb <= best.makespan + 1e-6, info
    assert all(r <= best.makespan + 1e-6 for r in raised)
    if info.get("status") != "OPTIMAL":
        assert info["probes"][0] > 0, info


@cfg(100)
@given(st.integers(1000, 4999), st.lists(st.sampled_from(["answer", "timeout"]), min_size=1, max_size=30))
def test_probe_steps_stop_below_the_optimum_and_near_it(opt: int, answers: list[str]) -> None:
    # the steps on M against an oracle MIP whose optimum is `opt` (1/100 s): a probe below it is
    # INFEASIBLE, at or above it FEASIBLE, or it runs out of time (`answers`, in turn)
    from ortools.sat.python import cp_model

    cm = cp_model.CpModel()
    cm.minimize(cm.new_int_var(0, 10**6, "M"))
    turn = itertools.cycle(answers)

    def probe(_proto: object, _index: int, m: int, _t: float, _stop: object) -> str:
        if next(turn) == "timeout":
            return "UNKNOWN"
        return "INFEASIBLE" if m < opt else "FEASIBLE"

    raised: list[float] = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(bound_mod, "_run", lambda *a, **k: ("FEASIBLE", 1000.0, 5000.0))
        mp.setattr(bound_mod, "_probe", probe)
        bnd, _ = bound_mod._solve_relaxation(cm, 1e9, None, {}, raised.append)
    assert bnd * 100 <= opt + 1e-9
    assert all(r * 100 <= opt + 1e-9 for r in raised)
    if "timeout" not in answers:  # every probe answered: the steps reach the optimum's neighbourhood
        assert bnd * 100 >= opt * (1 - 2 * bound_mod.PROBE_GAP) - 2


@cfg(10)
@given(st.tuples(st.integers(0, 10**6), st.integers(2, 3), st.integers(3, 6)))
def test_bound_is_at_most_the_proven_optimum(case: tuple[int, int, int]) -> None:
    m = FleetModel.from_instance(compile_mission(Mission.model_validate(small_mission(*case))))
    ex = exact_makespan(m, 20.0)
    assert ex["status"] == "OPTIMAL"  # 6 tasks close in well under a second
    lb, info = compute_bound(m, 2.0)
    # the exact model rounds arcs up by < 1/100 s each
    assert lb <= ex["makespan_s"] + 1e-6, info


def decoded_makespan(inst: object, m: FleetModel, routes: list[list[int]]) -> float:
    steps = build_steps(inst, routes_to_steps(m, routes))
    return max((st.start_s + st.duration_s for st in steps), default=0.0)


@cfg(25)
@given(st.tuples(st.integers(0, 10**6), st.integers(1, 4), st.integers(2, 12)))
def test_dune_bound_is_at_most_the_decoded_plans(case: tuple[int, int, int]) -> None:
    inst = compile_mission(Mission.model_validate(small_mission(*case)))
    m = FleetModel.from_instance(inst)
    best = Search(m, seed=1).run(construct(m, seed=1), time_limit_s=5.0, max_iters=40)
    assert best.complete
    lb, info = compute_bound(m, 1.0, dune=True)
    assert lb <= decoded_makespan(inst, m, best.routes) + 1e-3, info
    # without `dune` it bounds the model's own makespans (what the search stops on)
    plain, _ = compute_bound(m, 1.0)
    assert plain <= best.makespan + 1e-3


def test_forced_popups_raise_the_bound() -> None:
    # one vehicle, two contacts 1 km either side of its pier: both moves into them are longer
    # than 300 m, so the decoded plan has two PopUps, and the bound knows it
    mission = {
        "name": "two-far-contacts",
        "vehicles": [{"id": "solo", "depot": ll(0, 0), "speed_mps": 1.0, "battery_wh": 1000.0, "move_w": 10.0,
                      "payloads": ["ctd"]}],
        "tasks": [{"id": "east", "type": "sample", "payload": "ctd", "point": ll(1000, 0)},
                  {"id": "west", "type": "sample", "payload": "ctd", "point": ll(-1000, 0)}],
    }
    inst = compile_mission(Mission.model_validate(mission))
    m = FleetModel.from_instance(inst)
    plain, _ = compute_bound(m, 1.0)
    dune, info = compute_bound(m, 1.0, dune=True)
    assert dune >= plain + 2 * POPUP_S - 0.05, info
    best = Search(m, seed=1).run(construct(m, seed=1), time_limit_s=5.0, max_iters=10)
    assert dune <= decoded_makespan(inst, m, best.routes) + 1e-3


def test_an_exclusive_walk_is_no_longer_than_a_route_a_survey_carries() -> None:
    # "cam" alone carries a camera, so its walk start -> contact -> depot (2 km) is in every plan's
    # bound; but a survey on the way (which "far", 5 km off, could do too) carries it 800 m of the
    # way as part of the survey's own time: its real travel is about 1.2 km, and the walk must not
    # count those 800 m once more (a bench plan of t12v3 came in under such a bound)
    box = [ll(100, -10), ll(900, -10), ll(900, 10), ll(100, 10), ll(100, -10)]
    mission = {
        "name": "carried",
        "vehicles": [
            {"id": "cam", "depot": ll(0, 0), "speed_mps": 1.0, "battery_wh": 2000.0, "payloads": ["camera", "sidescan"]},
            {"id": "far", "depot": ll(0, 5000), "speed_mps": 1.0, "battery_wh": 2000.0, "payloads": ["sidescan"]},
        ],
        "tasks": [
            {"id": "strip", "type": "survey", "payload": "sidescan", "area": {"type": "Polygon", "coordinates": [box]}},
            {"id": "contact", "type": "sample", "payload": "camera", "point": ll(1000, 0)},
        ],
    }
    inst = compile_mission(Mission.model_validate(mission))
    m = FleetModel.from_instance(inst)
    best = Search(m, seed=1).run(construct(m, seed=1), time_limit_s=5.0, max_iters=20)
    assert best.routes[0] and len(best.routes[0]) == 2  # "cam" does both
    assert m.route_dist(0, best.routes[0]) < 1500.0  # carried along the strip
    lb, info = compute_bound(m, 2.0)
    assert lb <= best.makespan + 1e-6, info
    dune, info = compute_bound(m, 2.0, dune=True)
    assert dune <= decoded_makespan(inst, m, best.routes) + 1e-3, info


def plain_travel(m: FleetModel, v: int, nodes: list[int]) -> float:
    """Metres vehicle v moves flying `nodes` (plain distances, no PopUps), start to depot."""
    stops = [int(m.start[v])] + [x for n in nodes for x in (int(m.node_in[n]), int(m.node_out[n]))] + [int(m.depot[v])]
    return float(sum(m.dist[a, b] for a, b in zip(stops[::2], stops[1::2], strict=True)))


def carried_mission() -> dict:
    """Two vehicles, a 800 m survey strip on the way to two contacts (the strip carries a route)."""
    box = [ll(100, -10), ll(900, -10), ll(900, 10), ll(100, 10), ll(100, -10)]
    return {
        "name": "strip-and-contacts",
        "vehicles": [
            {"id": "a", "depot": ll(0, 0), "speed_mps": 1.0, "battery_wh": 2000.0, "payloads": ["camera", "sidescan"]},
            {"id": "b", "depot": ll(0, 40), "position": ll(500, 300), "speed_mps": 1.5, "battery_wh": 2000.0,
             "payloads": ["camera", "sidescan"]},
        ],
        "tasks": [
            {"id": "strip", "type": "survey", "payload": "sidescan", "area": {"type": "Polygon", "coordinates": [box]}},
            {"id": "c1", "type": "sample", "payload": "camera", "point": ll(1000, 0)},
            {"id": "c2", "type": "sample", "payload": "camera", "point": ll(950, 200)},
            {"id": "c3", "type": "sample", "payload": "camera", "point": ll(-300, 100)},
        ],
    }


def assert_pairs_below_routes(m: FleetModel) -> None:
    from_start, to_depot = end_legs(m)
    G = task_paths(m)
    ok = m.usable()
    for v in range(m.n_vehicles):
        P = pair_travel(from_start[v], to_depot[v], G)
        tasks = [int(t) for t in np.flatnonzero(ok[v])]
        for k in range(2, min(4, len(tasks)) + 1):
            for seq in itertools.permutations(tasks, k):
                for flips in itertools.product((0, 1), repeat=k):
                    d = plain_travel(m, v, [2 * t + o for t, o in zip(seq, flips, strict=True)])
                    for a, b in itertools.combinations(seq, 2):
                        assert P[a, b] <= d + 1e-6, (v, seq, flips, a, b)


@cfg(12)
@given(st.tuples(st.integers(0, 10**6), st.integers(1, 3), st.integers(2, 6)))
def test_a_pair_route_is_no_longer_than_any_route_through_both(case: tuple[int, int, int]) -> None:
    assert_pairs_below_routes(FleetModel.from_instance(compile_mission(Mission.model_validate(small_mission(*case)))))


def test_a_pair_route_lets_a_survey_carry_the_vehicle() -> None:
    m = FleetModel.from_instance(compile_mission(Mission.model_validate(carried_mission())))
    assert_pairs_below_routes(m)
    # and it is more than the farther task's out-and-back: c1 east, c3 west
    from_start, to_depot = end_legs(m)
    P = pair_travel(from_start[0], to_depot[0], task_paths(m))
    c1, c3 = m.task_ids.index("c1"), m.task_ids.index("c3")
    assert P[c1, c3] > (from_start + to_depot)[0, c1] + 400.0


def test_pairs_raise_the_bound_of_a_vehicle_between_two_far_tasks() -> None:
    # "near" must do both contacts (1 km east and west of its pier): "far" could, but its round
    # trip alone is above 20,000 s. Out-and-back and edge forms see 3 km of the 4 km it flies
    mission = {
        "name": "east-and-west",
        "vehicles": [
            {"id": "near", "depot": ll(0, 0), "speed_mps": 1.0, "battery_wh": 5000.0, "payloads": ["ctd"]},
            {"id": "far", "depot": ll(0, 5000), "speed_mps": 0.5, "battery_wh": 5000.0, "payloads": ["ctd"]},
        ],
        "tasks": [{"id": "east", "type": "sample", "payload": "ctd", "point": ll(1000, 0)},
                  {"id": "west", "type": "sample", "payload": "ctd", "point": ll(-1000, 0)}],
    }
    m = FleetModel.from_instance(compile_mission(Mission.model_validate(mission)))
    best = Search(m, seed=1).run(construct(m, seed=1), time_limit_s=5.0, max_iters=10)
    assert [len(r) for r in best.routes] == [2, 0]
    service = m.service_s(0, best.routes[0])
    lb, info = compute_bound(m, 2.0)
    assert info["pairs"] >= 1
    assert lb - service >= 4000.0 - 1.0 and lb <= best.makespan + 1e-6, info
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(bound_mod, "PAIR_BUDGET", 0)
        without, _ = compute_bound(m, 2.0)
    assert without - service < 3500.0
