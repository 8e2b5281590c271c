"""Issue 10's "Done when" through the REST API alone, on three real DUNE vehicles.

Three DUNE (lauv-noptilus-1..3, instances 0..2: udp 127.0.0.1:6002..6004, each at its mission
vehicle's depot) send their telemetry to a real Pierside server (`python -m pierside.api` as a
subprocess, IMC on 127.0.0.1:6001, HTTP on a free port). The mission is the Leixões phase-1 fleet
with small boxes cut from its survey areas (each vehicle one survey, ~20 minutes of plan time), so
the file runs in a few minutes at x10 (the full phase-1 areas 1 and 4 lie too shallow in DUNE's
bathymetry for a survey at altitude: docs/imc.md).
Every DUNE and server started here is stopped by its PID in the fixtures. Loopback only.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from dune_harness import TRANSIENT, check_overload, overload_retried, start_vehicles, stop_vehicles
from requirements import CONTRACT, require
from test_server_process import Server
from waiting import get_ok as _get
from waiting import poll as _until

from conftest import load_example

MULT = 10  # at x20 on this loaded machine DUNE's Logger missed its 5 s (0.25 s wall) status deadline
# ("Logger: entity state timeout"): the vehicle went to ERROR and refused or stopped plans
def _execution(s, eid: str, steps: bool = False) -> dict:
    """GET the execution; Overloaded when DUNE failed it for want of CPU."""
    status, ex, _ = s.request("GET", f"/api/executions/{eid}" + ("?steps=true" if steps else ""))
    assert status == 200, (status, ex)
    return check_overload(ex)
IMC_BIND = "127.0.0.1:6001"
NAMES = {"noptilus-1": "lauv-noptilus-1", "noptilus-2": "lauv-noptilus-2", "noptilus-3": "lauv-noptilus-3"}
TOKEN = "dune-fleet-test-token-" + "d" * 20
PHASE1 = load_example("leixoes-phase1.json")
PHASE2 = load_example("leixoes-phase2.json")


def _box(lon: float, lat: float, dlon: float = 0.0008, dlat: float = 0.0004) -> dict:
    ring = [[lon, lat], [lon + dlon, lat], [lon + dlon, lat + dlat], [lon, lat + dlat], [lon, lat]]
    return {"type": "Polygon", "coordinates": [ring]}


def short_mission() -> dict:
    """Phase 1's vehicles and two of its surveys cut to boxes ~70 m x 45 m (area 2 in two boxes,
    area 3), where DUNE's water is ~12 m deep. Not areas 1 and 4: at the corners tried they are too
    shallow in DUNE's bathymetry for the survey altitude (area 1 north-west: "water column not deep
    enough for altitude control (4.87 < 5.00)"; area 1 south-east: bottom track "Unsafe" braking;
    area 4 north-west: 4.58 < 5.00), and each time the vehicle failed the plan with "Path Control:
    along-track divergence error"."""
    areas = {t["id"]: t for t in PHASE1["tasks"]}
    tasks = [
        {**areas["area-2"], "area": _box(-8.7018, 41.1843)},                 # multibeam: noptilus-1 or -3
        {**areas["area-2"], "id": "area-2b", "area": _box(-8.7010, 41.1838)},  # multibeam: the other one
        {**areas["area-3"], "area": _box(-8.7045, 41.1824)},                 # edgetech: noptilus-2 only
    ]
    return {**PHASE1, "name": "leixoes-phase-1-short", "tasks": tasks,
            "settings": {"communicate_s": 20, "sample_s": 30}}


@pytest.fixture(scope="module")
def dune(server_proc, tmp_path_factory):
    require("dune")
    depots = {v["id"]: v["depot"] for v in PHASE1["vehicles"]}
    procs = start_vehicles([(k, name, *depots[vid]) for k, (vid, name) in enumerate(NAMES.items())], IMC_BIND, MULT,
                           tmp_path_factory.mktemp("dune-fleet"))
    try:
        yield procs
    finally:
        stop_vehicles(procs)

@pytest.fixture(scope="module")
def server_proc(tmp_path_factory):
    """The server, started before the DUNE (its start is slow on a machine they load)."""
    require("dune")
    data = tmp_path_factory.mktemp("dune-server") / "data"
    s = Server(data, PIERSIDE_OPERATOR_TOKEN=TOKEN, PIERSIDE_IMC_BIND=IMC_BIND,
               PIERSIDE_IMC_PEERS=",".join(f"127.0.0.1:{6002 + k}" for k in range(len(NAMES))))
    try:
        s.start(wait=False)
        s.wait_healthy(180)
        # planned now, before the DUNE load the machine (on this shared one a solve could then take
        # minutes): one plan per execution, each with its own exported plan ids
        s.plans = [_plan(s, short_mission()) for _ in range(3)]
        yield s
    finally:
        s.cleanup()


@pytest.fixture(scope="module")
def server(server_proc, dune):
    return server_proc


def _systems(s: Server) -> dict[str, dict]:
    return {x["name"]: x for x in _get(s, "/api/systems")}


def _heard(s: Server) -> dict[str, dict]:
    """Every vehicle heard with a position and in SERVICE (not running a plan), with a valid GPS fix and
    its clock measured (right after a plan DUNE's fix may be invalid a few seconds: a pre-flight fail)."""
    def ready():
        sy = _systems(s)
        ok = all(n in sy and sy[n]["position"] and sy[n]["op_mode"] == "SERVICE"
                 and sy[n]["plan"]["state"] != "EXECUTING" and (sy[n]["gps"] or {}).get("valid_pos")
                 and sy[n]["gps"]["age_s"] < 3 and sy[n]["last_heard_s"] < 3 and sy[n]["clock_rate"]
                 for n in NAMES.values())
        return sy if ok else None
    sy = _until(ready, 240.0)  # a run failed under load may leave a vehicle finishing its part
    assert sy, _get(s, "/api/systems")
    return sy


def _plan(s: Server, mission: dict) -> dict:
    status, created, _ = s.request("POST", "/api/missions", mission)
    assert status == 201, created
    for _ in range(2):  # on this shared machine a solve child may not get a core before its deadline: again
        status, plan, _ = s.request("POST", f"/api/missions/{created['id']}/plans", {"engine": "fleet", "time_limit_s": 30},
                                    timeout=240)
        if plan.get("status") != "timeout":
            break
    assert status == 201 and plan["status"] == "solved", (plan["status"], plan.get("message"))
    return plan


def _execute(s: Server, plan: dict) -> tuple[dict, list[str]]:
    """POST the execution as an operator would: DUNE's early refusal ("CPU usage is too high") is
    answered by waiting and sending again; the vehicle's words are in the 409's detail. The surveys
    switch Multibeam and Sidescan, which DUNE's simulation lacks: pre-flight warnings, confirmed (no
    time_scale: the vehicles' own clocks time the execution)."""
    body = {"fleet": "imc", "vehicles": NAMES, "confirm_warnings": True, "confirmed_by": "test_dune_fleet"}
    refusals: list[str] = []
    for _ in range(8):
        status, ex, _ = s.request("POST", f"/api/plans/{plan['id']}/executions", body)
        if status == 201:
            return ex, refusals
        assert status == 409, (status, ex)
        refusals.append(ex["detail"])
        # the vehicle's own words, named: "noptilus-1 (lauv-noptilus-1): Daemon: CPU usage is too high"
        assert any(w in ex["detail"] for w in TRANSIENT) and "(lauv-noptilus-" in ex["detail"], ex
        time.sleep(3.0)
    raise AssertionError(f"DUNE kept refusing: {refusals}")


def _wait_status(s: Server, eid: str, timeout: float, watch=None) -> dict:
    def over():
        if watch is not None:
            watch()
        ex = _execution(s, eid)
        return ex if ex["status"] != "running" else None
    ex = _until(over, timeout, 1.0)
    assert ex, _execution(s, eid)
    return ex


def _check_plan(s: Server, plan: dict, tmp: Path) -> None:
    mission = _get(s, f"/api/missions/{plan['mission_id']}")["mission"]
    (tmp / "mission.json").write_text(json.dumps(mission))
    (tmp / "plan.json").write_text(json.dumps(plan))
    r = subprocess.run([sys.executable, str(CONTRACT / "check_plan.py"), str(tmp / "mission.json"),
                        str(tmp / "plan.json")], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_systems_listed_with_position_mode_and_plan_state(server):
    require("dune")
    sy = _heard(server)
    depots = {v["id"]: v["depot"] for v in PHASE1["vehicles"]}
    for vid, name in NAMES.items():
        x = sy[name]
        assert x["address"] == f"127.0.0.1:{6002 + list(NAMES).index(vid)}"
        assert x["position"] == pytest.approx(depots[vid], abs=0.002)
        assert x["plan"]["state"] in ("READY", "BLOCKED") and x["op_mode"] == "SERVICE"
        assert x["commanded"] is False


@overload_retried
def test_short_phase1_runs_to_done_with_discrepancy_from_telemetry(server):
    require("dune")
    _heard(server)
    plan = server.plans[0]
    assert {st["vehicle"] for st in plan["steps"]} == set(NAMES)
    ex, refusals = _execute(server, plan)
    print("refusals before the start:", refusals)
    assert ex["fleet"] == "imc" and ex["bindings"] == NAMES and ex["status"] == "running"
    executing: dict[str, set[str]] = {n: set() for n in NAMES.values()}

    def watch():
        for name, x in _systems(server).items():
            if name in executing and x["plan"]["state"] == "EXECUTING":
                executing[name].add(x["plan"]["man_id"])

    ex = _wait_status(server, ex["id"], 240.0, watch)
    assert ex["status"] == "done", ex
    # GET /api/systems showed each vehicle executing the plan's maneuvers while it ran
    assert all(executing[n] for n in NAMES.values()), executing
    assert all(any("-s" in m for m in mans) for mans in executing.values()), executing
    sy = _systems(server)
    for name in NAMES.values():
        assert sy[name]["plan"]["last_outcome"] == "SUCCESS" and sy[name]["commanded"], sy[name]
    full = _execution(server, ex["id"], steps=True)
    assert all(st["status"] == "done" for st in full["steps"]), full["steps"]
    assert all(st["actual_start_s"] is not None and st["actual_end_s"] >= st["actual_start_s"]
               for st in full["steps"])
    rows = {(r["vehicle"], r["action"]): r for r in ex["discrepancy"]}
    print("discrepancy on DUNE:", ex["discrepancy"])
    expected = {(st["vehicle"], st["action"]) for st in plan["steps"]}
    assert set(rows) == expected
    assert sum(r["count"] for r in rows.values()) == len(plan["steps"])
    # the vehicles' own timing: moves and surveys are not exactly the plan's
    assert any(abs(r["mean_s"]) > 0.5 for (_, a), r in rows.items() if a in ("move", "survey"))
    events = server.request("GET", f"/api/executions/{ex['id']}/events")[1]
    completed = [e for e in events if e.get("kind") == "plan_completed"]
    assert {e["vehicle"] for e in completed} == set(NAMES), completed


@overload_retried
def test_replan_with_phase2_contacts_runs_on_the_vehicles_and_abort_stops_them(server, tmp_path):
    require("dune")
    require("checker")
    _heard(server)
    plan = server.plans[1]
    ex, _ = _execute(server, plan)
    eid = ex["id"]
    # mid-way: once a survey is under way
    assert _until(lambda: any(v.get("action") == "survey" for v in _execution(server, eid)["vehicles"].values()),
                  120.0), _execution(server, eid)
    view = _execution(server, eid, steps=True)
    started = {st["task"] for st in view["steps"] if st["task"] and st["status"] != "pending"}
    remaining = [t for t in short_mission()["tasks"] if t["id"] not in started]
    contacts = [t for t in PHASE2["tasks"] if t["id"] in ("contact-3", "contact-7")]
    for _ in range(2):  # a solve that got no core before its deadline (`timeout`): the old plan goes on; again
        status, new, _ = server.request("POST", f"/api/executions/{eid}/replan",
                                        {"engine": "fleet", "time_limit_s": 10, "tasks": remaining + contacts},
                                        timeout=240)
        if new.get("status") != "timeout":
            break
    assert status == 201, new
    assert new["status"] == "solved", new
    _check_plan(server, new, tmp_path)
    view = _execution(server, eid)
    assert view["plan_id"] == new["id"] and view["status"] == "running", (
        view["status"], view.get("message"), server.request("GET", f"/api/executions/{eid}/events")[1][-12:])
    busy = {NAMES[st["vehicle"]] for st in new["steps"]}
    # the new plan is what the vehicles execute now (its exported ids start with the plan's id)
    ok = _until(lambda: all(x["plan"]["state"] == "EXECUTING" and x["plan"]["plan_id"].startswith(new["id"])
                            for n, x in _systems(server).items() if n in busy), 60.0)
    assert ok, _systems(server)
    assert _until(lambda: any(st["status"] != "pending" and st["plan_id"] == new["id"]
                              for st in _execution(server, eid, steps=True)["steps"]), 60.0)

    status, aborted, _ = server.request("POST", f"/api/executions/{eid}/abort", {})
    assert status == 200 and aborted["status"] == "aborted", aborted
    stopped = _until(lambda: all(x["plan"]["state"] != "EXECUTING" for n, x in _systems(server).items()
                                 if n in NAMES.values()), 30.0)
    assert stopped, _systems(server)


@overload_retried
def test_sigkill_mid_plan_then_restart_follows_it_to_done(server):
    require("dune")
    _heard(server)
    plan = server.plans[2]
    ex, _ = _execute(server, plan)
    eid = ex["id"]
    assert _until(lambda: any(st["status"] == "done" for st in _execution(server, eid, steps=True)["steps"]),
                  120.0)
    before = server.request("GET", f"/api/executions/{eid}/events")[1]
    server.kill()
    time.sleep(3.0)  # DUNE goes on alone
    server.start(wait=False)
    server.wait_healthy(180)
    ex = _wait_status(server, eid, 240.0)
    assert ex["status"] == "done", ex
    after = server.request("GET", f"/api/executions/{eid}/events")[1]
    # nothing stored is lost: what was stored before the kill is still there, in order
    kept = {e["seq"]: e for e in after}
    assert all(kept.get(e["seq"]) == e for e in before), "events stored before the SIGKILL changed"
    full = _execution(server, eid, steps=True)
    assert all(st["status"] == "done" for st in full["steps"]), full["steps"]
    assert {e["vehicle"] for e in after if e.get("kind") == "plan_completed"} == set(NAMES)
    assert _get(server, f"/api/plans/{plan['id']}") == plan
