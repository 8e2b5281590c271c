"""Issue 20, item 6 on the IMC stand-in (tests/imc_standin.py): stop answers at once and says what is
not confirmed; a replan after a stop gives the stopped vehicle nothing, never has its held data
collected again, and is switched to only once confirmed; the stopped vehicle is brought home and
delivers what it holds. The same from the console on real DUNE: tests/e2e/test_console_dune.py.
Ports 6141-6149 are this file's."""

from __future__ import annotations

import asyncio

import pytest
from imc_standin import small_mission
from test_imc_safety import Bus, bindings, rig, standin
from waiting import until

from pierside.core.planner import PlanOutcome, plan_mission
from pierside.execution.fleet import FleetOptions
from pierside.execution.fleets import Fleets
from pierside.execution.imc_link import ImcLink
from pierside.execution.manager import ExecutionManager
from pierside.models.execution import EXECUTION_MESSAGES
from pierside.models.mission import Mission
from pierside.models.plan import PlanDocument
from pierside.store.sqlite import SqliteStore

LINK_PORT = 6141


@pytest.fixture(scope="module")
def solved_small() -> tuple[PlanDocument, Mission]:
    mission = small_mission()
    plan = plan_mission(mission, engine="fleet", time_limit_s=2.0, mission_id="m-imc-replan").plan
    assert plan.status == "solved" and {s.vehicle for s in plan.steps} == {"auv-1", "auv-2"}, plan.message
    return plan, mission


class Planning:
    """The planner the app hands the executive, without the solver pool: plan, store the plan."""

    def __init__(self, store: SqliteStore) -> None:
        self.store = store

    async def plan(self, mission: Mission, mission_id: str, engine: str, time_limit_s: float) -> PlanOutcome:
        out = await asyncio.to_thread(plan_mission, mission, engine="fleet", time_limit_s=max(time_limit_s, 2.0),
                                      mission_id=mission_id)
        await asyncio.to_thread(self.store.save_plan, out.plan.model_dump(mode="json", by_alias=True))
        return out

    def ensure_capacity(self, time_limit_s: float) -> None:
        return None


def _manager(tmp_path, link: ImcLink, plan: PlanDocument, mission: Mission) -> tuple[ExecutionManager, Bus]:
    store = SqliteStore(tmp_path / "s.sqlite3")
    store.create_mission(plan.mission_id, mission.model_dump(mode="json", by_alias=True, exclude_none=True))
    store.save_plan(plan.model_dump(mode="json", by_alias=True))
    bus = Bus()
    return ExecutionManager(store=store, publisher=bus, planner=Planning(store), fleets=Fleets(link),
                            propose_on_alert=False), bus


def test_stop_all_answers_at_once_and_says_which_stop_is_not_confirmed(tmp_path, solved_small):
    """auv-a goes silent: stop-all answers before its STOP's deadline (6 s), with auv-2's STOP sent and
    acknowledged meanwhile (all at once, not one after the other) and auv-1 named as not confirmed; the
    execution ends `aborted` once the deadline passed, auv-1 still named. (Broken once, with the STOPs
    sent one after the other: auv-2's STOP waited behind auv-1's and was not acknowledged when the stop
    answered.)"""
    plan, mission = solved_small

    async def go():
        a = standin("auv-a", 0x0101, port=LINK_PORT, mult=2)
        b = standin("auv-b", 0x0102, port=LINK_PORT, mult=2)
        async with rig(a, b, port=LINK_PORT) as link:
            mgr, bus = _manager(tmp_path, link, plan, mission)
            await mgr.startup()
            view = await mgr.start(plan.id, FleetOptions(kind="imc", bindings=bindings()))
            assert await until(lambda: all(link.system_named(n).plan.state == "EXECUTING" for n in ("auv-a", "auv-b")))
            a.silent = True
            answer = await mgr.abort(view.id)
            assert answer.status == "running", "answered before auv-1's STOP deadline, the execution not over"
            assert "not acknowledged yet" in answer.stopping["auv-1"] and "auv-2" not in answer.stopping
            assert [r[0] for r in b.requests] == ["START", "STOP"] and b.state == "READY"
            assert answer.vehicles["auv-1"].status == answer.vehicles["auv-2"].status == "aborted"
            assert sorted(answer.stopped) == ["auv-1", "auv-2"]
            run = mgr.runs[view.id]
            assert await until(lambda: run.status != "running", 15.0)
            final = await mgr.get(view.id)
            assert final.status == "aborted" and "STOP not acknowledged by auv-a" in final.stopping["auv-1"]
            assert "tasks not delivered: ctd-1, ctd-2" in final.message
            kinds = [(m["type"], m.get("kind"), m.get("vehicle")) for m in bus.messages if m["type"] != "state"]
            assert ("vehicle", "vehicle_error", "auv-1") in kinds and kinds[-1][0] == "done"
            assert bus.messages[-1]["tasks_left"] == ["ctd-1", "ctd-2"]
            await mgr.shutdown()
    asyncio.run(go())


def test_replan_after_a_stop_gives_the_stopped_vehicle_nothing_then_it_is_brought_home(tmp_path, solved_small):
    """auv-1 is stopped holding ctd-1: the preview gives it nothing and names ctd-1 left on board; nothing
    is sent until it is confirmed; then only auv-2 gets a plan, in which ctd-1 is not collected again.
    Brought home, auv-1 gets a plan of its own (no maneuver for the hand-over: a Loiter of 0 s would be
    DUNE's "loiter forever"), delivers ctd-1, and the execution ends `done` with both tasks delivered."""
    plan, mission = solved_small

    async def go():
        a = standin("auv-a", 0x0101, port=LINK_PORT + 1, mult=20)
        b = standin("auv-b", 0x0102, port=LINK_PORT + 1, mult=10)
        async with rig(a, b, port=LINK_PORT + 1) as link:
            mgr, bus = _manager(tmp_path, link, plan, mission)
            await mgr.startup()
            view = await mgr.start(plan.id, FleetOptions(kind="imc", bindings=bindings()))
            run = mgr.runs[view.id]
            assert await until(lambda: "ctd-1" in run.fleet.held()["auv-1"], 30.0)
            await mgr.abort(view.id, ["auv-1"])
            _plan, proposal = await mgr.replan_preview(view.id, time_limit_s=2.0)
            assert proposal is not None and proposal["preview"] and proposal["vehicles"] == ["auv-2"]
            gets = {x["vehicle"]: x for x in proposal["assignments"]}
            assert not gets["auv-1"]["takes_work"] and gets["auv-1"]["tasks"] == [] and gets["auv-1"]["steps"] == 0
            assert [x["task"] for x in proposal["left"]] == ["ctd-1"]
            assert "held by auv-1, stopped: bring it home" in proposal["left"][0]["message"]
            new = PlanDocument.model_validate(mgr.store.get_plan(proposal["plan_id"]))
            assert {s.vehicle for s in new.steps} <= {"auv-2"} and all(s.task != "ctd-1" for s in new.steps)
            assert [r[0] for r in b.requests] == ["START"], "a preview sends nothing"
            switched = await mgr.adopt(view.id, proposal["plan_id"])
            assert switched.plan_id == proposal["plan_id"] and switched.proposal is None
            assert [r[0] for r in a.requests] == ["START", "STOP"], "the stopped vehicle got no plan"
            if new.steps:
                assert [r[0] for r in b.requests][-1] == "START" and len(b.specs) == 2
            home = await mgr.bring_home(view.id, "auv-1")
            assert home.vehicles["auv-1"].status == "active" and home.plans[-1].home
            assert home.plan_id == proposal["plan_id"], "the execution's plan stays the one of the others"
            spec = a.specs[-1][1]
            assert [pm.data.msg_name for pm in spec.maneuvers] == ["Goto", "StationKeeping"]
            assert await until(lambda: run.status != "running", 90.0)
            final = await mgr.get(view.id)
            assert final.status == "done", final.message
            assert final.delivered_tasks == ["ctd-1", "ctd-2"]
            assert final.progress.tasks_total == 2 and final.progress.tasks_left == []
            steps_of_ctd1 = [m for m in bus.messages if m["type"] == "event" and m.get("task") == "ctd-1"
                             and m["kind"] == "end"]
            # sampled once, in the first plan; delivered once, on the way home (the hand-over is bookkeeping)
            assert [(m["action"], m["plan_id"]) for m in steps_of_ctd1 if m["action"] != "sample"] == [
                ("communicate", home.plans[-1].plan_id)]
            assert [m["plan_id"] for m in steps_of_ctd1 if m["action"] == "sample"][0] == plan.id
            events = [m for m in bus.messages if m["type"] == "event" and m["kind"] in ("home", "replanned")]
            assert [e["kind"] for e in events] == ["replanned", "home"] and "delivering ctd-1" in events[1]["message"]
            for m in bus.messages:
                assert EXECUTION_MESSAGES.validate_python(m).model_dump(mode="json") == m
            await mgr.shutdown()
    asyncio.run(go())
