"""The executive with its parts handed in: a fleet it does not know, a store that fails, a planner and a
publisher of the test's own. No HTTP here; see test_execution_api for the routes."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

from conftest import mixed_mission
from pierside.core.planner import PlanOutcome, plan_mission
from pierside.execution.fleet import FleetOptions
from pierside.execution.fleets import Fleets
from pierside.execution.manager import ExecutionManager, UnknownVehicle
from pierside.execution.simulator import FleetSimulator
from pierside.models.execution import EXECUTION_MESSAGES, ExecutionView
from pierside.models.mission import Mission
from pierside.store.sqlite import SqliteStore


@pytest.fixture(scope="module")
def solved() -> tuple[Any, Mission]:
    mission = Mission.model_validate(mixed_mission())
    plan = plan_mission(mission, engine="fleet", time_limit_s=3.0, mission_id="m-mixed").plan
    assert plan.status == "solved", plan.message
    return plan, mission


class Bus:
    def __init__(self) -> None:
        self.messages: list[dict[str, Any]] = []

    def publish(self, topic: str, message: dict[str, Any]) -> None:
        self.messages.append(message)


class NoPlanner:
    async def plan(self, mission, mission_id, engine, time_limit_s) -> PlanOutcome:
        raise AssertionError("not asked to plan in these tests")

    def ensure_capacity(self, time_limit_s: float) -> None:
        raise RuntimeError("busy")  # proposals on alerts are skipped


class Reporting(FleetSimulator):
    """A fleet the executive has never heard of: the simulator, with a link that speaks and then fails."""

    kind = "imc"
    fail_at_s = 300.0

    def drain_notices(self) -> list[dict[str, Any]]:
        if getattr(self, "_said", False) or self.t < 100:
            return []
        self._said = True
        return [{"kind": "contact_lost", "vehicle": "noptilus-1", "system": "lauv-x", "message": "no message for 10 s",
                 "t_s": self.t}]

    @property
    def failure(self) -> str | None:
        return "noptilus-1: Attitude: no valid altitude measurements" if self.t >= self.fail_at_s else None


class ReportingFleets(Fleets):
    def kinds(self):
        return {"sim", "imc"}

    def create(self, plan, mission, options):
        return Reporting(plan, mission, sea="calm", seed=options.seed)


def _manager(tmp_path, fleets=None, store=None) -> tuple[ExecutionManager, Bus, SqliteStore]:
    store = store or SqliteStore(tmp_path / "s.sqlite3")
    bus = Bus()
    return ExecutionManager(store=store, publisher=bus, planner=NoPlanner(), fleets=fleets or Fleets()), bus, store


def _save(store, plan, mission) -> None:
    store.create_mission(plan.mission_id, mission.model_dump(mode="json", by_alias=True, exclude_none=True))
    store.save_plan(plan.model_dump(mode="json", by_alias=True))


async def _until(pred, timeout_s: float = 60.0) -> None:
    t = 0.0
    while not pred():
        await asyncio.sleep(0.05)
        t += 0.05
        assert t < timeout_s, "timed out"


def test_a_fleet_that_reports_a_failure_fails_the_execution(tmp_path, solved):
    plan, mission = solved

    async def go() -> None:
        mgr, bus, store = _manager(tmp_path, ReportingFleets())
        _save(store, plan, mission)
        await mgr.startup()
        view = await mgr.start(plan.id, FleetOptions(kind="imc", time_scale=2000, bindings={"noptilus-1": "lauv-x"}))
        assert view.fleet == "imc" and view.bindings == {"noptilus-1": "lauv-x"}
        await _until(lambda: mgr.runs[view.id].status != "running")
        final = await mgr.get(view.id)
        assert final.status == "failed" and "altitude" in final.message
        await mgr.shutdown()
        kinds = [m["type"] for m in bus.messages]
        assert kinds[-1] == "done" and bus.messages[-1]["status"] == "failed"
        notices = [m for m in bus.messages if m["type"] == "vehicle"]
        assert [n["kind"] for n in notices] == ["contact_lost"] and notices[0]["system"] == "lauv-x"
        for m in bus.messages:  # every message is one of the union, as published
            assert EXECUTION_MESSAGES.validate_python(m).model_dump(mode="json") == m
        stored = store.list_events(view.id)
        assert [s["type"] for s in stored] == [m["type"] for m in bus.messages if m["type"] != "state"]
        assert store.get_execution(view.id).status == "failed"
        store.close()

    asyncio.run(go())


class FlakyStore(SqliteStore):
    """Refuses its first writes, as a database that went away for a moment."""

    refusals = 3

    def save_execution(self, rec, events=None):
        if self.refusals > 0:
            self.refusals -= 1
            raise OSError("database is not answering")
        return super().save_execution(rec, events)


def test_a_failing_store_write_is_retried_and_never_stops_the_execution(tmp_path, solved):
    plan, mission = solved

    async def go() -> None:
        store = FlakyStore(tmp_path / "f.sqlite3")
        _save(store, plan, mission)
        store.refusals = 3
        mgr, bus, _ = _manager(tmp_path, store=store)
        await mgr.startup()
        view = await mgr.start(plan.id, FleetOptions(time_scale=3000, sea="calm"))
        run = mgr.runs[view.id]
        await _until(lambda: run.status != "running")
        assert run.status == "done"
        assert await run.writer.flush(30)
        assert run.writer.failures == 3
        stored = store.list_events(view.id)
        published = [m for m in bus.messages if m["type"] != "state"]
        assert [s["seq"] for s in stored] == [m["seq"] for m in published] == list(range(1, len(published) + 1))
        assert store.get_execution(view.id).status == "done"
        await mgr.shutdown()
        store.close()

    asyncio.run(go())


def test_abort_some_vehicles_then_all(tmp_path, solved):
    plan, mission = solved

    async def go() -> None:
        mgr, bus, store = _manager(tmp_path)
        _save(store, plan, mission)
        await mgr.startup()
        view = await mgr.start(plan.id, FleetOptions(time_scale=50))
        vehicles = sorted(view.vehicles)
        await _until(lambda: mgr.runs[view.id].fleet.t > 60)
        with pytest.raises(UnknownVehicle) as e:
            await mgr.abort(view.id, [vehicles[0], "nobody"])
        assert e.value.index == 1
        some = await mgr.abort(view.id, [vehicles[0]])
        assert some.status == "running"
        assert some.vehicles[vehicles[0]].status == "aborted"
        assert all(some.vehicles[v].status != "aborted" for v in vehicles[1:])
        t = some.sim_time_s
        await _until(lambda: mgr.runs[view.id].fleet.t > t + 20)
        later = await mgr.get(view.id)
        assert later.vehicles[vehicles[0]].position == some.vehicles[vehicles[0]].position  # it holds
        everything = await mgr.abort(view.id)
        assert everything.status == "aborted"
        await mgr.shutdown()
        store.close()

    asyncio.run(go())


def test_learnt_factors_are_kept_not_recomputed(tmp_path, solved):
    plan, mission = solved

    async def go() -> None:
        mgr, bus, store = _manager(tmp_path)
        _save(store, plan, mission)
        await mgr.startup()
        before = mgr.evaluate(plan, mission, runs=1)["learnt_factors"]
        assert before["move"]["samples"] == 0

        def no_history():
            raise AssertionError("the whole history was read again")

        store.execution_ratios = no_history  # type: ignore[method-assign]
        store.list_executions = no_history  # type: ignore[method-assign]
        view = await mgr.start(plan.id, FleetOptions(time_scale=4000, sea="rough"))
        await _until(lambda: mgr.runs[view.id].status != "running")
        after = mgr.evaluate(plan, mission, runs=1)["learnt_factors"]
        moves = sum(1 for s in plan.steps if s.action == "move" and s.duration_s >= 1.0)
        assert after["move"]["samples"] == moves and after["move"]["source"] == "learnt"
        await mgr.shutdown()
        # a new executive reads them back once from the store
        del store.execution_ratios, store.list_executions
        again, _, _ = _manager(tmp_path, store=store)
        await again.startup()
        assert again.learner.factors() == after
        await again.shutdown()
        store.close()

    asyncio.run(go())


def test_views_are_complete_and_closed():
    # the view names every field the executive fills; nothing unknown gets through
    with pytest.raises(ValueError):
        ExecutionView.model_validate({"id": "x", "plan_id": "p", "original_plan_id": "p", "status": "running",
                                      "sim_time_s": 0, "created_at": "t", "updated_at": "t", "warp": 1})
    with pytest.raises(ValueError):
        ExecutionView.model_validate({"id": "x", "plan_id": "p", "original_plan_id": "p", "status": "paused",
                                      "sim_time_s": 0, "created_at": "t", "updated_at": "t"})
