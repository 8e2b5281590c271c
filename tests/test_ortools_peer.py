"""The OR-Tools routing peer: its plans obey the contract (by the contract's own oracle), it keeps
to the time limit, it never beats the fleet engine's lower bound, and impossible missions are
answered, not raised."""

from __future__ import annotations

import time

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from requirements import require

from conftest import ll, small_mission
from conftest import oracle_check as oracle
from pierside.core.engines.fleet.bound import lower_bound
from pierside.core.engines.fleet.model import FleetModel
from pierside.core.engines.ortools_peer import OrToolsEngine
from pierside.core.instance import compile_mission
from pierside.core.planner import plan_mission
from pierside.models.mission import Mission


@settings(max_examples=4, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.tuples(st.integers(0, 10**6), st.integers(2, 4), st.integers(3, 15)))
def test_peer_plans_pass_the_oracle_and_respect_the_bound(case: tuple[int, int, int]) -> None:
    require("checker")
    mission = small_mission(*case)
    t = time.perf_counter()
    out = plan_mission(Mission.model_validate(mission), engine="ortools", time_limit_s=1.0, diagnose=False)
    assert time.perf_counter() - t < 1.0 + 6.0  # loosely: the limit, plus bound and checks on a busy machine
    doc = out.plan.model_dump(by_alias=True, mode="json")
    assert doc["status"] == "solved", doc["message"]
    assert oracle(mission, doc) == []
    inst = compile_mission(Mission.model_validate(mission))
    assert lower_bound(FleetModel.from_instance(inst), 0.5) <= doc["makespan_s"] + 1e-3  # makespan_s is rounded to ms


def test_peer_respects_time_limit_and_reports_progress() -> None:
    inst = compile_mission(Mission.model_validate(small_mission(8, 3, 15)))
    seen: list[float] = []
    t = time.perf_counter()
    res = OrToolsEngine().solve(inst, 1.0, lambda imp: seen.append(imp.makespan_s))
    assert time.perf_counter() - t < 1.0 + 5.0
    assert res.status == "solved"
    assert res.first_plan_s is not None and seen and seen == sorted(seen, reverse=True)
    ok, why = OrToolsEngine().probe()
    assert ok and "OR-Tools" in why


def test_peer_unsolvable_payload() -> None:
    mission = small_mission(3, 2, 3)
    for v in mission["vehicles"]:
        v["payloads"] = ["ctd"]
    mission["tasks"] = [{"id": "needs-camera", "type": "sample", "payload": "camera", "point": ll(100, 100)}]
    res = OrToolsEngine().solve(compile_mission(Mission.model_validate(mission)), 0.5)
    assert res.status == "unsolvable" and res.message and "needs-camera" in res.message


def test_peer_jointly_infeasible_is_an_answer_not_an_exception() -> None:
    mission = {
        "name": "two-far-contacts",
        "vehicles": [{"id": "solo", "depot": ll(0, 0), "speed_mps": 1.0, "battery_wh": 10.0, "move_w": 10.0,
                      "payloads": ["ctd"]}],
        "tasks": [{"id": "east", "type": "sample", "payload": "ctd", "point": ll(1000, 0)},
                  {"id": "west", "type": "sample", "payload": "ctd", "point": ll(-1000, 0)}],
    }
    inst = compile_mission(Mission.model_validate(mission))
    mission["vehicles"][0]["battery_wh"] = round(inst.round_trip("solo", "east")[1] * 1.3, 3)
    res = OrToolsEngine().solve(compile_mission(Mission.model_validate(mission)), 0.5)
    assert res.status in ("unsolvable", "timeout")
    assert res.message and ("east" in res.message or "west" in res.message or "no solution" in res.message)


def test_peer_no_tasks() -> None:
    mission = small_mission(1, 2, 3)
    mission["tasks"] = []
    res = OrToolsEngine().solve(compile_mission(Mission.model_validate(mission)), 0.5)
    assert res.status == "solved" and res.steps == []
