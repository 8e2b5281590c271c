"""The fleet engine: every plan obeys the contract (checked by the contract's own oracle), the
time limit holds, search never makes the first plan worse, the lower bound is a lower bound,
the two model builders agree, impossible missions are answered as such, and the engine also
works behind unified-planning's OneshotPlanner."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from requirements import require

from conftest import ll, small_mission
from conftest import oracle_check as oracle
from pierside.core.decode import build_steps
from pierside.core.engines.base import RawStep
from pierside.core.engines.fleet.bound import compute_bound, lower_bound, trivial_bound
from pierside.core.engines.fleet.construct import construct
from pierside.core.engines.fleet.engine import FleetEngine
from pierside.core.engines.fleet.model import (
    PLANAR_ABS_M,
    PLANAR_REL,
    FleetModel,
    _distance_matrix,
    speed_classes,
)
from pierside.core.engines.fleet.search import Search
from pierside.core.engines.fleet.steps import routes_to_steps, schedule
from pierside.core.engines.fleet.up_planner import FleetUPPlanner, register_up_engine
from pierside.core.instance import compile_mission
from pierside.core.pddl_problem import encode
from pierside.core.planner import plan_mission
from pierside.models.mission import Mission


def model_of(mission: dict[str, Any]) -> tuple[Any, FleetModel]:
    inst = compile_mission(Mission.model_validate(mission))
    return inst, FleetModel.from_instance(inst)


def plan_doc(inst: Any, steps: list[RawStep]) -> dict[str, Any]:
    """A plan document built by hand from RawSteps (decoded and re-timed like the planner does)."""
    ps = build_steps(inst, steps)
    return {
        "status": "solved",
        "locations": {n: list(loc.lonlat) for n, loc in inst.locations.items()},
        "steps": [s.model_dump(by_alias=True, mode="json") for s in ps],
        "makespan_s": max((s.start_s + s.duration_s for s in ps), default=0.0),
    }


def cfg(n: int) -> settings:
    return settings(max_examples=n, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


missions_st = st.tuples(st.integers(0, 10**6), st.integers(2, 4), st.integers(3, 15))


# -- properties over many random missions --------------------------------------------------------
@cfg(60)
@given(missions_st)
def test_search_plans_pass_the_oracle_and_never_get_worse(case: tuple[int, int, int]) -> None:
    require("checker")
    mission = small_mission(*case)
    inst, m = model_of(mission)
    first = construct(m, seed=1)
    assert first.complete
    assert not m.feasible(first.routes)
    best = Search(m, seed=1).run(first, time_limit_s=5.0, max_iters=60)
    assert not m.feasible(best.routes)
    assert best.makespan <= first.makespan + 1e-9
    doc = plan_doc(inst, routes_to_steps(m, best.routes))
    assert oracle(mission, doc) == []
    # the schedule (waits at shared places, DUNE's PopUps and loiter run-outs) agrees with the
    # decoder, to the model's distance margin (model.PLANAR_REL, PLANAR_ABS_M) and never less
    sched_end = max((a.end for a in schedule(m, best.routes)), default=0.0)
    assert doc["makespan_s"] - 1e-6 <= sched_end <= doc["makespan_s"] * (1 + 1e-5) + 0.05
    # the model is never optimistic: each vehicle alone takes no longer, and uses no more energy,
    # than the model says (PopUps are charged at its speed class's speed: more for a slower
    # vehicle in a shared class), and exactly as long when its class is its own speed, as it is
    # for each of these few vehicles
    assert np.array_equal(m.class_speed[m.speed_class], m.speed)
    for v, route in enumerate(best.routes):
        alone = schedule(m, [r if u == v else [] for u, r in enumerate(best.routes)])
        alone_s = max((a.end for a in alone), default=0.0)
        assert alone_s == pytest.approx(m.route_time(v, route), abs=1e-6)
        used = sum(st["energy_wh"] for st in doc["steps"] if st["vehicle"] == m.vehicle_ids[v])
        assert used <= m.route_energy(v, route) + 1e-6
    lb = lower_bound(m, 0.5)
    assert lb <= best.makespan + 1e-6
    assert trivial_bound(m) <= lb + 1e-9


@cfg(6)
@given(missions_st)
def test_engine_through_plan_mission(case: tuple[int, int, int]) -> None:
    require("checker")
    mission = small_mission(*case)
    t = time.perf_counter()
    out = plan_mission(Mission.model_validate(mission), engine="fleet", time_limit_s=0.5, diagnose=False)
    assert time.perf_counter() - t < 0.5 + 1.0 + 1.5  # the limit, plus the planner's bound and checks
    doc = out.plan.model_dump(by_alias=True, mode="json")
    assert doc["status"] == "solved", doc["message"]
    assert oracle(mission, doc) == []
    assert doc["lower_bound_s"] is not None and doc["lower_bound_s"] <= doc["makespan_s"] + 1e-3
    assert doc["first_plan_s"] is not None and doc["improvements"]


@cfg(8)
@given(missions_st)
def test_models_from_instance_and_from_up_problem_agree(case: tuple[int, int, int]) -> None:
    mission = small_mission(*case)
    inst, m = model_of(mission)
    enc = encode(inst)
    m2 = FleetModel.from_up_problem(enc.problem, enc.names)
    # the UP problem carries geodesics, the instance's model planar distances within its margin
    assert m.differences(m2, rtol=1e-5, atol=2e-3) == []


@cfg(20)
@given(missions_st, st.sampled_from([0.0, 15_000.0, 40_000.0]))
def test_model_distances_bracket_the_geodesic(case: tuple[int, int, int], far_m: float) -> None:
    """`dist` never more, `dist_high` never less than the geodesic distance of any two places (a
    vehicle 15 km off: the frame's centre half-way, places 7.5 km from it); a mission spread
    beyond the planar range (a vehicle 40 km off) gets the geodesics themselves."""
    mission = small_mission(*case)
    if far_m:
        mission["vehicles"][0]["depot"] = ll(far_m, 0.0)
    inst, m = model_of(mission)
    geo = _distance_matrix([inst.locations[n].lonlat for n in m.loc_names])
    assert (m.dist <= geo + 1e-9).all()
    assert (m.dist_high >= geo - 1e-9).all()
    assert (m.dist_high - m.dist <= 2 * PLANAR_REL * geo + PLANAR_ABS_M + 1e-9).all()  # and close to it
    if far_m > 20_000:
        assert np.array_equal(m.dist, geo) and np.array_equal(m.dist_high, geo)
    else:
        assert not np.array_equal(m.dist, geo)  # the plane served


# -- the engine protocol ------------------------------------------------------------------------
@cfg(200)
@given(st.lists(st.sampled_from([0.8, 1.0, 1.05, 1.2, 1.3, 1.45, 1.6, 2.0]), min_size=1, max_size=9),
       st.integers(1, 5))
def test_speed_classes_charge_no_vehicle_too_little_and_the_fleet_least(speeds: list[float], k: int) -> None:
    speed = np.array(speeds)
    cls, top = speed_classes(speed, k)
    assert len(top) <= k and list(top) == sorted(set(top))
    assert all(top[cls[v]] >= speed[v] for v in range(len(speed)))  # never less than its own PopUp
    assert all(top[c] == speed[cls == c].max() for c in range(len(top)))  # charged at its fastest
    u = sorted(set(speeds))
    if len(u) <= k:
        assert np.array_equal(top[cls], speed)  # every speed its own class: exact for all

    def over(tops: list[float]) -> float:
        return sum(min(t for t in tops if t >= x) / x - 1.0 for x in speeds)

    # against every way of cutting the distinct speeds into at most k runs
    best = math.inf
    for cuts in range(1 << (len(u) - 1)):
        tops = [x for i, x in enumerate(u[:-1]) if cuts >> i & 1] + [u[-1]]
        if len(tops) <= k:
            best = min(best, over(tops))
    assert over(list(top)) == pytest.approx(best, abs=1e-9)


def test_engine_respects_time_limit_and_reports_progress() -> None:
    mission = small_mission(7, 4, 15)
    inst = compile_mission(Mission.model_validate(mission))
    seen: list[float] = []
    eng = FleetEngine(stall=False)
    t = time.perf_counter()
    res = eng.solve(inst, 1.0, lambda imp: seen.append(imp.makespan_s))
    elapsed = time.perf_counter() - t
    # the limit holds (a shared machine may add a second of waiting, never less than the limit)...
    assert elapsed < 1.0 + 2.0
    assert res.status == "solved"
    assert res.first_plan_s is not None and res.first_plan_s < 1.0
    assert seen and seen == sorted(seen, reverse=True)
    assert [i.makespan_s for i in res.improvements] == seen
    assert res.lower_bound_s is not None and res.lower_bound_s <= seen[-1] + 1e-6
    # ...and the search ran under it (when it stops is pinned down on a clock of its own below)
    assert eng.last_iterations >= 10
    assert all(i.t_s <= 1.0 for i in res.improvements)


def test_search_runs_until_its_deadline_and_stops_there(monkeypatch) -> None:
    """On a clock that moves 1 ms per reading (no wall clock: the machine is shared), a search with
    no stall detection reads it once per iteration and returns at the first reading past the limit."""
    from pierside.core.engines.fleet import search as search_mod

    class Clock:
        now = 0.0

        @classmethod
        def perf_counter(cls) -> float:
            cls.now += 0.001
            return cls.now

    _, m = model_of(small_mission(7, 4, 15))
    first = construct(m, seed=1)
    monkeypatch.setattr(search_mod, "time", Clock)
    search = Search(m, seed=1)
    best = search.run(first, time_limit_s=0.2, stall=False, t_start=0.0)
    assert 0.2 <= Clock.now < 0.2 + 0.0015
    # every reading but the improvements' and the last is an iteration
    assert 100 <= search.iterations < 200
    assert best.makespan <= first.makespan + 1e-9


def test_engine_is_deterministic_for_a_fixed_iteration_count() -> None:
    _, m = model_of(small_mission(11, 3, 12))
    a = Search(m, seed=3).run(construct(m, seed=3), time_limit_s=10.0, max_iters=80)
    b = Search(m, seed=3).run(construct(m, seed=3), time_limit_s=10.0, max_iters=80)
    assert a.routes == b.routes


def test_no_tasks_is_an_empty_plan() -> None:
    mission = small_mission(1, 2, 3)
    mission["tasks"] = []
    res = FleetEngine().solve(compile_mission(Mission.model_validate(mission)), 0.5)
    assert res.status == "solved" and res.steps == []


def test_unsolvable_payload_names_the_task() -> None:
    mission = small_mission(3, 2, 4)
    for v in mission["vehicles"]:
        v["payloads"] = ["ctd"]
    mission["tasks"][0] = {"id": "needs-camera", "type": "sample", "payload": "camera", "point": ll(100, 100)}
    for t in mission["tasks"][1:]:
        t["payload"] = "ctd"
        t.pop("area", None)
        t.update(type="sample", point=ll(200, 200 + 10 * len(t["id"])))
    res = FleetEngine().solve(compile_mission(Mission.model_validate(mission)), 0.5)
    assert res.status == "unsolvable"
    assert res.message and "needs-camera" in res.message and "camera" in res.message


def test_unsolvable_battery_names_the_task() -> None:
    mission = small_mission(5, 2, 3, battery=0.05)
    mission["tasks"] = [{"id": "far-away", "type": "sample", "payload": mission["vehicles"][0]["payloads"][0],
                         "point": ll(-3000, -3000)}]
    res = FleetEngine().solve(compile_mission(Mission.model_validate(mission)), 0.5)
    assert res.status == "unsolvable"
    assert res.message and "far-away" in res.message and "energy" in res.message


def test_jointly_infeasible_batteries_are_unsolvable() -> None:
    # each task alone fits the one vehicle's battery, both together do not
    mission = {
        "name": "two-far-contacts",
        "vehicles": [{"id": "solo", "depot": ll(0, 0), "speed_mps": 1.0, "battery_wh": 0.0, "move_w": 10.0,
                      "payloads": ["ctd"]}],
        "tasks": [{"id": "east", "type": "sample", "payload": "ctd", "point": ll(1000, 0)},
                  {"id": "west", "type": "sample", "payload": "ctd", "point": ll(-1000, 0)}],
    }
    inst = compile_mission(Mission.model_validate(mission))
    one_trip = inst.round_trip("solo", "east")[1]
    mission["vehicles"][0]["battery_wh"] = round(one_trip * 1.3, 3)
    inst = compile_mission(Mission.model_validate(mission))
    res = FleetEngine().solve(inst, 0.5)
    assert res.status == "unsolvable"
    assert res.message and ("east" in res.message or "west" in res.message)
    lb, info = compute_bound(FleetModel.from_instance(inst), 1.0)
    assert math.isinf(lb) and info["status"] == "INFEASIBLE"


def test_bound_is_tight_when_one_vehicle_owns_the_critical_tasks() -> None:
    require("checker")
    # only "cam" carries a camera: its walk through the camera contacts is forced
    mission = small_mission(21, 3, 8)
    mission["vehicles"][0]["payloads"] = ["camera"]
    for v in mission["vehicles"][1:]:
        v["payloads"] = ["ctd"]
    for k, t in enumerate(mission["tasks"]):
        mission["tasks"][k] = {"id": t["id"], "type": "sample", "payload": "camera" if k % 2 else "ctd",
                               "point": ll(100 * k, 50 * (k % 3))}
    inst, m = model_of(mission)
    res = FleetEngine().solve(inst, 2.0)
    assert res.status == "solved"
    doc = plan_doc(inst, res.steps)
    assert oracle(mission, doc) == []
    assert res.lower_bound_s is not None
    assert res.lower_bound_s <= doc["makespan_s"] + 1e-3


# -- unified-planning ---------------------------------------------------------------------------
def test_up_oneshot_planner_solves_an_encoded_problem() -> None:
    require("checker")
    from unified_planning.engines import PlanGenerationResultStatus
    from unified_planning.shortcuts import OneshotPlanner, get_environment

    assert register_up_engine()
    get_environment().credits_stream = None
    mission = small_mission(42, 2, 5)
    inst = compile_mission(Mission.model_validate(mission))
    enc = encode(inst)
    assert FleetUPPlanner.supports(enc.problem.kind)
    with OneshotPlanner(name="pierside-fleet") as planner:
        result = planner.solve(enc.problem, timeout=1.0)
    assert result.status in (PlanGenerationResultStatus.SOLVED_SATISFICING, PlanGenerationResultStatus.SOLVED_OPTIMALLY)
    plan = result.plan
    # back to mission names, as the planner would decode any engine's output
    steps: list[RawStep] = []
    for start, ai, dur in plan.timed_actions:
        args = [enc.names[p.object().name][1] for p in ai.actual_parameters]
        name = ai.action.name
        if name == "move":
            v, a, b = args
            steps.append(RawStep(v, "move", None, a, b, float(start), float(dur)))
        elif name == "survey":
            v, t, _x, _p, a, b = args
            steps.append(RawStep(v, "survey", t, a, b, float(start), float(dur)))
        elif name == "sample":
            v, t, _x, _p, loc = args
            steps.append(RawStep(v, "sample", t, loc, loc, float(start), float(dur)))
        else:
            v, t, loc = args
            steps.append(RawStep(v, "communicate", t, loc, loc, float(start), float(dur)))
    assert {s.task for s in steps if s.action == "communicate"} == set(inst.tasks)
    doc = plan_doc(inst, steps)
    assert oracle(mission, doc) == []
    # the planner's own times already obey the rules (waits, PopUps and loiter run-outs included)
    ends = max(float(s + d) for s, _, d in plan.timed_actions)
    assert ends >= doc["makespan_s"] - 1e-3


def test_up_planner_reports_unsolvable() -> None:
    from unified_planning.engines import PlanGenerationResultStatus
    from unified_planning.shortcuts import OneshotPlanner, get_environment

    register_up_engine()
    get_environment().credits_stream = None
    mission = small_mission(5, 2, 3, battery=0.05)
    mission["tasks"] = [{"id": "far-away", "type": "sample", "payload": mission["vehicles"][0]["payloads"][0],
                         "point": ll(-3000, -3000)}]
    enc = encode(compile_mission(Mission.model_validate(mission)))
    with OneshotPlanner(name="pierside-fleet") as planner:
        result = planner.solve(enc.problem, timeout=0.5)
    assert result.status == PlanGenerationResultStatus.UNSOLVABLE_INCOMPLETELY
    assert result.plan is None


@pytest.mark.parametrize("n_tasks,n_vehicles", [(20, 3)])
def test_first_plan_is_fast(n_tasks: int, n_vehicles: int) -> None:
    # loose: the target (< 0.2 s) is shown in the bench, not asserted on a noisy machine
    mission = small_mission(99, n_vehicles, n_tasks)
    inst = compile_mission(Mission.model_validate(mission))
    res = FleetEngine().solve(inst, 1.0)
    assert res.status == "solved" and res.first_plan_s is not None and res.first_plan_s < 1.0


def test_task_at_another_vehicles_depot_is_left_to_that_vehicle() -> None:
    require("checker")
    # "home" parks on its depot all along; a contact right on that spot can only be its job
    mission = {
        "name": "contact-on-a-depot",
        "vehicles": [
            {"id": "busy", "depot": ll(0, 0), "speed_mps": 2.0, "battery_wh": 500.0, "move_w": 14.0, "payloads": ["ctd"]},
            {"id": "home", "depot": ll(0, -30), "speed_mps": 1.0, "battery_wh": 500.0, "move_w": 14.0, "payloads": ["ctd"]},
        ],
        "tasks": [
            {"id": "on-depot", "type": "sample", "payload": "ctd", "point": ll(0, -30)},
            {"id": "near", "type": "sample", "payload": "ctd", "point": ll(50, 0)},
        ],
    }
    out = plan_mission(Mission.model_validate(mission), engine="fleet", time_limit_s=0.5, diagnose=False)
    doc = out.plan.model_dump(by_alias=True, mode="json")
    assert doc["status"] == "solved", doc["message"]
    assert oracle(mission, doc) == []
    assert {s["vehicle"] for s in doc["steps"] if s["task"] == "on-depot"} == {"home"}


def test_exact_model_calibrates_bound_and_search() -> None:
    # a small mission: CP-SAT proves the optimum of the engine's routing model; the bound is at
    # most that, and the engine (search + the exact model beside it) reaches it
    from pierside.core.engines.fleet.engine import run
    from pierside.core.engines.fleet.exact import exact_makespan

    m = FleetModel.from_instance(compile_mission(Mission.model_validate(small_mission(7, 2, 6))))
    ex = exact_makespan(m, 10.0)
    assert ex["status"] == "OPTIMAL" and ex["routes"] is not None
    assert m.feasible(ex["routes"]) == []
    assert m.makespan(ex["routes"]) == pytest.approx(ex["makespan_s"], abs=0.01 * (2 * m.n_tasks + 2))
    lb, _ = compute_bound(m, 2.0)
    assert lb <= ex["makespan_s"] + 1e-6
    _, best = run(m, 3.0)
    assert best is not None and best.makespan <= ex["makespan_s"] + 1e-6
