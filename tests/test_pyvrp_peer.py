"""The PyVRP peer: valid plans under the contract's rules, capability and batteries respected."""

from __future__ import annotations

import time

import pytest

from conftest import load_example, small_mission
from pierside.core.engines import pyvrp_peer, registry
from pierside.core.engines.pyvrp_peer import PyVrpEngine
from pierside.core.instance import compile_mission
from pierside.core.planner import plan_mission
from pierside.models.mission import Mission


def test_pyvrp_is_a_registered_engine_with_its_capabilities() -> None:
    info = {e.name: e for e in registry.available()}
    assert info["pyvrp"].available, info["pyvrp"].detail
    assert registry.get("pyvrp").proves_unsolvable is False


def test_pyvrp_plans_pass_the_oracle(oracle) -> None:
    for case in ((3, 2, 6), (11, 3, 9)):
        mission = small_mission(*case)
        doc = plan_mission(Mission.model_validate(mission), engine="pyvrp", time_limit_s=1.5,
                           diagnose=False).plan.model_dump(by_alias=True, mode="json")
        assert doc["status"] == "solved", doc["message"]
        assert oracle(mission, doc) == []
        assert doc["lower_bound_s"] is None or doc["lower_bound_s"] <= doc["makespan_s"] + 1e-3


def test_pyvrp_respects_payloads_and_bisects_the_makespan() -> None:
    doc = load_example("paper-example.json")
    p = plan_mission(Mission.model_validate(doc), engine="pyvrp", time_limit_s=2.0, diagnose=False).plan
    assert p.status == "solved", p.message
    carried = {v["id"]: set(v["payloads"]) for v in doc["vehicles"]}
    need = {t["id"]: t["payload"] for t in doc["tasks"]}
    for s in p.steps:
        if s.action in ("survey", "sample"):
            assert need[s.task] in carried[s.vehicle]
    # the anytime list only ever improves (each bisection step keeps the better makespan)
    ms = [i["makespan_s"] for i in p.improvements]
    assert ms == sorted(ms, reverse=True) and p.makespan_s <= ms[0] + 1e-3


def test_pyvrp_reports_a_task_no_vehicle_can_do() -> None:
    doc = load_example("paper-example.json")
    doc["tasks"].append({"id": "edge", "type": "sample", "payload": "edgetech", "point": doc["tasks"][-1]["point"]})
    res = PyVrpEngine().solve(compile_mission(Mission.model_validate(doc)), 1.0)
    assert res.status == "unsolvable" and res.message and "edge" in res.message


def test_pyvrp_refuses_at_once_what_it_cannot_build_in_its_limit_and_says_why(monkeypatch: pytest.MonkeyPatch) -> None:
    """At 1,000 x 30 PyVRP answered after 21 s on a 10-s limit with no word of why (its matrices
    and first pass are not interruptible). A mission past what it builds in the limit is refused at
    once, naming its size; the plan document carries the words. Here the rate is lowered so a small
    mission is past it (broken once, the guard removed: the peer solved instead)."""
    monkeypatch.setattr(pyvrp_peer, "ENTRIES_PER_S", 1.0)
    inst = compile_mission(Mission.model_validate(small_mission(11, 3, 9)))
    t0 = time.perf_counter()
    res = PyVrpEngine().solve(inst, 1.0)
    assert res.status == "error" and time.perf_counter() - t0 < 1.0, (res.status, res.message)
    assert "too large for the PyVRP peer in 1 s" in res.message and "3 vehicles" in res.message
    plan = plan_mission(Mission.model_validate(small_mission(11, 3, 9)), engine="pyvrp", time_limit_s=1.0,
                        diagnose=False).plan
    assert plan.status == "error" and "too large for the PyVRP peer" in (plan.message or ""), plan.message
