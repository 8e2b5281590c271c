"""Issue 20 on real DUNE through the REST API: the vehicles' own clock, the pre-flight check, no vehicle
left unwatched, emergency abort.

Two DUNE (lauv-noptilus-1 and -2, instances 10 and 11: udp 127.0.0.1:6012 and :6013, x10, each at its
mission vehicle's depot) send their telemetry to a real Pierside server (`python -m pierside.api` as a
subprocess, IMC on 127.0.0.1:6421) and to a passive watcher of the test's own (127.0.0.1:6422,
`dune_harness.Watch`) that keeps what DUNE said of its plans in DUNE's own clock: the test holds the
execution against that, not against anything Pierside computed. The mission is a CTD sample ~130 m
from each depot and a communicate at the depot (about a minute a run at x10). Every DUNE and server
started here is stopped by its PID in the fixtures. Loopback only.
"""

from __future__ import annotations

import statistics
import time

import pytest
from dune_harness import TRANSIENT, Watch, check_overload, overload_retried, start_vehicles, stop_vehicles
from requirements import require
from test_server_process import Server
from waiting import get_ok as _get
from waiting import poll as _until

MULT = 10
LINK = "127.0.0.1:6421"
WATCH_PORT = 6422
VEHICLES = {10: ("lauv-noptilus-1", "noptilus-1", (-8.704, 41.186), 0x001A),
            11: ("lauv-noptilus-2", "noptilus-2", (-8.7034, 41.1863), 0x001B)}
NAMES = {vid: name for name, vid, _, _ in VEHICLES.values()}
IDS = {vid: imc for _, vid, _, imc in VEHICLES.values()}
TOKEN = "dune-safety-test-token-" + "s" * 20


def mission(entities: bool = True, far: bool = False) -> dict:
    """`entities`: the vehicles switch no entity (a simulated DUNE has no CTD: `{"ctd": null}`); else the
    CTD entity of a real LAUV, which DUNE's simulation lacks. `far`: noptilus-2's depot 1 km off where
    its DUNE is."""
    vehicles, tasks = [], []
    for _name, vid, (lon, lat), _ in VEHICLES.values():
        depot = [lon, lat + 0.009] if far and vid == "noptilus-2" else [lon, lat]
        v = {"id": vid, "depot": depot, "speed_mps": 1.0, "battery_wh": 700, "move_w": 14, "payloads": ["ctd"]}
        if entities:
            v["entities"] = {"ctd": None}
        vehicles.append(v)
        tasks.append({"id": f"ctd-{vid}", "type": "sample", "payload": "ctd",
                      "point": [depot[0] + 0.0014, depot[1] - 0.0004]})
    return {"name": "dune-safety", "vehicles": vehicles, "tasks": tasks,
            "settings": {"communicate_s": 20, "sample_s": 30}}


def _plan(s: Server, doc: dict) -> dict:
    status, created, _ = s.request("POST", "/api/missions", doc)
    assert status == 201, created
    for _ in range(2):  # a solve that got no core before its deadline: again
        status, plan, _ = s.request("POST", f"/api/missions/{created['id']}/plans",
                                    {"engine": "fleet", "time_limit_s": 20}, timeout=240)
        if plan.get("status") != "timeout":
            break
    assert status == 201 and plan["status"] == "solved", plan
    return plan


@pytest.fixture(scope="module")
def watch():
    require("dune")
    w = Watch(WATCH_PORT)
    try:
        yield w
    finally:
        w.close()


@pytest.fixture(scope="module")
def server(tmp_path_factory, watch):
    """The server, its plans made before the DUNE load the machine, then the DUNE."""
    require("dune")
    data = tmp_path_factory.mktemp("dune-safety") / "data"
    s = Server(data, PIERSIDE_OPERATOR_TOKEN=TOKEN, PIERSIDE_IMC_BIND=LINK,
               PIERSIDE_IMC_PEERS=",".join(f"127.0.0.1:{6002 + k}" for k in VEHICLES))
    procs: list = []
    try:
        s.start(wait=False)
        s.wait_healthy(180)
        s.plans = {"clean": [_plan(s, mission()) for _ in range(2)], "ctd": _plan(s, mission(entities=False)),
                   "far": _plan(s, mission(far=True))}
        procs = start_vehicles([(k, name, lon, lat) for k, (name, _vid, (lon, lat), _) in VEHICLES.items()], LINK,
                               MULT, tmp_path_factory.mktemp("dune-safety-run"), more_peers=(watch.address,))
        yield s
    finally:
        stop_vehicles(procs)
        s.cleanup()


def _ready(s: Server) -> dict[str, dict]:
    """Both heard in SERVICE, READY, with a fix and a measured clock."""
    def ok():
        sy = {x["name"]: x for x in _get(s, "/api/systems")}
        good = all(n in sy and sy[n]["position"] and sy[n]["op_mode"] == "SERVICE" and sy[n]["plan"]["state"] == "READY"
                   and sy[n]["gps"] and sy[n]["gps"]["valid_pos"] and sy[n]["clock_rate"] for n in NAMES.values())
        return sy if good else None
    sy = _until(ok, 240.0)
    assert sy, _get(s, "/api/systems")
    return sy


def _dispatch(s: Server, plan: dict, body: dict) -> dict:
    """POST as an operator would: DUNE's early refusals are answered by sending again."""
    said = []
    for _ in range(8):
        status, ex, _ = s.request("POST", f"/api/plans/{plan['id']}/executions", body)
        if status == 201:
            return ex
        assert status == 409 and any(w in ex["detail"] for w in TRANSIENT), (status, ex)
        said.append(ex["detail"])
        time.sleep(3.0)
    raise AssertionError(f"DUNE kept refusing: {said}")


def _wait_over(s: Server, eid: str, timeout: float = 300.0) -> dict:
    ex = _until(lambda: (x := _get(s, f"/api/executions/{eid}?steps=true"))["status"] != "running" and x, timeout, 1.0)
    assert ex, _get(s, f"/api/executions/{eid}")
    return check_overload(ex)


def test_preflight_on_dune_passes_and_a_vehicle_off_its_start_is_refused(server):
    require("dune")
    sy = _ready(server)
    plan = server.plans["clean"][0]
    status, rep, _ = server.request("POST", f"/api/plans/{plan['id']}/preflight", {"fleet": "imc", "vehicles": NAMES})
    assert status == 200, rep
    for v in rep["vehicles"]:
        print(v["vehicle"], [(i["item"], i["status"], i["message"]) for i in v["items"]])
    assert rep["status"] == "pass" and not rep["warnings"] and not rep["failures"], rep
    for v in rep["vehicles"]:
        items = {i["item"]: i for i in v["items"]}
        # DUNE's simulation sends no FuelLevel; this mission has no chart: both said, neither blocks
        assert {k for k, i in items.items() if i["status"] != "pass"} == {"fuel", "chart"}
        assert items["fuel"]["status"] == "not_reported" and items["chart"]["status"] == "not_reported"
        assert items["clock"]["value"] == pytest.approx(MULT, rel=0.03) and items["clock"]["unit"] == "x"
        assert items["gps"]["value"] >= 6 and items["position"]["value"] < 20
        assert items["op_mode"]["message"] == "SERVICE" and items["heard"]["value"] < 3
    assert all(sy[n]["clock_rate"] == pytest.approx(MULT, rel=0.03) for n in NAMES.values())

    far = server.plans["far"]
    status, ex, _ = server.request("POST", f"/api/plans/{far['id']}/executions", {"fleet": "imc", "vehicles": NAMES})
    assert status == 409, ex
    assert "pre-flight check failed: noptilus-2 (lauv-noptilus-2) position: " in ex["detail"], ex
    assert "noptilus-1 (lauv-noptilus-1)" not in ex["detail"]
    assert all(x["plan"]["state"] == "READY" for x in _get(server, "/api/systems")
               if x["name"] in NAMES.values())  # nothing was sent


def _dune_steps(watch: Watch, plan: dict, vid: str, t0: float) -> dict[int, tuple[float, float]]:
    """Each step of the vehicle's part as DUNE's own PlanControlState said it: (start, end) in its clock
    since `t0`, a step from its first maneuver to the next step's first maneuver or the plan's end."""
    from pierside.execution.imc_fleet import step_of

    prefix = f"{plan['id']}-{vid}"
    mans = watch.maneuvers(IDS[vid], prefix)
    end = watch.answer(IDS[vid], prefix, "plan completed")
    assert end is not None, watch.answers.get(IDS[vid])
    firsts: list[tuple[int, float]] = []
    for ts, man in mans:
        k = step_of(man)
        if k is not None and (not firsts or firsts[-1][0] != k):
            firsts.append((k, ts - t0))
    return {k: (t, firsts[i + 1][1] if i + 1 < len(firsts) else end - t0) for i, (k, t) in enumerate(firsts)}


@overload_retried
def test_the_contracts_body_alone_is_timed_by_dunes_own_clock(server, watch):
    """Dispatched with the contract's body alone (no time_scale: its default is the simulator's 60), the
    execution's makespan and every step are DUNE's own clock. (Broken once, with wall seconds times
    time_scale: the makespan came out 6x DUNE's.)"""
    require("dune")
    _ready(server)
    plan = server.plans["clean"][1]
    wall0 = time.time()
    ex = _dispatch(server, plan, {"fleet": "imc", "vehicles": NAMES})
    eid = ex["id"]
    assert ex["time_scale"] is None and ex["preflight"]["status"] == "pass", ex
    ex = _wait_over(server, eid)
    wall1 = time.time()
    assert ex["status"] == "done", ex
    assert {c["rate"] for c in ex["clocks"].values()} and all(c["rate"] == pytest.approx(MULT, rel=0.03)
                                                             for c in ex["clocks"].values()), ex["clocks"]
    ends, steps_pierside, steps_dune = {}, [], []
    for vid in NAMES:
        prefix = f"{plan['id']}-{vid}"
        loaded = watch.answer(IDS[vid], prefix, "plan loaded")
        completed = watch.answer(IDS[vid], prefix, "plan completed")
        assert loaded is not None and completed is not None, watch.answers.get(IDS[vid])
        dune_part = completed - loaded
        mine = [st for st in ex["steps"] if st["vehicle"] == vid]
        ours = max(st["actual_end_s"] for st in mine)
        ends[vid] = (ours, dune_part)
        print(f"{vid}: its part ended at {ours:.1f} s by the execution, {dune_part:.1f} s by DUNE's clock "
              f"(plan loaded -> plan completed); dispatched at {ex['clocks'][vid]['dispatched_at']:.2f}, "
              f"DUNE said plan loaded at {loaded:.2f}")
        assert ours == pytest.approx(dune_part, rel=0.01)
        dune = _dune_steps(watch, plan, vid, loaded)
        for st in mine:
            d0, d1 = dune[st["step"]]
            steps_pierside.append((vid, st["action"], st["actual_end_s"] - st["actual_start_s"] - st["planned_duration_s"]))
            steps_dune.append((vid, st["action"], d1 - d0 - st["planned_duration_s"]))
            assert st["actual_start_s"] == pytest.approx(d0, abs=max(1.0, 0.01 * d0)), (st, d0)
            assert st["actual_end_s"] == pytest.approx(d1, abs=max(1.0, 0.01 * d1)), (st, d1)
    dune_makespan = max(d for _, d in ends.values())
    print(f"makespan: {ex['actual_makespan_s']:.1f} s by the execution, {dune_makespan:.1f} s by DUNE's clock, "
          f"planned {plan['makespan_s']:.1f} s; wall x60 would have said {(wall1 - wall0) * 60:.0f} s")
    assert ex["actual_makespan_s"] == pytest.approx(dune_makespan, rel=0.01)
    # Table I: the execution's rows are the means DUNE's own times give
    rows = {(r["vehicle"], r["action"]): r for r in ex["discrepancy"]}
    for key in rows:
        dune_mean = statistics.fmean(d for v, a, d in steps_dune if (v, a) == key)
        print("Table I", key, "execution", rows[key]["mean_s"], "DUNE", round(dune_mean, 2))
        assert rows[key]["mean_s"] == pytest.approx(dune_mean, abs=1.0)


@overload_retried
def test_a_warning_is_confirmed_and_recorded_then_a_failed_part_leaves_the_other_watched(server, watch):
    """Its CTD entity missing on DUNE is a warning: refused without confirmation, sent with it (recorded
    with who confirmed). Mid-plan noptilus-1 is aborted from another console (DUNE fails its plan "got
    abort request"): the execution says so at once and follows noptilus-2 to the end of its part, then
    ends `failed`."""
    require("dune")
    _ready(server)
    plan = server.plans["ctd"]
    body = {"fleet": "imc", "vehicles": NAMES}
    status, ex, _ = server.request("POST", f"/api/plans/{plan['id']}/executions", body)
    assert status == 409 and "pre-flight warnings need the operator's confirmation" in ex["detail"], ex
    assert "noptilus-1 (lauv-noptilus-1) entities: no entity CTD" in ex["detail"]
    ex = _dispatch(server, plan, {**body, "confirm_warnings": True, "confirmed_by": "pier operator"})
    eid = ex["id"]
    assert ex["preflight"]["confirmed_by"] == "pier operator"
    events = _get(server, f"/api/executions/{eid}/events")
    assert "warnings confirmed by pier operator" in events[0]["message"] and events[0]["kind"] == "preflight"

    # noptilus-1 once its first step ended
    assert _until(lambda: any(st["status"] == "done" and st["vehicle"] == "noptilus-1"
                              for st in _get(server, f"/api/executions/{eid}?steps=true")["steps"]), 120.0)
    watch.abort(10, IDS["noptilus-1"])
    t_abort = time.monotonic()
    alert = _until(lambda: next((e for e in _get(server, f"/api/executions/{eid}/events")
                                 if e["type"] == "alert" and e["vehicle"] == "noptilus-1"), None), 30.0, 0.2)
    assert alert, _get(server, f"/api/executions/{eid}/events")[-5:]
    print(f"alert {time.monotonic() - t_abort:.1f} s after the abort: {alert['message']}")
    assert "noptilus-1 (lauv-noptilus-1) failed its part" in alert["message"] and "abort request" in alert["message"]
    view = _get(server, f"/api/executions/{eid}")
    assert view["status"] == "running" and view["vehicles"]["noptilus-1"]["status"] == "failed"
    assert view["vehicles"]["noptilus-2"]["status"] == "active"
    ex = _wait_over(server, eid)
    assert ex["status"] == "failed" and ex["message"].startswith("noptilus-1 (lauv-noptilus-1): "), ex["message"]
    assert all(st["status"] == "done" for st in ex["steps"] if st["vehicle"] == "noptilus-2"), ex["steps"]
    events = _get(server, f"/api/executions/{eid}/events")
    order = [(e["type"], e.get("kind"), e.get("vehicle")) for e in events]
    assert order.index(("alert", None, "noptilus-1")) < order.index(("vehicle", "plan_completed", "noptilus-2"))
    assert order[-1][0] == "done"


def test_emergency_abort_on_dune_stops_and_surfaces_the_vehicle(server):
    require("dune")
    # right after a plan DUNE's fix may be invalid a while (a pre-flight fail): wait for it as an operator would
    t0 = time.monotonic()
    _ready(server)
    print(f"ready for the next dispatch after {time.monotonic() - t0:.1f} s")
    plan = server.plans["clean"][0]
    # noptilus-1 was left where the abort found it: off its start, a warning to confirm
    ex = _dispatch(server, plan, {"fleet": "imc", "vehicles": NAMES, "confirm_warnings": True,
                                  "confirmed_by": "pier operator"})
    eid = ex["id"]
    sys_of = lambda: {x["name"]: x for x in _get(server, "/api/systems")}  # noqa: E731
    assert _until(lambda: all(x["plan"]["state"] == "EXECUTING" and x["depth_m"] > 1.0
                              for n, x in sys_of().items() if n in NAMES.values()), 120.0), sys_of()
    status, view, _ = server.request("POST", f"/api/executions/{eid}/emergency-abort", {"vehicles": ["noptilus-2"]})
    assert status == 200 and view["status"] == "running", view
    assert view["vehicles"]["noptilus-2"]["status"] == "aborted"
    events = _get(server, f"/api/executions/{eid}/events")
    ab = [e for e in events if e.get("kind") == "emergency_abort"]
    assert [e["vehicle"] for e in ab] == ["noptilus-2"] and "abort request" in ab[0]["message"], ab
    print("emergency abort:", ab[0]["message"])
    t0 = time.monotonic()
    n1 = sys_of()["lauv-noptilus-1"]
    assert n1["plan"]["state"] == "EXECUTING", n1  # the other runs on
    view = _get(server, f"/api/executions/{eid}")
    assert view["status"] == "running" and view["message"] is None, (view["status"], view["message"], {k: v["status"] for k, v in view["vehicles"].items()})
    status, view, _ = server.request("POST", f"/api/executions/{eid}/emergency-abort", {})
    assert status == 200 and view["status"] == "aborted", view
    assert _until(lambda: all(x["plan"]["state"] != "EXECUTING" for n, x in sys_of().items() if n in NAMES.values()),
                  30.0)
    assert _until(lambda: all(sys_of()[n]["depth_m"] < 0.5 for n in NAMES.values()), 60.0, 0.2), sys_of()
    print(f"both at the surface {time.monotonic() - t0:.1f} s (wall) after the first abort was answered")
    events = _get(server, f"/api/executions/{eid}/events")
    assert {e["vehicle"] for e in events if e.get("kind") == "emergency_abort"} == set(NAMES)
    assert events[-1]["type"] == "done" and events[-1]["status"] == "aborted"
