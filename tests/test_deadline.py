"""The operator's time limit is the whole answer's: budgets come from one deadline.

No test here measures a duration: fakes record the budgets they were given, or block until
they are told to stop, and the tests check the arithmetic and what comes back marked.
"""

from __future__ import annotations

import threading
import time

import pytest

from conftest import load_example
from pierside.core import planner
from pierside.core.deadline import (
    FINISH_BASE_S,
    MIN_ENGINE_S,
    Deadline,
    engine_budget_s,
    finish_reserve_s,
    process_age_s,
)
from pierside.core.engines import registry
from pierside.core.engines.base import EngineResult
from pierside.core.engines.fleet import bound as fleet_bound
from pierside.core.engines.fleet.engine import FleetEngine
from pierside.core.engines.fleet.model import FleetModel, ModelTimeout
from pierside.core.instance import CompileTimeout, compile_mission
from pierside.models.mission import Mission


def test_engine_budget_is_what_is_left_less_the_finishing_reserve() -> None:
    due = Deadline(time.monotonic() + 1000.0)
    budget = engine_budget_s(due, 200)
    assert budget <= 1000.0 - finish_reserve_s(200)
    assert budget > 1000.0 - finish_reserve_s(200) - 1.0
    assert finish_reserve_s(1000) > finish_reserve_s(10) >= FINISH_BASE_S  # bigger plans take longer to check
    # a deadline already past still gives the engine a moment (it answers "timeout", not a crash)
    assert engine_budget_s(Deadline(time.monotonic() - 5.0), 10) == MIN_ENGINE_S
    assert Deadline(time.monotonic() + 10).earlier(4).at < Deadline(time.monotonic() + 7).at


def test_process_age_counts_this_process_start() -> None:
    # pytest has been running for a while (imports, collection) when this test runs
    assert process_age_s() > 0.0


class _Recorder:
    """An engine that records the limit it was given and finds nothing."""

    name = "recorder"
    description = "test"

    def __init__(self, proves: bool, busy_until: Deadline | None = None) -> None:
        self.proves_unsolvable = proves
        self.limits: list[float] = []
        self.busy_until = busy_until  # searches (in vain) until then, whatever its limit

    def probe(self) -> tuple[bool, str]:
        return True, "test"

    def solve(self, inst, time_limit_s, on_progress=None) -> EngineResult:  # noqa: ANN001
        self.limits.append(time_limit_s)
        while self.busy_until is not None and not self.busy_until.expired():
            time.sleep(0.01)
        return EngineResult("timeout", message="nothing found")


def test_engine_gets_its_budget_from_the_callers_deadline(monkeypatch) -> None:
    rec = _Recorder(proves=True)
    monkeypatch.setattr(registry, "get", lambda name: rec)
    mission = Mission.model_validate(load_example("paper-example.json"))
    due = Deadline.after(3.0)
    # the caller's deadline (a server's request, a CLI's start) wins over a later time limit
    planner.plan_mission(mission, engine="recorder", time_limit_s=100.0, deadline=due, diagnose=False, bound=False)
    assert rec.limits and rec.limits[0] <= 3.0 - finish_reserve_s(len(mission.tasks))


def test_engines_that_cannot_prove_leave_time_for_the_diagnosis(monkeypatch) -> None:
    mission = Mission.model_validate(load_example("paper-example.json"))
    got = {}
    for proves in (True, False):
        rec = _Recorder(proves)
        monkeypatch.setattr(registry, "get", lambda name, rec=rec: rec)
        planner.plan_mission(mission, engine="recorder", time_limit_s=50.0, diagnose=True, bound=False,
                             deadline=Deadline.after(50.0))
        got[proves] = rec.limits[0]
    assert got[False] <= (1.0 - planner.DIAGNOSIS_SHARE) * 50.0 < got[True] - 5.0


def test_a_diagnosis_without_time_left_says_so(monkeypatch) -> None:
    due = Deadline.after(1.0)
    rec = _Recorder(proves=True, busy_until=due)
    monkeypatch.setattr(registry, "get", lambda name: rec)
    monkeypatch.setattr(registry, "auto_engine", lambda: "recorder")
    mission = Mission.model_validate(load_example("paper-example.json"))
    # the engine uses the whole deadline (and fails): the diagnosis is not attempted
    out = planner.plan_mission(mission, engine="recorder", time_limit_s=10.0, bound=False, deadline=due)
    assert out.plan.status == "timeout"
    assert out.plan.diagnosis is not None and "not diagnosed" in out.plan.diagnosis.summary
    assert len(rec.limits) == 1  # no relaxed mission was planned


def test_a_bound_that_does_not_finish_is_cut_and_marked(monkeypatch) -> None:
    stopped = threading.Event()

    def slow_bound(model, time_limit_s=1.0, stop=None, on_bound=None):  # noqa: ANN001
        stop.wait(60.0)  # only the planner's stop ends it
        stopped.set()
        return 0.0, {"status": "UNKNOWN"}

    monkeypatch.setattr(fleet_bound, "compute_bound", slow_bound)
    mission = Mission.model_validate(load_example("paper-example.json"))
    model_lb = fleet_bound.trivial_bound(FleetModel.from_instance(compile_mission(mission)))
    out = planner.plan_mission(mission, engine="fleet", time_limit_s=3.0, diagnose=False)
    assert out.plan.status == "solved"
    assert out.plan.bound_status == "timeout"
    # what was proven by then (the single-task bound) is still a bound
    assert out.plan.lower_bound_s is not None and abs(out.plan.lower_bound_s - model_lb) < 1e-6
    assert stopped.wait(5.0)  # the slow bound was told to stop, not left running


def test_a_bound_that_finishes_is_marked_complete() -> None:
    from ortools.sat.python import cp_model  # noqa: F401  (imported first: seconds on a loaded machine)

    mission = Mission.model_validate(load_example("paper-example.json"))
    out = planner.plan_mission(mission, engine="fleet", time_limit_s=4.0, diagnose=False)
    assert out.plan.status == "solved"
    assert out.plan.bound_status == "complete"
    assert out.plan.lower_bound_s is not None and out.plan.lower_bound_s <= out.plan.makespan_s + 1e-3  # makespan_s is rounded
    assert {"compile_s", "engine_s", "decode_s", "check_s"} <= set(out.plan.timings_s)


def _count_relaxations(monkeypatch) -> list[float]:
    """The budgets of every bound relaxation computed from now on (the real one runs)."""
    calls: list[float] = []
    real = fleet_bound.compute_bound

    def counting(model, time_limit_s=1.0, stop=None, on_bound=None):  # noqa: ANN001
        calls.append(time_limit_s)
        return real(model, time_limit_s, stop, on_bound)

    monkeypatch.setattr(fleet_bound, "compute_bound", counting)
    return calls


def test_fleet_engine_reads_the_planners_bound_job(monkeypatch) -> None:
    calls = _count_relaxations(monkeypatch)
    mission = Mission.model_validate(load_example("paper-example.json"))
    planner.plan_mission(mission, engine="fleet", time_limit_s=3.0, diagnose=False)
    assert len(calls) == 1  # one relaxation per request, not one in the planner and one in the engine
    # the engine alone still computes its own
    FleetEngine().solve(compile_mission(mission), 0.5)
    assert len(calls) == 2


def test_a_model_not_built_by_its_deadline_is_abandoned() -> None:
    inst = compile_mission(Mission.model_validate(load_example("paper-example.json")))
    with pytest.raises(ModelTimeout):
        FleetModel.from_instance(inst, stop_at=time.perf_counter() - 1.0)
    # a deadline still ahead changes nothing
    assert FleetModel.from_instance(inst, stop_at=time.perf_counter() + 600).differences(
        FleetModel.from_instance(inst)) == []


def test_a_mission_not_compiled_by_its_deadline_is_abandoned() -> None:
    mission = Mission.model_validate(load_example("paper-example.json"))
    assert any(t.type == "survey" for t in mission.tasks)
    with pytest.raises(CompileTimeout):
        compile_mission(mission, stop_at=time.perf_counter() - 1.0)


def test_no_time_left_answers_timeout_without_planning(monkeypatch) -> None:
    rec = _Recorder(proves=True)
    monkeypatch.setattr(registry, "get", lambda name: rec)
    mission = Mission.model_validate(load_example("paper-example.json"))
    # the deadline passed while compiling: compiling stops, no engine is started
    out = planner.plan_mission(mission, engine="recorder", time_limit_s=10.0, diagnose=True,
                               deadline=Deadline(time.monotonic() - 1.0))
    assert out.plan.status == "timeout"
    assert out.plan.message is not None and out.plan.message.startswith("no time left to plan")
    assert rec.limits == [] and not out.plan.steps


def test_no_time_left_for_the_model_skips_the_bound_and_the_fleet_engine_says_so(monkeypatch) -> None:
    mission = Mission.model_validate(load_example("paper-example.json"))
    compile_at = planner.compile_mission
    # the deadline passes just after compiling
    monkeypatch.setattr(planner, "compile_mission", lambda m, stop_at=None: compile_at(m))
    late = Deadline(time.monotonic() - 1.0)
    out = planner.plan_mission(mission, engine="fleet", time_limit_s=10.0, diagnose=False, deadline=late)
    assert out.plan.status == "timeout" and out.plan.bound_status == "timeout"
    assert out.plan.message is not None and out.plan.message.startswith("no time left to plan")
    # an engine that needs no fleet model still gets its moment, without the bound
    rec = _Recorder(proves=True)
    monkeypatch.setattr(registry, "get", lambda name: rec)
    out = planner.plan_mission(mission, engine="recorder", time_limit_s=10.0, diagnose=False, deadline=late)
    assert rec.limits == [MIN_ENGINE_S] and out.plan.bound_status == "timeout"


def test_fleet_engine_plans_on_the_bound_jobs_model(monkeypatch) -> None:
    built: list[int] = []
    real = FleetModel.from_instance.__func__

    def counting(cls, inst, stop_at=None):  # noqa: ANN001
        built.append(1)
        return real(cls, inst, stop_at)

    monkeypatch.setattr(FleetModel, "from_instance", classmethod(counting))
    mission = Mission.model_validate(load_example("paper-example.json"))
    out = planner.plan_mission(mission, engine="fleet", time_limit_s=2.0, diagnose=False)
    assert out.plan.status == "solved" and out.plan.check is not None and out.plan.check.valid
    assert len(built) == 1  # built once, for the bound job, and read by the engine


def test_a_short_limit_leaves_the_bound_out(monkeypatch) -> None:
    calls = _count_relaxations(monkeypatch)
    mission = Mission.model_validate(load_example("paper-example.json"))
    # under BOUND_MIN_LEFT_S after the first plan: the relaxation would only slow the answer down
    limit = planner.BOUND_MIN_LEFT_S * 0.9
    out = planner.plan_mission(mission, engine="fleet", time_limit_s=limit, diagnose=False)
    assert out.plan.status == "solved" and out.plan.bound_status == "timeout"
    assert calls == []
    assert out.plan.lower_bound_s is not None  # the trivial bound, proven without the relaxation
