"""The IMC link and fleet against the real DUNE of ../shared/dune (simulated LAUVs, loopback only).

Two DUNE at once, instances 3 and 4 (udp 127.0.0.1:6005 and :6006, lauv-noptilus-1 and -2), send
their telemetry to our link on 127.0.0.1:6101. A small mission near their start points (a CTD
sample ~130 m away and a communicate at the depot, each) runs in about a minute at x10. Every
DUNE started here is stopped by its PID in the fixture.
"""

from __future__ import annotations

import asyncio

import pytest
from dune_harness import TRANSIENT, start_vehicles, stop_vehicles
from requirements import require
from waiting import until

from pierside.core.planner import plan_mission
from pierside.execution.fleet import DispatchError, FleetOptions
from pierside.execution.imc_fleet import ImcFleet
from pierside.execution.imc_link import ImcLink
from pierside.models.mission import Mission

LINK = ("127.0.0.1", 6101)
VEHICLES = {3: ("lauv-noptilus-1", "noptilus-1", (-8.704, 41.186)),
            4: ("lauv-noptilus-2", "noptilus-2", (-8.7034, 41.1863))}
MULT = 10


@pytest.fixture(scope="module")
def dune(tmp_path_factory):
    require("dune")
    procs = start_vehicles([(k, name, lon, lat) for k, (name, _vid, (lon, lat)) in VEHICLES.items()],
                           f"{LINK[0]}:{LINK[1]}", MULT, tmp_path_factory.mktemp("dune"))
    try:
        yield procs
    finally:
        stop_vehicles(procs)


def mission() -> Mission:
    vehicles, tasks = [], []
    for _name, vid, (lon, lat) in VEHICLES.values():
        vehicles.append({"id": vid, "depot": [lon, lat], "speed_mps": 1.0, "battery_wh": 700, "move_w": 14,
                         "payloads": ["ctd"]})
        tasks.append({"id": f"ctd-{vid}", "type": "sample", "payload": "ctd", "point": [lon + 0.0014, lat - 0.0004]})
    return Mission.model_validate({"name": "dune-small", "vehicles": vehicles, "tasks": tasks,
                                   "settings": {"communicate_s": 20, "sample_s": 30}})


async def _dispatch(fleet: ImcFleet) -> list[str]:
    """Dispatch as an operator would: a refusal right after DUNE's start ("CPU usage is too high") is sent again."""
    refusals = []
    for _ in range(6):
        try:
            await fleet.dispatch()
            return refusals
        except DispatchError as e:
            if not any(w in e.reason for w in TRANSIENT):  # any other refusal fails at once
                raise
            refusals.append(e.reason)
            await asyncio.sleep(3.0)
    raise AssertionError(f"DUNE kept refusing: {refusals}")


def test_dune_runs_exported_plans_to_completion_and_stops(dune):
    require("dune")
    m = mission()
    plan = plan_mission(m, engine="fleet", time_limit_s=1.0, mission_id="m-dune").plan
    assert plan.status == "solved", plan.message
    assert {s.vehicle for s in plan.steps} == {"noptilus-1", "noptilus-2"}
    names = {vid: name for name, vid, _ in VEHICLES.values()}

    async def go():
        link = ImcLink(LINK, [("127.0.0.1", 6002 + k) for k in VEHICLES], 0x4F50)
        await link.start()
        try:
            assert await until(lambda: all(link.system_named(n) for n in names.values()), 30.0), link.stats
            systems = {vid: link.system_named(n) for vid, n in names.items()}
            assert systems["noptilus-1"].imc_id == 0x001A and systems["noptilus-2"].imc_id == 0x001B
            assert systems["noptilus-1"].address == "127.0.0.1:6005"
            for s in systems.values():
                assert await until(lambda s=s: s.position is not None and s.op_mode == "SERVICE", 30.0), s
                assert await until(lambda s=s: s.entities is not None, 15.0)
                assert "Daemon" in s.entities
            assert systems["noptilus-2"].position == pytest.approx(VEHICLES[4][2], abs=0.002)
            assert link.stats["skipped"] > 10 * link.stats["decoded"]  # DUNE's flood, dropped on the header

            opts = FleetOptions(kind="imc", time_scale=MULT, bindings=names)
            fleet = ImcFleet(plan, m, opts, link)
            await _dispatch(fleet)
            notices = fleet.drain_notices()
            assert sum(1 for n in notices if n["kind"] == "dispatched" and "plan loaded" in n["message"]) == 2, notices
            seen_steps: set[int] = set()

            def step():
                fleet.advance(0.0, 0.0)
                for e in fleet.drain_events():
                    if e["kind"] == "start":
                        seen_steps.add(e["step"])

            assert await until(lambda: fleet.done, 180.0, step), (fleet.vehicle_views(), fleet.failure)
            assert fleet.failure is None, fleet.failure
            assert seen_steps == set(range(len(plan.steps)))  # every step's maneuver reported by DUNE
            recs = list(fleet.records.values())
            assert all(r.status == "done" for r in recs), [r.to_dict() for r in recs]
            rows = {(r["vehicle"], r["action"]): r for r in fleet.discrepancy()}
            print("discrepancy on DUNE:", fleet.discrepancy())
            for vid in names:
                assert {(vid, "move"), (vid, "sample"), (vid, "communicate")} <= set(rows)
                # a communicate is a timed station keeping at the surface (+0.1 s in the runs)
                assert abs(rows[(vid, "communicate")]["mean_s"]) < 15.0, rows
            assert fleet.delivered() == {"ctd-noptilus-1", "ctd-noptilus-2"}
            assert sum(1 for n in fleet.drain_notices() if n["kind"] == "plan_completed") == 2
            # PlanControl "plan completed" may come a moment before the PlanControlState that says so
            assert await until(lambda: all(s.plan.last_outcome == "SUCCESS" and s.plan.state != "EXECUTING"
                                            for s in systems.values()), 10.0), [s.plan for s in systems.values()]

            # again, and STOP both once they run
            plan2 = plan.model_copy(update={"id": plan.id + "-2"})
            fleet2 = ImcFleet(plan2, m, opts, link)
            await _dispatch(fleet2)
            assert await until(lambda: all(s.plan.state == "EXECUTING" and s.plan.plan_id.startswith(plan2.id)
                                            for s in systems.values()), 20.0, lambda: fleet2.advance(0, 0))
            await fleet2.hold()
            assert fleet2.done
            assert await until(lambda: all(s.plan.state != "EXECUTING" for s in systems.values()), 20.0)
            assert any(r.status in ("abandoned", "cancelled") for r in fleet2.records.values())
        finally:
            await link.close()

    asyncio.run(go())
