"""The simulated sea and fleet: kinematics, determinism, drift by sea state, Table I, robustness."""

from __future__ import annotations

import math

import pytest

from conftest import mixed_mission
from pierside.core.geo import distance_m
from pierside.core.planner import plan_mission
from pierside.execution import robustness
from pierside.execution.sea import Sea
from pierside.execution.simulator import FleetSimulator, discrepancy_table
from pierside.models.mission import Mission
from pierside.models.plan import PlanDocument, PlanStep
from pierside.store.base import ExecutionRecord
from pierside.store.sqlite import SqliteStore


def _actual(sim: FleetSimulator) -> list[tuple]:
    return [(k, r.status, r.actual_start_s, r.actual_end_s) for k, r in sorted(sim.records.items())]


# -- the sea ----------------------------------------------------------------------------------
def test_sea_is_deterministic_smooth_and_scaled():
    a, b = Sea("realistic", 7), Sea("realistic", 7)
    pts = [(x, y) for x in range(-2000, 2001, 500) for y in range(-2000, 2001, 500)]
    assert [a.current(x, y, 1234.0) for x, y in pts] == [b.current(x, y, 1234.0) for x, y in pts]
    assert [a.depth(x, y) for x, y in pts] == [b.depth(x, y) for x, y in pts]
    assert [a.current(x, y, 0) for x, y in pts] != [Sea("realistic", 8).current(x, y, 0) for x, y in pts]
    # a field: it varies in space, smoothly (10 m apart differ by far less than across the area)
    speeds = [math.hypot(*a.current(x, y, 0.0)) for x, y in pts]
    assert max(speeds) - min(speeds) > 0.01
    for x, y in pts:
        c1, c2 = a.current(x, y, 0.0), a.current(x + 10.0, y, 0.0)
        assert math.dist(c1, c2) < 0.01
    # sea states scale one and the same field
    calm = [math.hypot(*Sea("calm", 7).current(x, y, 0)) for x, y in pts]
    rough = [math.hypot(*Sea("rough", 7).current(x, y, 0)) for x, y in pts]
    assert sum(calm) < sum(speeds) < sum(rough)
    # bathymetry: never too shallow, deeper offshore on average, bumpy
    depths = [a.depth(x, y) for x, y in pts]
    assert min(depths) >= 3.0
    near = sum(a.depth(x, y) for x, y in pts if math.hypot(x, y) < 800) / sum(1 for x, y in pts if math.hypot(x, y) < 800)
    far = sum(a.depth(x, y) for x, y in pts if math.hypot(x, y) > 2500) / sum(1 for x, y in pts if math.hypot(x, y) > 2500)
    assert far > near
    # the vectorised field is the same field
    import numpy as np

    xs, ys = np.array([p[0] for p in pts], float), np.array([p[1] for p in pts], float)
    u, v = a.current_grid(xs, ys, 99.0)
    for i, (x, y) in enumerate(pts):
        assert (u[i], v[i]) == pytest.approx(a.current(x, y, 99.0))
    with pytest.raises(ValueError):
        Sea("stormy", 1)


class _ConstantSea(Sea):
    def __init__(self, cu: float, cv: float) -> None:
        super().__init__("calm", 0)
        self._c = (cu, cv)

    def current(self, x, y, t):  # noqa: D401
        return self._c

    def gust(self, rng):
        return (0.0, 0.0)


def _one_move(bearing_deg: float, dist_m: float = 1000.0) -> tuple[PlanDocument, Mission]:
    depot = (-8.7040, 41.1860)
    frame_lat = math.radians(depot[1])
    dx, dy = dist_m * math.sin(math.radians(bearing_deg)), dist_m * math.cos(math.radians(bearing_deg))
    to = (depot[0] + dx / (111_320.0 * math.cos(frame_lat)), depot[1] + dy / 111_132.0)
    mission = Mission.model_validate({"name": "one-move", "vehicles": [
        {"id": "v1", "depot": list(depot), "speed_mps": 1.0, "battery_wh": 700, "payloads": ["ctd"]}],
        "tasks": []})
    d = distance_m(depot, to)
    step = PlanStep(vehicle="v1", action="move", **{"from": "v1-depot"}, to="p", start_s=0.0, duration_s=d,
                    energy_wh=14 * d / 3600, path=[depot, to])
    plan = PlanDocument(id="p-one", mission_id="m-one", status="solved", engine="hand", makespan_s=d,
                        solve_time_s=0, locations={"v1-depot": depot, "p": to}, steps=[step])
    return plan, mission


@pytest.mark.parametrize(("bearing", "ground"), [(0.0, math.sqrt(1 - 0.3**2)), (90.0, 1.3), (270.0, 0.7)])
def test_ground_velocity_is_heading_times_speed_plus_current(bearing, ground):
    plan, mission = _one_move(bearing)
    sea = _ConstantSea(0.3, 0.0)  # 0.3 m/s towards the east
    sim = FleetSimulator(plan, mission, sea=sea, seed=1, dt=1.0)
    for _ in range(30):
        sim.step()
    v = sim.vehicles["v1"]
    # water-relative speed is the cruise speed: the heading crabs into the current
    hx, hy = math.sin(v.heading), math.cos(v.heading)
    assert math.hypot(hx * 1.0 + 0.3, hy * 1.0) == pytest.approx(ground, rel=1e-6)
    assert v.ground_speed == pytest.approx(ground, rel=1e-6)
    sim.run()
    rec = sim.records[(0, 0)]
    d = plan.steps[0].duration_s  # = distance at 1 m/s
    dive = 3.0 / sea.p.descent_mps
    assert rec.actual_duration_s == pytest.approx(dive + d / ground, rel=1e-3)
    assert distance_m(sim.lonlat("v1"), plan.steps[0].path[-1]) < 0.5


def test_deterministic_by_seed(solved):
    plan, mission = solved
    a = FleetSimulator(plan, mission, sea="realistic", seed=5)
    b = FleetSimulator(plan, mission, sea="realistic", seed=5)
    c = FleetSimulator(plan, mission, sea="realistic", seed=6)
    for s in (a, b, c):
        s.run()
    assert _actual(a) == _actual(b)
    assert a.vehicle_views() == b.vehicle_views()
    assert _actual(a) != _actual(c)
    # the step size only changes how often the current is sampled
    d = FleetSimulator(plan, mission, sea="realistic", seed=5, dt=5.0)
    d.run()
    assert d.actual_makespan() == pytest.approx(a.actual_makespan(), rel=0.01)


def test_execution_completes_the_plan(solved):
    plan, mission = solved
    sim = FleetSimulator(plan, mission, sea="realistic", seed=2)
    sim.run()
    assert sim.done
    assert all(r.status == "done" for r in sim.records.values())
    assert sim.delivered() == {t.id for t in mission.tasks}
    assert sim.actual_makespan() > plan.makespan_s  # the sea slows the fleet down
    for v in mission.vehicles:
        view = sim.vehicle_views()[v.id]
        assert view["status"] == "done" and view["action"] is None
        planned_wh = sum(s.energy_wh for s in plan.steps if s.vehicle == v.id)
        used = v.battery_wh - view["battery_wh"]
        assert used >= 0.95 * planned_wh
        if planned_wh > 0:  # back home, at the surface, after the last communicate
            assert distance_m(view["position"], v.depot) < 1.0
            assert view["depth_m"] == 0.0
    # events: a start and an end per step, in time order, with planned and actual times
    evs = sim.drain_events()
    assert sum(e["kind"] == "start" for e in evs) == len(plan.steps)
    assert sum(e["kind"] == "end" for e in evs) == len(plan.steps)
    assert [e["actual_s"] for e in evs if e["vehicle"] == evs[0]["vehicle"]] == sorted(
        e["actual_s"] for e in evs if e["vehicle"] == evs[0]["vehicle"])
    for e in evs:
        if e["kind"] == "end":
            s = plan.steps[e["step"]]
            assert e["planned_duration_s"] == pytest.approx(s.duration_s, abs=1e-3)
            assert e["delta_s"] == pytest.approx(e["actual_duration_s"] - s.duration_s, abs=2e-3)
            assert e["planned_start_s"] == pytest.approx(s.start_s, abs=1e-3)


def test_calm_vs_rough_drift(solved):
    plan, mission = solved

    def drift(sea: str) -> tuple[float, float]:
        total, span = 0.0, 0.0
        for seed in (1, 2, 3):
            sim = FleetSimulator(plan, mission, sea=sea, seed=seed)
            sim.run()
            total += sum(abs(r.actual_duration_s - r.planned_duration_s) for r in sim.records.values()
                         if r.action in ("move", "survey"))
            span += sim.actual_makespan()
        return total, span

    calm, rough = drift("calm"), drift("rough")
    assert rough[0] > 2 * calm[0]
    assert rough[1] > calm[1]


def test_table_one_shape(solved):
    """Surveys drift by minutes, moves by tens of seconds either way (currents; their PopUps are
    planned now), samples by seconds (their loiter run-out is planned), communicates hardly."""
    plan, mission = solved
    recs = []
    for seed in range(1, 6):
        sim = FleetSimulator(plan, mission, sea="realistic", seed=seed)
        sim.run()
        recs += list(sim.records.values())
        table = sim.discrepancy()
        vehicles_with_steps = {s.vehicle for s in plan.steps}
        assert {r["vehicle"] for r in table} == vehicles_with_steps
        for row in table:
            n = sum(1 for s in plan.steps if s.vehicle == row["vehicle"] and s.action == row["action"])
            assert row["count"] == n
            assert row["std_s"] >= 0
    by_action: dict[str, list[float]] = {}
    for r in recs:
        by_action.setdefault(r.action, []).append(r.actual_duration_s - r.planned_duration_s)
    mean = {a: sum(xs) / len(xs) for a, xs in by_action.items()}
    assert set(mean) == {"move", "survey", "sample", "communicate"}
    assert mean["survey"] > 30.0
    assert max(by_action["move"]) - min(by_action["move"]) > 30.0  # the current helps or hinders
    assert abs(mean["move"]) < mean["survey"] and mean["sample"] < mean["survey"]
    assert 0.0 <= mean["communicate"] < 2.0
    assert mean["communicate"] < mean["sample"] < 20.0
    # the fleet-wide table from dict records is the same computation
    from_dicts, from_recs = discrepancy_table([r.to_dict() for r in recs]), discrepancy_table(recs)
    assert [(r["vehicle"], r["action"], r["count"]) for r in from_dicts] == [
        (r["vehicle"], r["action"], r["count"]) for r in from_recs]
    for a, b in zip(from_dicts, from_recs, strict=True):
        assert a["mean_s"] == pytest.approx(b["mean_s"], abs=0.01)
        assert a["std_s"] == pytest.approx(b["std_s"], abs=0.01)


def test_timed_plan_keeps_its_padded_schedule(solved):
    plan, mission = solved
    pad = 120.0
    sim = FleetSimulator(plan, mission, sea="realistic", seed=3, timed=True, padding_s=pad)
    sim.run()
    assert sim.delivered() == {t.id for t in mission.tasks}
    for r in sim.records.values():
        assert r.status == "done"
        if r.action == "move":  # departures are timed (a hold until then): never early; late by less than the padding
            assert r.actual_start_s >= r.planned_start_s - 1e-6
            assert r.actual_end_s <= r.planned_end_s + pad
    untimed = FleetSimulator(plan, mission, sea="realistic", seed=3)
    untimed.run()
    # the padded schedule's end is where the timed fleet ends; slower than running flat out
    assert sim.actual_makespan() <= sim.planned_makespan() + pad
    assert sim.actual_makespan() > untimed.actual_makespan()


def test_battery_runs_out():
    mission = Mission.model_validate(mixed_mission())
    plan = plan_mission(mission, engine="fleet", time_limit_s=1.0).plan
    assert plan.status == "solved"
    low = mission.model_copy(deep=True)
    victim = plan.steps[0].vehicle
    for v in low.vehicles:
        if v.id == victim:
            v.battery_wh = 0.5
    sim = FleetSimulator(plan, low, sea="realistic", seed=1)
    sim.run()
    assert sim.vehicles[victim].status == "battery_empty"
    assert sim.vehicles[victim].battery == 0.0
    mine = [r for r in sim.records.values() if r.vehicle == victim]
    assert any(r.status == "abandoned" for r in mine)
    assert all(r.status in ("abandoned", "cancelled", "done") for r in mine)
    assert any(e["kind"] == "battery_empty" for e in sim.drain_events())
    assert sim.done


def test_prediction(solved):
    plan, mission = solved
    sim = FleetSimulator(plan, mission, sea="realistic", seed=4)
    pred0 = sim.predict({"move": 1.0, "survey": 1.0, "sample": 1.0, "communicate": 1.0})
    # back to back, the fleet is predicted no later than the plan (waits are not waited)
    assert pred0["predicted_makespan_s"] <= plan.makespan_s + 1e-6
    assert sim.predict({"move": 1.5, "survey": 1.5, "sample": 1.5, "communicate": 1.5})[
        "predicted_makespan_s"] > pred0["predicted_makespan_s"]
    sim.run()
    end = sim.predict()
    assert end["predicted_makespan_s"] == pytest.approx(sim.actual_makespan(), abs=1e-3)
    assert end["predicted_delay_s"] == pytest.approx(sim.actual_makespan() - plan.makespan_s, abs=1e-2)


# -- robustness -------------------------------------------------------------------------------
def test_factors_priors_and_learning(tmp_path):
    pri = robustness.duration_factors(None)
    assert all(pri[a]["source"] == "prior" for a in robustness.ACTIONS)
    for a in robustness.ACTIONS:
        assert pri[a]["optimistic"] <= pri[a]["realistic"] <= pri[a]["pessimistic"]
    store = SqliteStore(tmp_path / "s.sqlite3")
    records = [{"plan_no": 0, "plan_id": "p", "step": i, "vehicle": "v", "action": "move", "task": None,
                "planned_start_s": 0.0, "planned_duration_s": 100.0, "actual_start_s": 0.0,
                "actual_end_s": 200.0 + i, "status": "done"} for i in range(40)]
    store.save_execution(ExecutionRecord("x-1", "p", "done", {"records": records}, "t", "t"))
    learnt = robustness.duration_factors(store)
    assert learnt["move"]["source"] == "learnt" and learnt["move"]["samples"] == 40
    assert learnt["move"]["realistic"] > pri["move"]["realistic"] + 0.4  # pulled towards 2x
    assert learnt["sample"]["source"] == "prior"
    store.close()


def test_evaluate_monte_carlo(solved):
    plan, mission = solved
    rep = robustness.evaluate(plan, mission, runs=12, sea="realistic")
    assert rep["runs"] == 12
    assert rep["planned_makespan_s"] == pytest.approx(plan.makespan_s, abs=1e-3)
    assert rep["min_makespan_s"] <= rep["p50_makespan_s"] <= rep["p90_makespan_s"] <= rep["max_makespan_s"]
    assert rep["p50_makespan_s"] > plan.makespan_s
    assert rep["p_all_delivered"] == 1.0
    assert robustness.evaluate(plan, mission, runs=12, sea="realistic")["p90_makespan_s"] == rep["p90_makespan_s"]
    rough = robustness.evaluate(plan, mission, runs=12, sea="rough")
    assert rough["p90_makespan_s"] > rep["p90_makespan_s"]
    tight = robustness.evaluate(plan, mission, seeds=range(1, 6), deadline_s=plan.makespan_s * 0.5)
    assert tight["p_all_delivered_before_deadline"] == 0.0
    loose = robustness.evaluate(plan, mission, seeds=range(1, 6), deadline_s=plan.makespan_s * 3)
    assert loose["p_all_delivered_before_deadline"] == 1.0
    sc = rep["scenarios"]
    assert sc["optimistic"] <= sc["realistic"] <= sc["pessimistic"]


def test_prefer_robust(solved):
    plan, mission = solved
    # a second solved candidate whatever LPG-TD does: another engine's plan of the same mission
    other = plan_mission(mission, engine="ortools", time_limit_s=2.0).plan
    assert other.status == "solved", other.message
    failed = plan.model_copy(update={"status": "error", "steps": []})
    cands = [failed, plan, other]
    ranked = robustness.rank_robust(cands, mission, runs=8)
    # the failed one is left out; the two solved ones are ranked by their 90th-percentile makespan
    assert sorted(p.id for p, _ in ranked) == sorted([plan.id, other.id])
    p90 = [r["p90_makespan_s"] for _, r in ranked]
    assert p90 == sorted(p90)
    best = robustness.prefer_robust(cands, mission, runs=8)
    assert best.id == ranked[0][0].id
    with pytest.raises(ValueError):
        robustness.prefer_robust([], mission)
