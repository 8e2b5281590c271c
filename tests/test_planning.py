"""End to end through the planning core: missions in, checked plans (or diagnoses) out."""

from __future__ import annotations

import copy

import pytest

from conftest import load_example, random_mission
from pierside.core.checker import check_plan
from pierside.core.planner import plan_mission
from pierside.models.mission import Mission

ENGINES = ["lpg", "auto"]


def plan(doc, engine="auto", limit=None, **kw):
    # LPG-TD keeps the shortest of the plans it finds in its time: give it room on a loaded machine
    limit = limit if limit is not None else (6.0 if engine == "lpg" else 3.0)
    return plan_mission(Mission.model_validate(doc), engine=engine, time_limit_s=limit, mission_id="m-test", **kw).plan


def doer(p, task):
    return {s.vehicle for s in p.steps if s.task == task and s.action in ("survey", "sample")}


@pytest.mark.parametrize("engine", ENGINES)
def test_paper_example_assigns_as_the_paper_says(engine, oracle):
    doc = load_example("paper-example.json")
    p = plan(doc, engine)
    assert p.status == "solved", p.message
    assert doer(p, "multibeam-area") == {"auv-1"}
    assert doer(p, "camera-point") == {"auv-2"}
    assert doer(p, "sidescan-area") == {"auv-2"}  # quicker: auv-1 is busy with the multibeam area
    assert oracle(doc, p.model_dump(mode="json", by_alias=True)) == []


@pytest.mark.parametrize("engine", ENGINES)
def test_paper_example_sidescan_goes_to_auv1_when_auv2_lacks_energy(engine, oracle):
    doc = load_example("paper-example-auv2-low.json")
    p = plan(doc, engine)
    assert p.status == "solved", p.message
    assert doer(p, "sidescan-area") == {"auv-1"}
    assert doer(p, "camera-point") == {"auv-2"}
    assert oracle(doc, p.model_dump(mode="json", by_alias=True)) == []


@pytest.mark.parametrize("engine", ENGINES)
def test_paper_example_no_plan_when_neither_has_the_energy(engine):
    p = plan(load_example("paper-example-both-low.json"), engine, limit=2.0)
    assert p.status in ("unsolvable", "timeout")
    assert p.steps == []
    assert p.diagnosis is not None
    assert p.diagnosis.infeasible_tasks == ["sidescan-area"]
    assert "sidescan-area" in p.diagnosis.summary
    kinds = {(r.kind, r.task or r.vehicle) for r in p.diagnosis.relaxations if r.verified}
    assert ("drop_task", "sidescan-area") in kinds
    assert any(k == "raise_battery" for k, _ in kinds)


@pytest.mark.parametrize("seed, n_tasks, n_vehicles", [(1, 5, 2), (2, 9, 2), (3, 14, 3), (4, 20, 3)])
def test_lpg_plans_random_missions_validly(seed, n_tasks, n_vehicles, oracle):
    doc = random_mission(n_tasks, n_vehicles, seed)
    p = plan(doc, "lpg")
    assert p.status == "solved", p.message
    assert p.check is not None and p.check.valid
    assert oracle(doc, p.model_dump(mode="json", by_alias=True)) == []
    assert {s.task for s in p.steps if s.action == "communicate"} == {t["id"] for t in doc["tasks"]}
    assert p.makespan_s == pytest.approx(max(s.start_s + s.duration_s for s in p.steps), abs=1e-3)
    assert p.lower_bound_s is None or p.lower_bound_s <= p.makespan_s + 1e-6


def test_missing_payload_is_diagnosed_before_search():
    doc = load_example("paper-example.json")
    doc["tasks"].append({"id": "edge-area", "type": "survey", "payload": "edgetech",
                         "area": copy.deepcopy(doc["tasks"][0]["area"])})
    p = plan(doc, "lpg")
    assert p.status == "unsolvable"
    assert p.solve_time_s < 2.0  # no search was run
    issue = p.diagnosis.issues[0]
    assert issue.kind == "no_vehicle_with_payload" and issue.task == "edge-area"
    assert p.diagnosis.infeasible_tasks == ["edge-area"]
    kinds = {(r.kind, r.payload) for r in p.diagnosis.relaxations if r.task == "edge-area"}
    assert ("drop_task", None) in kinds
    assert ("change_payload", "sidescan") in kinds


def test_out_of_reach_task_is_diagnosed_with_the_energy_figures():
    doc = load_example("paper-example.json")
    doc["tasks"].append({"id": "far-contact", "type": "sample", "payload": "camera", "point": [-7.3, 42.0]})
    p = plan(doc)
    assert p.status == "unsolvable"
    issue = next(i for i in p.diagnosis.issues if i.task == "far-contact")
    assert issue.kind == "not_enough_energy" and issue.vehicle == "auv-2"
    assert issue.need_wh > issue.have_wh == 700
    raise_it = next(r for r in p.diagnosis.relaxations if r.kind == "raise_battery")
    assert raise_it.vehicle == "auv-2" and raise_it.battery_wh >= issue.need_wh
    # the suggested battery is enough: applying it makes the task feasible on its own
    doc["vehicles"][1]["battery_wh"] = raise_it.battery_wh
    doc["tasks"] = [t for t in doc["tasks"] if t["id"] == "far-contact"]
    assert plan(doc).status == "solved"


def test_battery_too_small_for_everything():
    doc = load_example("paper-example.json")
    for v in doc["vehicles"]:
        v["battery_wh"] = 0.5
    p = plan(doc)
    assert p.status == "unsolvable"
    assert set(p.diagnosis.infeasible_tasks) == {"multibeam-area", "sidescan-area", "camera-point"}
    assert all(i.kind == "not_enough_energy" for i in p.diagnosis.issues)


def test_unavailable_vehicle_is_left_out_and_offered_back():
    doc = load_example("paper-example.json")
    doc["vehicles"][0]["available"] = False
    p = plan(doc)
    assert p.status == "unsolvable"
    assert any(r.kind == "enable_vehicle" and r.vehicle == "auv-1" for r in p.diagnosis.relaxations)
    doc["tasks"] = [t for t in doc["tasks"] if t["payload"] != "multibeam"]
    p = plan(doc)
    assert p.status == "solved"
    assert {s.vehicle for s in p.steps} == {"auv-2"}


def test_empty_mission_is_a_trivial_plan():
    doc = load_example("paper-example.json")
    doc["tasks"] = []
    p = plan(doc)
    assert p.status == "solved" and p.steps == [] and p.makespan_s == 0


def test_every_solved_plan_is_checked_and_invalid_ones_never_pass(monkeypatch):
    """An engine that returns a broken plan gets an error, not a solved plan."""
    from pierside.core.engines import lpg

    real = lpg.parse_plan_text

    def drop_communicates(text, enc):
        return [s for s in real(text, enc) if s.action != "communicate"]

    monkeypatch.setattr(lpg, "parse_plan_text", drop_communicates)
    p = plan(load_example("paper-example.json"), "lpg", limit=2.0, diagnose=False)
    assert p.status == "error"
    assert "no data delivered" in p.message
    assert p.steps == []


def test_checker_agrees_with_the_contract_oracle_on_broken_plans(oracle):
    doc = load_example("paper-example.json")
    good = plan(doc, "lpg", limit=2.0)
    assert good.status == "solved"
    mission = Mission.model_validate(doc)

    def broken(fn):
        d = good.model_dump(mode="json", by_alias=True)
        fn(d)
        return d

    def first(d, action):
        return next(s for s in d["steps"] if s["action"] == action)

    cases = {
        "shorter move": lambda d: first(d, "move").update(duration_s=first(d, "move")["duration_s"] * 0.5),
        "survey path cut": lambda d: first(d, "survey").update(path=first(d, "survey")["path"][:3]),
        "overlapping actions": lambda d: first(d, "sample").update(start_s=0.0),
        "communicate elsewhere": lambda d: first(d, "communicate").update(**{"from": "camera-point-point",
                                                                           "to": "camera-point-point"}),
        "wrong makespan": lambda d: d.update(makespan_s=d["makespan_s"] + 100),
    }
    for name, fn in cases.items():
        d = broken(fn)
        ours = check_plan(mission, type(good).model_validate(d))
        theirs = oracle(doc, d)
        assert ours.valid == (theirs == []), (name, ours.problems, theirs)
    low = copy.deepcopy(doc)
    low["vehicles"][0]["battery_wh"] = 1.0
    d = good.model_dump(mode="json", by_alias=True)
    assert not check_plan(Mission.model_validate(low), good).valid
    assert oracle(low, d) != []


@pytest.mark.parametrize("engine", ENGINES)
def test_data_held_on_board_is_carried_home_by_its_holder(engine, oracle):
    """Replanning hands held data over in the contract's own terms: a task pinned to its holder."""
    doc = load_example("paper-example.json")
    holder_pos = [-8.7015, 41.1851]  # auv-1 is out at sea with the camera point's data on board
    doc["vehicles"][0]["position"] = holder_pos
    doc["vehicles"][0]["payloads"].append("camera")
    doc["tasks"][2] = {"id": "camera-point", "type": "sample", "payload": "camera", "point": holder_pos,
                       "duration_s": 0.001, "held_by": "auv-1"}
    p = plan(doc, engine)
    assert p.status == "solved", p.message
    assert doer(p, "camera-point") == {"auv-1"}
    comm = [s for s in p.steps if s.action == "communicate" and s.task == "camera-point"]
    assert [s.vehicle for s in comm] == ["auv-1"] and comm[0].from_ == "auv-1-depot"
    assert oracle(doc, p.model_dump(mode="json", by_alias=True)) == []
    # the checker refuses a plan in which another vehicle takes the held data
    bad = p.model_dump(mode="json", by_alias=True)
    for s in bad["steps"]:
        if s["task"] == "camera-point":
            s["vehicle"] = "auv-2"
    assert not check_plan(Mission.model_validate(doc), type(p).model_validate(bad)).valid


def test_held_by_must_name_a_vehicle():
    doc = load_example("paper-example.json")
    doc["tasks"][2]["held_by"] = "auv-9"
    with pytest.raises(ValueError, match="held_by"):
        Mission.model_validate(doc)


@pytest.mark.parametrize("engine", ["lpg", "fleet"])
def test_two_vehicles_never_share_a_place_at_once(engine, oracle):
    """Two contacts on one spot, each needing the other vehicle's payload: one waits for the other."""
    doc = load_example("paper-example.json")
    spot = [-8.7022, 41.1848]
    doc["tasks"] = [
        {"id": "look", "type": "sample", "payload": "camera", "point": spot},
        {"id": "sound", "type": "sample", "payload": "multibeam", "point": [spot[0] + 0.000002, spot[1]]},
    ]
    p = plan(doc, engine)
    assert p.status == "solved", p.message
    at_spot = sorted((s.start_s, s.end_s, s.vehicle) for s in p.steps if s.action == "sample")
    assert {v for *_, v in at_spot} == {"auv-1", "auv-2"}
    # the second vehicle arrives only after the first has left the spot
    first, second = at_spot[0][2], at_spot[1][2]
    left = min(s.start_s for s in p.steps if s.vehicle == first and s.action == "move" and s.start_s >= at_spot[0][1])
    came = max(s.end_s for s in p.steps if s.vehicle == second and s.action == "move" and s.end_s <= at_spot[1][0] + 1e-6)
    assert came >= left - 1e-3, (left, came)
    assert oracle(doc, p.model_dump(mode="json", by_alias=True)) == []


def test_checker_and_oracle_both_catch_a_collision(oracle):
    doc = load_example("paper-example.json")
    spot = [-8.7022, 41.1848]
    doc["tasks"] = [
        {"id": "look", "type": "sample", "payload": "camera", "point": spot},
        {"id": "sound", "type": "sample", "payload": "multibeam", "point": spot},
    ]
    p = plan(doc, "fleet")
    assert p.status == "solved"
    # start both vehicles' plans at t = 0 in lock-step: both are at the spot together
    d = p.model_dump(mode="json", by_alias=True)
    t = 0.0
    for v in ("auv-1", "auv-2"):
        t = 0.0
        for s in sorted((s for s in d["steps"] if s["vehicle"] == v), key=lambda s: s["start_s"]):
            s["start_s"] = t
            t += s["duration_s"]
    d["makespan_s"] = max(s["start_s"] + s["duration_s"] for s in d["steps"])
    broken = type(p).model_validate(d)
    ours = check_plan(Mission.model_validate(doc), broken)
    assert any("collision" in x for x in ours.problems)
    assert any("collision" in x for x in oracle(doc, d))
