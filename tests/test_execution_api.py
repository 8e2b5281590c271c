"""Executions over HTTP and WebSocket, on the real app: run, watch, abort, replan, IMC, robustness."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from conftest import mixed_mission
from pierside.api.app import create_app
from pierside.api.solver_pool import Busy
from pierside.config import Settings
from pierside.core.checker import check_plan
from pierside.core.geo import distance_m
from pierside.execution import imc_export
from pierside.execution.fleet import BindingError, DispatchError, FleetOptions
from pierside.execution.fleets import Fleets
from pierside.models.execution import ExecutionView
from pierside.models.mission import Mission
from pierside.models.plan import PlanDocument
from pierside.store.base import ExecutionRecord
from pierside.store.sqlite import SqliteStore

TOKEN = "operator-token-for-tests-0123456789"
OBSERVER = "observer-token-for-tests-0123456789"
OP = {"Authorization": f"Bearer {TOKEN}"}


def make_client(data_dir: Path, host: str = "127.0.0.1") -> TestClient:
    settings = Settings(host=host, data_dir=data_dir, operator_token=TOKEN, observer_token=OBSERVER,
                        frontend_dist=None)
    return TestClient(create_app(settings))


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("exec-api")


@pytest.fixture(scope="module")
def client(data_dir):
    with make_client(data_dir) as c:
        yield c


@pytest.fixture(scope="module")
def planned(client) -> dict:
    doc = mixed_mission()
    r = client.post("/api/missions", json=doc, headers=OP)
    assert r.status_code == 201, r.text
    mid = r.json()["id"]
    r = client.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 1}, headers=OP)
    assert r.status_code == 201, r.text
    plan = r.json()
    assert plan["status"] == "solved"
    return {"mission_id": mid, "mission": doc, "plan": plan, "plan_id": plan["id"]}


def start(client, plan_id: str, **body) -> dict:
    r = client.post(f"/api/plans/{plan_id}/executions", json={"time_scale": 4000, "seed": 1, "sea": "realistic",
                                                              **body}, headers=OP)
    assert r.status_code == 201, r.text
    return r.json()


def watch(client, eid: str, timeout_s: float = 30.0) -> list[dict]:
    msgs = []
    t0 = time.monotonic()
    with client.websocket_connect(f"/ws/executions/{eid}") as ws:
        while time.monotonic() - t0 < timeout_s:
            m = ws.receive_json()
            msgs.append(m)
            if m["type"] == "done":
                break
    return msgs


def wait_for(client, eid: str, pred, timeout_s: float = 20.0) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        v = client.get(f"/api/executions/{eid}").json()
        if pred(v):
            return v
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting on {eid}: {v}")


# -- running and watching -----------------------------------------------------------------------
def test_run_watch_until_done(client, planned):
    plan = planned["plan"]
    created = start(client, planned["plan_id"])
    assert {"id", "plan_id", "status"} <= set(created)
    assert created["plan_id"] == plan["id"] and created["status"] == "running"
    eid = created["id"]
    msgs = watch(client, eid)
    assert msgs[0]["type"] == "state"
    assert set(msgs[0]["vehicles"]) == {v["id"] for v in planned["mission"]["vehicles"]}
    for view in msgs[0]["vehicles"].values():
        assert {"position", "depth_m", "battery_wh", "action", "task"} <= set(view)
    assert msgs[-1]["type"] == "done" and msgs[-1]["status"] == "done"
    events = [m for m in msgs if m["type"] == "event"]
    assert any(m["type"] == "state" for m in msgs[1:])
    starts = [e for e in events if e["kind"] == "start"]
    ends = [e for e in events if e["kind"] == "end"]
    assert len(starts) == len(ends) == len(plan["steps"])
    for e in ends:
        s = plan["steps"][e["step"]]
        assert (e["vehicle"], e["action"], e["task"]) == (s["vehicle"], s["action"], s["task"])
        assert e["planned_start_s"] == pytest.approx(s["start_s"], abs=1e-3)
        assert e["planned_end_s"] == pytest.approx(s["start_s"] + s["duration_s"], abs=1e-3)
        assert e["actual_s"] >= e["actual_start_s"]
    # the stored view
    v = client.get(f"/api/executions/{eid}").json()
    assert v["status"] == "done" and v["sim_time_s"] > plan["makespan_s"]
    assert sorted(v["delivered_tasks"]) == sorted(t["id"] for t in planned["mission"]["tasks"])
    rows = {(r["vehicle"], r["action"]): r for r in v["discrepancy"]}
    for (veh, action), row in rows.items():
        mine = [e for e in ends if e["vehicle"] == veh and e["action"] == action]
        assert row["count"] == len(mine)
        assert row["mean_s"] == pytest.approx(sum(e["delta_s"] for e in mine) / len(mine), abs=0.01)
    assert {a for _, a in rows} == {"move", "survey", "sample", "communicate"}
    # the persisted events are the ones streamed, in order
    stored = client.get(f"/api/executions/{eid}/events").json()
    assert [s["seq"] for s in stored] == list(range(1, len(stored) + 1))
    stored_ev = [s for s in stored if s["type"] == "event"]
    assert [(s["kind"], s["step"], s["actual_s"]) for s in stored_ev] == [
        (e["kind"], e["step"], e["actual_s"]) for e in events]
    assert stored[-1]["type"] == "done"
    page = client.get(f"/api/executions/{eid}/events", params={"after": 3, "limit": 2}).json()
    assert [p["seq"] for p in page] == [4, 5]
    # listed; a WebSocket on a finished execution says so at once
    assert any(x["id"] == eid and x["status"] == "done" for x in client.get("/api/executions").json())
    again = watch(client, eid)
    assert [m["type"] for m in again] == ["state", "done"]
    steps = client.get(f"/api/executions/{eid}", params={"steps": True}).json()["steps"]
    assert len(steps) == len(plan["steps"]) and all(s["status"] == "done" for s in steps)


def test_timed_execution_keeps_the_padded_schedule(client, planned):
    plan = planned["plan"]
    created = start(client, planned["plan_id"], timed=True, padding_s=90)
    assert created["timed"] is True and created["padding_s"] == 90
    # the padded plan is longer than the plan by at most the padding per step of its longest vehicle
    longest = max(sum(1 for s in plan["steps"] if s["vehicle"] == v) for v in {s["vehicle"] for s in plan["steps"]})
    assert plan["makespan_s"] < created["planned_makespan_s"] <= plan["makespan_s"] + 90 * longest + 1e-3
    msgs = watch(client, created["id"])
    assert msgs[-1]["type"] == "done"
    ends = [m for m in msgs if m["type"] == "event" and m["kind"] == "end"]
    assert len(ends) == len(plan["steps"])
    for e in ends:
        assert e["planned_start_s"] >= plan["steps"][e["step"]]["start_s"] - 1e-3
        if e["action"] == "move":  # timed departures (a hold until then): never early; the padding absorbs the sea
            assert e["actual_start_s"] >= e["planned_start_s"] - 1e-3
            assert e["late_s"] <= 90.0
    v = client.get(f"/api/executions/{created['id']}").json()
    assert v["actual_makespan_s"] <= v["planned_makespan_s"] + 90


def test_start_refuses_bad_requests(client, planned):
    pid = planned["plan_id"]
    assert client.post(f"/api/plans/{pid}/executions", json={"time_scale": 10}).status_code == 401
    assert client.post(f"/api/plans/{pid}/executions", json={}, headers={"Authorization": "Bearer nope"}
                       ).status_code == 401
    for body, field in (({"time_scale": 0}, "time_scale"), ({"time_scale": 20000}, "time_scale"),
                        ({"sea": "stormy"}, "sea"), ({"seed": "x"}, "seed"), ({"padding_s": -1}, "padding_s"),
                        ({"alert_delay_s": 0}, "alert_delay_s"), ({"alert_delay_s": 5e-324}, "alert_delay_s"), ({"time_scale": 10, "warp": 1}, "warp")):
        r = client.post(f"/api/plans/{pid}/executions", json=body, headers=OP)
        assert r.status_code == 422, (body, r.text)
        assert field in str(r.json()["detail"])
    assert client.post("/api/plans/p-nope/executions", json={}, headers=OP).status_code == 404
    # an unsolvable plan cannot run
    doc = mixed_mission()
    doc["vehicles"] = [v for v in doc["vehicles"] if v["id"] == "noptilus-2"]  # edgetech only
    mid = client.post("/api/missions", json=doc, headers=OP).json()["id"]
    bad = client.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 1}, headers=OP).json()
    assert bad["status"] != "solved"
    r = client.post(f"/api/plans/{bad['id']}/executions", json={}, headers=OP)
    assert r.status_code == 409
    assert client.get("/api/executions/x-nope").status_code == 404
    assert client.get("/api/executions/x-nope/events").status_code == 404


def test_unknown_execution_websocket(client):
    with pytest.raises(WebSocketDisconnect) as e, client.websocket_connect("/ws/executions/x-nope") as ws:
        ws.receive_json()
    assert e.value.code == 4404


def test_alerts_when_predicted_late(client, planned):
    eid = start(client, planned["plan_id"], sea="rough", alert_delay_s=60)["id"]
    msgs = watch(client, eid)
    alerts = [m for m in msgs if m["type"] == "alert"]
    assert alerts, "a rough sea makes the fleet more than a minute late"
    for a in alerts:
        assert a["predicted_delay_s"] >= a["threshold_s"] == 60
        assert a["vehicle"] in {v["id"] for v in planned["mission"]["vehicles"]}
    stored = client.get(f"/api/executions/{eid}/events").json()
    assert sum(s["type"] == "alert" for s in stored) == len(alerts)


def test_an_alert_comes_with_a_replan_ready_to_look_at(client, planned, oracle):
    eid = start(client, planned["plan_id"], sea="rough", alert_delay_s=30, time_scale=150)["id"]
    v = wait_for(client, eid, lambda v: v.get("proposal") is not None, timeout_s=60)
    prop = v["proposal"]
    assert v["plan_id"] == planned["plan_id"], "a proposal is not switched to by itself"
    assert prop["at_s"] > 0 and prop["plan_id"] != planned["plan_id"]
    assert prop["predicted_end_s"] == pytest.approx(prop["at_s"] + prop["makespan_s"], abs=1e-2)
    plan = client.get(f"/api/plans/{prop['plan_id']}").json()
    mission = client.get(f"/api/missions/{prop['mission_id']}").json()["mission"]
    assert plan["status"] == "solved" and plan["mission_id"] == prop["mission_id"]
    assert oracle(mission, plan) == []
    # planned from the fleet's state at the alert: vehicles start where they were, not at their depots
    assert any(veh.get("position") and veh["position"] != veh["depot"] for veh in mission["vehicles"])
    client.post(f"/api/executions/{eid}/abort", headers=OP)


# -- abort ------------------------------------------------------------------------------------
def test_abort_holds_the_fleet(client, planned):
    eid = start(client, planned["plan_id"], time_scale=50)["id"]
    wait_for(client, eid, lambda v: v["sim_time_s"] > 20)
    assert client.post(f"/api/executions/{eid}/abort").status_code == 401
    r = client.post(f"/api/executions/{eid}/abort", headers=OP)
    assert r.status_code == 200, r.text
    a = r.json()
    assert a["status"] == "aborted"
    time.sleep(0.3)
    b = client.get(f"/api/executions/{eid}").json()
    assert b["status"] == "aborted"
    assert b["sim_time_s"] == a["sim_time_s"]
    assert {k: v["position"] for k, v in b["vehicles"].items()} == {k: v["position"] for k, v in a["vehicles"].items()}
    assert all(v["action"] is None for v in b["vehicles"].values())
    # idempotent; and a WebSocket says it is over
    assert client.post(f"/api/executions/{eid}/abort", headers=OP).json()["status"] == "aborted"
    msgs = watch(client, eid)
    assert msgs[-1]["type"] == "done" and msgs[-1]["status"] == "aborted"
    events = client.get(f"/api/executions/{eid}/events").json()
    assert any(e.get("kind") == "abandoned" for e in events)
    assert events[-1]["type"] == "done" and events[-1]["status"] == "aborted"
    assert client.post("/api/executions/x-nope/abort", headers=OP).status_code == 404


# -- replanning -------------------------------------------------------------------------------
def test_replan_mid_way_with_a_new_contact(client, planned, oracle):
    mission = planned["mission"]
    eid = start(client, planned["plan_id"], time_scale=2000)["id"]
    with client.websocket_connect(f"/ws/executions/{eid}") as ws:
        first = ws.receive_json()
        assert first["type"] == "state"
        mid = wait_for(client, eid, lambda v: v["sim_time_s"] >= 400 and v["progress"]["steps_done"] >= 2)
        assert mid["status"] == "running"
        delivered = set(mid["delivered_tasks"])
        contact = {"id": "contact-new", "type": "sample", "payload": "camera", "point": [-8.7045, 41.1838]}
        tasks = [t for t in mission["tasks"] if t["id"] not in delivered] + [contact]
        r = client.post(f"/api/executions/{eid}/replan", json={"engine": "fleet", "time_limit_s": 1, "tasks": tasks},
                        headers=OP)
        assert r.status_code == 201, r.text
        new_plan = r.json()
        assert new_plan["status"] == "solved"
        assert new_plan["mission_id"] != planned["mission_id"]
        msgs = []
        while True:
            m = ws.receive_json()
            msgs.append(m)
            if m["type"] == "done":
                break
    # the new mission: the fleet's state at the replan, remaining tasks + the new contact
    rec = client.get(f"/api/missions/{new_plan['mission_id']}").json()
    new_mission = rec["mission"]
    assert "(replan at" in new_mission["name"]
    view = client.get(f"/api/executions/{eid}").json()
    entry = view["replans"][-1]
    assert entry["switched"] and entry["plan_id"] == new_plan["id"]
    for v in new_mission["vehicles"]:
        assert v["position"] == pytest.approx(entry["fleet"][v["id"]]["position"])
        assert v["battery_wh"] == pytest.approx(entry["fleet"][v["id"]]["battery_wh"])
    orig = {v["id"]: v for v in mission["vehicles"]}
    moved = [v for v in new_mission["vehicles"] if distance_m(v["position"], orig[v["id"]]["depot"]) > 5]
    assert moved, "at 400 s some vehicle is out at sea"
    for v in moved:
        assert v["battery_wh"] < orig[v["id"]]["battery_wh"]
    new_ids = {t["id"] for t in new_mission["tasks"]}
    assert "contact-new" in new_ids
    assert {t["id"] for t in tasks} <= new_ids
    # the new plan obeys the rules for the new mission, by our checker and the contract's
    m_obj, p_obj = Mission.model_validate(new_mission), PlanDocument.model_validate(new_plan)
    report = check_plan(m_obj, p_obj)
    assert report.valid, report.problems
    assert oracle(new_mission, new_plan) == []
    # the execution continued on it, from where the fleet was, and finished it
    assert view["status"] == "done" and view["plan_id"] == new_plan["id"]
    assert "contact-new" in view["delivered_tasks"]
    assert set(view["delivered_tasks"]) >= {t["id"] for t in mission["tasks"]}
    after = [m for m in msgs if m["type"] == "event" and m["actual_s"] > entry["at_s"] + 1e-6]
    assert after and all(m["plan_id"] == new_plan["id"] for m in after if m["kind"] in ("start", "end"))
    assert any(m["type"] == "event" and m["kind"] == "replanned" for m in msgs)
    first_new = {}
    for m in msgs:
        if m["type"] == "event" and m["kind"] == "start" and m["plan_id"] == new_plan["id"]:
            first_new.setdefault(m["vehicle"], m)
    assert first_new and all(m["actual_s"] == pytest.approx(entry["at_s"], abs=1e-3) for m in first_new.values())
    assert [p["plan_id"] for p in view["plans"]] == [planned["plan_id"], new_plan["id"]]


def test_replan_refusals(client, planned, monkeypatch):
    eid = start(client, planned["plan_id"], time_scale=20)["id"]
    assert client.post(f"/api/executions/{eid}/replan", json={}).status_code == 401
    assert client.post("/api/executions/x-nope/replan", json={}, headers=OP).status_code == 404
    r = client.post(f"/api/executions/{eid}/replan", json={"engine": "warp-drive"}, headers=OP)
    assert r.status_code == 422 and "engine" in r.text
    r = client.post(f"/api/executions/{eid}/replan", json={"time_limit_s": 0}, headers=OP)
    assert r.status_code == 422 and "time_limit_s" in r.text
    clash = {"id": "noptilus-1", "type": "sample", "payload": "camera", "point": [-8.70, 41.18]}
    r = client.post(f"/api/executions/{eid}/replan", json={"tasks": [clash]}, headers=OP)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"][:2] == ["body", "tasks"], r.text
    r = client.post(f"/api/executions/{eid}/replan",
                    json={"tasks": [{**clash, "id": "c-x", "payload": "laser"}]}, headers=OP)
    assert r.status_code == 422 and "laser" in r.text
    n_missions = len(client.get("/api/missions").json())
    pool = client.app.state.pierside.pool

    def busy(_t: float) -> None:
        raise Busy(retry_after_s=7)

    monkeypatch.setattr(pool, "ensure_capacity", busy)
    r = client.post(f"/api/executions/{eid}/replan", json={"engine": "fleet", "time_limit_s": 1}, headers=OP)
    assert r.status_code == 503 and r.headers["Retry-After"] == "7"
    monkeypatch.undo()
    assert len(client.get("/api/missions").json()) == n_missions  # nothing stored
    v = client.get(f"/api/executions/{eid}").json()
    assert v["status"] == "running" and not v["replanning"]
    t1 = v["sim_time_s"]
    time.sleep(0.2)
    assert client.get(f"/api/executions/{eid}").json()["sim_time_s"] > t1  # not left paused
    client.post(f"/api/executions/{eid}/abort", headers=OP)


def _stop_holding(client, plan_id: str, vehicle: str = "noptilus-3", time_scale: float = 1000) -> tuple[str, dict]:
    """An execution with `vehicle` stopped by the operator while it holds data not delivered."""
    eid = start(client, plan_id, time_scale=time_scale)["id"]
    wait_for(client, eid, lambda v: v["held_tasks"].get(vehicle) and v["vehicles"][vehicle]["status"] == "active",
             timeout_s=60)
    r = client.post(f"/api/executions/{eid}/abort", json={"vehicles": [vehicle]}, headers=OP)
    assert r.status_code == 200, r.text
    return eid, r.json()


def test_a_replan_after_a_stop_gives_the_stopped_vehicle_nothing_unless_chosen(client, planned):
    """Issue 20: the replan after stopping noptilus-3 surveyed and sampled again what noptilus-3 held, gave it
    work at once, and the execution then said `done` with its data undelivered and `tasks_total` of the last
    plan only. Now the preview names what each vehicle gets, gives the stopped one nothing unless named,
    leaves its data on board (said so), collects nothing held again, waits for the confirmation; and the
    execution ends `aborted` with the tasks left named."""
    all_tasks = sorted(t["id"] for t in planned["mission"]["tasks"])
    eid, stopped = _stop_holding(client, planned["plan_id"])
    assert stopped["status"] == "running" and stopped["stopped"] == ["noptilus-3"]
    held = {v: set(t) for v, t in stopped["held_tasks"].items()}
    r = client.post(f"/api/executions/{eid}/replan/preview", json={"engine": "fleet", "time_limit_s": 5}, headers=OP)
    assert r.status_code == 201, r.text
    first = r.json()
    prop, new = first["proposal"], first["plan"]
    assert prop["preview"] and prop["vehicles"] == ["noptilus-1", "noptilus-2"]
    gets = {a["vehicle"]: a for a in prop["assignments"]}
    assert not gets["noptilus-3"]["takes_work"] and gets["noptilus-3"]["tasks"] == []
    assert {x["task"] for x in prop["left"]} == held["noptilus-3"]
    assert all("held by noptilus-3, stopped: bring it home to deliver" in x["message"] for x in prop["left"])
    assert "noptilus-3" not in {st["vehicle"] for st in new["steps"]}
    mission = client.get(f"/api/missions/{new['mission_id']}").json()["mission"]
    handed = {t["id"]: t["held_by"] for t in mission["tasks"] if t.get("held_by")}
    for st in new["steps"]:  # nothing on board anyone is collected again, but by its holder's hand-over
        if st["action"] in ("survey", "sample") and st["task"] in set().union(*held.values()):
            assert handed.get(st["task"]) == st["vehicle"], st
    assert all(set(gets[v]["delivers"]) == held.get(v, set()) for v in ("noptilus-1", "noptilus-2"))
    paused = client.get(f"/api/executions/{eid}").json()
    assert paused["proposal"]["plan_id"] == new["id"] and paused["plan_id"] == planned["plan_id"], "not switched"
    time.sleep(0.3)
    assert client.get(f"/api/executions/{eid}").json()["sim_time_s"] == paused["sim_time_s"], "waits to be confirmed"
    # ticked by the operator, the stopped vehicle gets work: the data it holds is its own to deliver
    r = client.post(f"/api/executions/{eid}/replan/preview",
                    json={"engine": "fleet", "time_limit_s": 5, "vehicles": ["noptilus-1", "noptilus-2", "noptilus-3"]},
                    headers=OP)
    assert r.status_code == 201, r.text
    chosen = {a["vehicle"]: a for a in r.json()["proposal"]["assignments"]}
    assert chosen["noptilus-3"]["takes_work"] and set(chosen["noptilus-3"]["delivers"]) == held["noptilus-3"]
    assert r.json()["proposal"]["left"] == []
    r = client.post(f"/api/executions/{eid}/switch", json={"plan_id": new["id"]}, headers=OP)
    assert r.status_code == 409 and "not execution" in r.json()["detail"] and "latest proposal" in r.json()["detail"]
    r = client.post(f"/api/executions/{eid}/replan/preview", json={"vehicles": ["nobody"]}, headers=OP)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "vehicles", 0], r.text
    r = client.post(f"/api/executions/{eid}/replan/preview", json={"engine": "fleet", "time_limit_s": 5}, headers=OP)
    again = r.json()["proposal"]
    with client.websocket_connect(f"/ws/executions/{eid}") as ws:
        assert ws.receive_json()["type"] == "state"
        r = client.post(f"/api/executions/{eid}/switch", json={"plan_id": again["plan_id"]}, headers=OP)
        assert r.status_code == 200, r.text
        assert r.json()["plan_id"] == again["plan_id"] and r.json()["proposal"] is None
        assert r.json()["replans"][-1]["vehicles"] == ["noptilus-1", "noptilus-2"]
        msgs = []
        while (m := ws.receive_json())["type"] != "done":
            msgs.append(m)
    after = [m for m in msgs if m["type"] == "event" and m["kind"] == "start" and m["plan_id"] == again["plan_id"]]
    assert after and not any(m["vehicle"] == "noptilus-3" for m in after)
    assert not any(m["action"] in ("survey", "sample") and m["task"] in held["noptilus-3"] for m in after)
    end = client.get(f"/api/executions/{eid}").json()
    left = sorted(held["noptilus-3"])
    assert end["status"] == "aborted" and m["status"] == "aborted", end["message"]
    assert end["message"] == f"ended with noptilus-3 stopped by the operator; tasks not delivered: {', '.join(left)}"
    assert m["tasks_left"] == left == end["progress"]["tasks_left"]
    assert end["progress"]["tasks_total"] == len(all_tasks), "the execution's tasks, not the last plan's"
    assert sorted(end["delivered_tasks"] + left) == all_tasks


def test_replan_the_others_then_bring_the_stopped_vehicle_home(client, planned):
    """The contract's replan (switched at once) with the stopped vehicle left out, then "bring it home":
    its own plan to its depot, delivering what it holds; the execution ends `done`, every task delivered."""
    eid, stopped = _stop_holding(client, planned["plan_id"])
    assert client.post(f"/api/executions/{eid}/vehicles/noptilus-1/home", headers=OP).json()["detail"] == (
        "noptilus-1 is running its part: stop it first")
    assert client.post(f"/api/executions/{eid}/vehicles/nobody/home", headers=OP).status_code == 404
    assert client.post(f"/api/executions/{eid}/vehicles/noptilus-3/home").status_code == 401
    # every task given again, as the console sent them (the held ones too): what is on board is handed over
    r = client.post(f"/api/executions/{eid}/replan",
                    json={"engine": "fleet", "time_limit_s": 5, "tasks": planned["mission"]["tasks"]}, headers=OP)
    assert r.status_code == 201 and r.json()["status"] == "solved", r.text
    assert "noptilus-3" not in {st["vehicle"] for st in r.json()["steps"]}
    mission = client.get(f"/api/missions/{r.json()['mission_id']}").json()["mission"]
    kinds = {t["id"]: (t["type"], t.get("held_by")) for t in mission["tasks"]}
    for v, tids in stopped["held_tasks"].items():
        for tid in tids:  # a hand-over by its holder (or delivered since the stop), never a task to do again
            assert kinds.get(tid) in ({None} if v == "noptilus-3" else {("sample", v), None}), (tid, kinds.get(tid))
    r = client.post(f"/api/executions/{eid}/vehicles/noptilus-3/home", headers=OP)
    assert r.status_code == 200, r.text
    home = r.json()
    assert home["vehicles"]["noptilus-3"]["status"] == "active" and home["plans"][-1]["home"]
    assert home["plans"][-1]["vehicles"] == ["noptilus-3"] and home["plan_id"] != home["plans"][-1]["plan_id"]
    way = client.get(f"/api/plans/{home['plans'][-1]['plan_id']}").json()
    assert [st["action"] for st in way["steps"] if st["action"] != "sample"] == (
        ["move"] + ["communicate"] * len(stopped["held_tasks"]["noptilus-3"]))
    assert way["steps"][-1]["to"] == "noptilus-3-depot" and way["check"]["valid"]
    r = client.post(f"/api/executions/{eid}/vehicles/noptilus-3/home", headers=OP)
    assert r.status_code == 409 and "its way home already" in r.json()["detail"]
    events = client.get(f"/api/executions/{eid}/events").json()
    said = [e for e in events if e.get("kind") == "home"]
    assert len(said) == 1 and said[0]["vehicle"] == "noptilus-3" and "delivering" in said[0]["message"]
    end = wait_for(client, eid, lambda v: v["status"] != "running", timeout_s=60)
    assert end["status"] == "done", end["message"]
    assert sorted(end["delivered_tasks"]) == sorted(t["id"] for t in planned["mission"]["tasks"])
    assert end["progress"]["tasks_left"] == [] and end["progress"]["tasks_total"] == len(planned["mission"]["tasks"])


def test_a_proposal_is_switched_to_only_while_the_fleet_is_as_it_was_planned(client, planned):
    eid = start(client, planned["plan_id"], time_scale=200)["id"]
    wait_for(client, eid, lambda v: v["sim_time_s"] > 60)
    r = client.post(f"/api/executions/{eid}/replan/preview", json={"engine": "fleet", "time_limit_s": 5}, headers=OP)
    assert r.status_code == 201, r.text
    pid = r.json()["proposal"]["plan_id"]
    assert client.post(f"/api/executions/{eid}/abort", json={"vehicles": ["noptilus-2"]}, headers=OP).status_code == 200
    r = client.post(f"/api/executions/{eid}/switch", json={"plan_id": pid}, headers=OP)
    assert r.status_code == 409 and "the fleet moved on" in r.json()["detail"] and "stopped" in r.json()["detail"]
    assert client.post(f"/api/executions/{eid}/switch", json={"plan_id": pid}).status_code == 401
    r = client.delete(f"/api/executions/{eid}/proposal", headers=OP)
    assert r.status_code == 200 and r.json()["proposal"] is None
    # the contract's replan with `switch: false`: its plan, kept as the proposal, not switched to
    # (noptilus-2, stopped, alone carries the edgetech its area needs: named, it takes work again)
    every = ["noptilus-1", "noptilus-2", "noptilus-3"]
    r = client.post(f"/api/executions/{eid}/replan",
                    json={"engine": "fleet", "time_limit_s": 5, "switch": False, "vehicles": every}, headers=OP)
    assert r.status_code == 201 and r.json()["status"] == "solved", r.text
    v = client.get(f"/api/executions/{eid}").json()
    assert v["proposal"]["plan_id"] == r.json()["id"] and v["plan_id"] == planned["plan_id"]
    assert v["proposal"]["vehicles"] == every and v["proposal"]["preview"]
    r = client.delete(f"/api/executions/{eid}/proposal", headers=OP)
    t = r.json()["sim_time_s"]
    wait_for(client, eid, lambda v: v["sim_time_s"] > t)  # no longer waiting for a confirmation
    client.post(f"/api/executions/{eid}/abort", headers=OP)


# -- IMC and robustness -----------------------------------------------------------------------
def test_imc_route(client, planned):
    pid, plan = planned["plan_id"], planned["plan"]
    veh = plan["steps"][0]["vehicle"]
    r = client.get(f"/api/plans/{pid}/vehicles/{veh}/imc")
    assert r.status_code == 200
    assert r.headers["content-type"] == "application/octet-stream"
    got = imc_export.decode_plan_specification(r.content)
    mine = [i for i, s in enumerate(plan["steps"]) if s["vehicle"] == veh]
    assert sorted(set(g["step"] for g in got)) == mine
    timed = client.get(f"/api/plans/{pid}/vehicles/{veh}/imc", params={"timed": True, "padding_s": 60,
                                                                       "dispatch_at": 1_800_000_000})
    assert timed.status_code == 200
    sg = [g for g in imc_export.decode_plan_specification(timed.content) if g["type"] == "ScheduledGoto"]
    assert sg and all(g["arrival_time"] > 1_800_000_000 for g in sg)
    assert client.get(f"/api/plans/{pid}/vehicles/nobody/imc").status_code == 404
    assert client.get(f"/api/plans/p-nope/vehicles/{veh}/imc").status_code == 404
    assert client.get(f"/api/plans/{pid}/vehicles/{veh}/imc", params={"padding_s": -1}).status_code == 422


def test_evaluate_route(client, planned):
    pid = planned["plan_id"]
    # an execution run to its end here, so the learnt factors below do not lean on earlier tests
    assert watch(client, start(client, pid)["id"])[-1]["type"] == "done"
    r = client.get(f"/api/plans/{pid}/evaluate", params={"runs": 10, "sea": "realistic"})
    assert r.status_code == 200, r.text
    rep = r.json()
    assert rep["runs"] == 10
    assert rep["p50_makespan_s"] <= rep["p90_makespan_s"]
    assert rep["p90_makespan_s"] > planned["plan"]["makespan_s"]
    assert 0.0 <= rep["p_all_delivered_before_deadline"] <= 1.0
    assert rep["learnt_factors"]["move"]["source"] == "learnt"  # the execution above taught it
    assert client.get(f"/api/plans/{pid}/evaluate", params={"runs": 0}).status_code == 422
    assert client.get(f"/api/plans/{pid}/evaluate", params={"sea": "stormy"}).status_code == 422
    assert client.get("/api/plans/p-nope/evaluate").status_code == 404


def test_every_message_and_view_is_a_named_schema(client):
    doc = client.get("/openapi.json").json()
    schemas = doc["components"]["schemas"]
    for name in ("ExecutionView", "ExecutionSummary", "VehicleView", "StepRecordView", "DiscrepancyRow", "Alert",
                 "Proposal", "ReplanEntry", "StateMessage", "EventMessage", "AlertMessage", "ProposalMessage",
                 "DoneMessage", "VehicleMessage", "ExecutionMessage", "PlanningStarted", "PlanningProgress",
                 "PlanningDone", "PlanningMessage"):
        assert name in schemas, name
    union = schemas["ExecutionMessage"]
    assert union["discriminator"]["propertyName"] == "type"
    assert set(union["discriminator"]["mapping"]) == {"state", "event", "alert", "proposal", "done", "vehicle"}
    assert set(schemas["PlanningMessage"]["discriminator"]["mapping"]) == {"started", "progress", "done"}
    for ref in union["discriminator"]["mapping"].values():
        assert ref.removeprefix("#/components/schemas/") in schemas
    done = schemas["DoneMessage"]["properties"]
    assert {"status", "sim_time_s", "makespan_s", "planned_makespan_s", "discrepancy", "delivered_tasks", "message",
            "seq"} <= set(done)
    assert schemas["ExecutionView"]["properties"]["status"]["enum"] == ["running", "done", "aborted", "interrupted",
                                                                        "failed"]
    assert schemas["ExecutionView"].get("additionalProperties") is False
    # the start answers the execution's id, and says which routes take it
    links = doc["paths"]["/api/plans/{plan_id}/executions"]["post"]["responses"]["201"]["links"]
    for link in links.values():
        assert link["parameters"] == {"execution_id": "$response.body#/id"}
        path = link["operationRef"].removeprefix("#/paths/").rsplit("/", 1)[0].replace("~1", "/")
        assert path in doc["paths"]
    assert {"GetExecution", "GetExecutionEvents", "AbortExecution", "ReplanExecution"} <= set(links)


def test_a_replayed_end_is_the_live_end(client, planned):
    eid = start(client, planned["plan_id"])["id"]
    live = watch(client, eid)
    replayed = watch(client, eid)
    assert live[-1]["type"] == replayed[-1]["type"] == "done"
    assert replayed[-1] == live[-1] and live[-1]["seq"] is not None
    assert client.get(f"/api/executions/{eid}/events").json()[-1] == live[-1]
    # the view's fields are exactly the model's
    view = client.get(f"/api/executions/{eid}").json()
    assert set(view) == set(ExecutionView.model_fields)
    assert view["fleet"] == "sim" and view["bindings"] == {}


def test_events_paging_is_bounded(client, planned):
    eid = start(client, planned["plan_id"])["id"]
    watch(client, eid)
    r = client.get(f"/api/executions/{eid}/events", params={"after": 2930386750684000157696})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "after"]
    assert client.get(f"/api/executions/{eid}/events", params={"after": 2**63 - 1}).json() == []
    assert client.get(f"/api/executions/{eid}/events", params={"after": -1}).status_code == 422
    assert client.get(f"/api/executions/{'x' * 65}/events").status_code == 422


def test_start_and_abort_bodies(client, planned):
    pid = planned["plan_id"]
    r = client.post(f"/api/plans/{pid}/executions", json={"fleet": "imc", "vehicles": {"noptilus-1": "lauv-1"}},
                    headers=OP)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "fleet"]  # no IMC link here
    r = client.post(f"/api/plans/{pid}/executions", json={"fleet": "boat"}, headers=OP)
    assert r.status_code == 422 and "fleet" in str(r.json()["detail"])
    eid = start(client, pid, time_scale=50)["id"]
    vehicles = sorted(client.get(f"/api/executions/{eid}").json()["vehicles"])
    r = client.post(f"/api/executions/{eid}/abort", json={"vehicles": ["nobody"]}, headers=OP)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "vehicles", 0]
    assert client.post(f"/api/executions/{eid}/abort", json={"vehicles": []}, headers=OP).status_code == 422
    r = client.post(f"/api/executions/{eid}/abort", json={"vehicles": [vehicles[0]]}, headers=OP)
    assert r.status_code == 200 and r.json()["status"] == "running"
    assert r.json()["vehicles"][vehicles[0]]["status"] in ("aborted", "done")
    assert client.post(f"/api/executions/{eid}/abort", json={}, headers=OP).json()["status"] == "aborted"


class _RefusingFleets(Fleets):
    """Real vehicles as the IMC link reports them: unbound, busy, or refusing the plan."""

    def kinds(self):
        return {"sim", "imc"}

    def create(self, plan, mission, options):
        if options.kind == "sim":
            return super().create(plan, mission, options)
        vehicles = sorted({s.vehicle for s in plan.steps})
        for v in vehicles:
            if v not in options.bindings:
                raise BindingError(v, f"plan vehicle {v!r} is not bound to a system", conflict=False)
        if "lauv-busy" in options.bindings.values():
            raise BindingError(vehicles[0], "lauv-busy runs another plan (plan-x)", conflict=True)
        fleet = super().create(plan, mission, FleetOptions(seed=options.seed))

        async def refuse() -> None:
            raise DispatchError(vehicles[0], "Attitude: no valid altitude measurements", system="lauv-1")

        fleet.dispatch = refuse
        return fleet


def test_bindings_and_refusals_of_real_vehicles(client, planned, monkeypatch):
    mgr = client.app.state.pierside.executions
    monkeypatch.setattr(mgr, "fleets", _RefusingFleets())
    pid = planned["plan_id"]
    vehicles = sorted({s["vehicle"] for s in planned["plan"]["steps"]})
    before = len(client.get("/api/executions").json())
    r = client.post(f"/api/plans/{pid}/executions", json={"fleet": "imc", "vehicles": {vehicles[0]: "lauv-1"}},
                    headers=OP)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "vehicles", vehicles[1]], r.text
    bound = {v: f"lauv-{i}" for i, v in enumerate(vehicles)}
    r = client.post(f"/api/plans/{pid}/executions", json={"fleet": "imc", "vehicles": {**bound, vehicles[0]: "lauv-busy"}},
                    headers=OP)
    assert r.status_code == 409 and "another plan" in r.json()["detail"]
    r = client.post(f"/api/plans/{pid}/executions", json={"fleet": "imc", "vehicles": bound}, headers=OP)
    assert r.status_code == 409 and "Attitude: no valid altitude measurements" in r.json()["detail"]
    assert len(client.get("/api/executions").json()) == before  # refused: nothing stored, send again


def test_schema_lists_the_routes(client):
    paths = client.get("/openapi.json").json()["paths"]
    for p in ("/api/plans/{plan_id}/executions", "/api/executions/{execution_id}", "/api/executions",
              "/api/executions/{execution_id}/abort", "/api/executions/{execution_id}/replan",
              "/api/plans/{plan_id}/vehicles/{vehicle}/imc", "/api/plans/{plan_id}/evaluate"):
        assert p in paths


# -- restarts and access ----------------------------------------------------------------------
def test_restart_resumes_running_executions_and_interrupts_only_what_cannot_go_on(tmp_path):
    doc = mixed_mission()
    with make_client(tmp_path) as c:
        mid = c.post("/api/missions", json=doc, headers=OP).json()["id"]
        pid = c.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 8}, headers=OP).json()["id"]
        eid = start(c, pid, time_scale=500)["id"]
        gone = start(c, pid, time_scale=500)["id"]
        wait_for(c, eid, lambda v: v["progress"]["steps_done"] >= 1)
        left_at = c.get(f"/api/executions/{eid}").json()["sim_time_s"]
    store = SqliteStore(tmp_path / "pierside.sqlite3")
    # a row of a version that kept no fleet state cannot go on
    store.save_execution(ExecutionRecord("x-crashed", pid, "running", {"sim_time_s": 12.0, "records": []},
                                         "2026-01-01T00:00:00+00:00", "2026-01-01T00:00:00+00:00"))
    # nor one whose plan is gone from the store
    rec = store.get_execution(gone)
    rec.state["plans"][0]["plan_id"] = "p-deleted"
    store.save_execution(rec)
    store.close()
    with make_client(tmp_path) as c:
        v = c.get(f"/api/executions/{eid}").json()
        assert v["status"] == "running" and v["sim_time_s"] >= left_at - 2.0 * 2, v["status"]
        msgs = watch(c, eid, timeout_s=60)
        assert msgs[-1]["type"] == "done" and msgs[-1]["status"] == "done"
        v = c.get(f"/api/executions/{eid}").json()
        assert sorted(v["delivered_tasks"]) == sorted(t["id"] for t in doc["tasks"])
        stored = c.get(f"/api/executions/{eid}/events").json()
        assert [s["seq"] for s in stored] == list(range(1, len(stored) + 1))
        steps = [(s["kind"], s["step"]) for s in stored if s["type"] == "event"]
        assert len(steps) == len(set(steps)), "an event was said twice"
        for bad in ("x-crashed", gone):
            x = c.get(f"/api/executions/{bad}").json()
            assert x["status"] == "interrupted" and "restart" in x["message"], x
            assert c.post(f"/api/executions/{bad}/replan", json={}, headers=OP).status_code == 409
            assert c.post(f"/api/executions/{bad}/abort", headers=OP).status_code == 409
            again = watch(c, bad)
            assert [m["type"] for m in again] == ["state", "done"] and again[-1]["status"] == "interrupted"
            assert c.get(f"/api/executions/{bad}/events").json()[-1] == again[-1]
        assert c.get("/api/executions/x-crashed").json()["sim_time_s"] == 12.0


def test_off_loopback_needs_a_token(tmp_path):
    with make_client(tmp_path, host="0.0.0.0") as c:
        assert c.get("/api/executions").status_code == 401
        assert c.get("/api/executions", headers={"Authorization": f"Bearer {OBSERVER}"}).status_code == 200
        with pytest.raises(WebSocketDisconnect), c.websocket_connect("/ws/executions/x-nope") as ws:
            ws.receive_json()
        with pytest.raises(WebSocketDisconnect) as e, \
                c.websocket_connect(f"/ws/executions/x-nope?token={OBSERVER}") as ws:
            ws.receive_json()
        assert e.value.code == 4404  # let in, and told the execution does not exist
