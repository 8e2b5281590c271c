"""The IMC link and fleet against the real DUNE of ../shared/dune (a simulated LAUV, loopback only).

DUNE instance 3 (udp 127.0.0.1:6005) sends its telemetry to our link on 127.0.0.1:6101. A small
mission near its start point (a CTD sample ~130 m away and a communicate at the depot) runs in
well under a minute at x10. Every DUNE started here is stopped by its PID in the fixture.
"""

from __future__ import annotations

import asyncio
import subprocess
import time

import pytest

from requirements import DUNE_DIR, require
from pierside.core.planner import plan_mission
from pierside.execution.fleet import DispatchError, FleetOptions
from pierside.execution.imc_fleet import ImcFleet
from pierside.execution.imc_link import ImcLink
from pierside.models.mission import Mission

LINK = ("127.0.0.1", 6101)
INSTANCE = 3
DUNE_UDP = ("127.0.0.1", 6002 + INSTANCE)
MULT = 10
DEPOT = (-8.704, 41.186)


@pytest.fixture(scope="module")
def dune(tmp_path_factory):
    require("dune")
    work = tmp_path_factory.mktemp("dune")
    log = open(work / "dune.log", "wb")
    proc = subprocess.Popen([str(DUNE_DIR / "start-dune"), "--vehicle", "lauv-noptilus-1", "--instance", str(INSTANCE),
                             "--peer", f"{LINK[0]}:{LINK[1]}", "--lat", str(DEPOT[1]), "--lon", str(DEPOT[0]),
                             "--mult", str(MULT), "--workdir", str(work / "run")], stdout=log, stderr=subprocess.STDOUT)
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        log.close()


def mission() -> Mission:
    return Mission.model_validate({
        "name": "dune-small",
        "vehicles": [{"id": "noptilus-1", "depot": list(DEPOT), "speed_mps": 1.0, "battery_wh": 700, "move_w": 14,
                      "payloads": ["ctd"]}],
        "tasks": [{"id": "ctd-near", "type": "sample", "payload": "ctd", "point": [DEPOT[0] + 0.0014, DEPOT[1] - 0.0004]}],
        "settings": {"communicate_s": 20, "sample_s": 30},
    })


async def _until(cond, timeout, step=None) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if step is not None:
            step()
        if cond():
            return True
        await asyncio.sleep(0.1)
    return cond()


async def _dispatch(fleet: ImcFleet) -> list[str]:
    """Dispatch as an operator would: a refusal right after DUNE's start ("CPU usage is too high") is sent again."""
    refusals = []
    for _ in range(6):
        try:
            await fleet.dispatch()
            return refusals
        except DispatchError as e:
            refusals.append(e.reason)
            await asyncio.sleep(3.0)
    raise AssertionError(f"DUNE kept refusing: {refusals}")


def test_dune_runs_an_exported_plan_to_completion_and_stops(dune):
    m = mission()
    plan = plan_mission(m, engine="fleet", time_limit_s=1.0, mission_id="m-dune").plan
    assert plan.status == "solved", plan.message

    async def go():
        link = ImcLink(LINK, [DUNE_UDP], 0x4F50)
        await link.start()
        try:
            assert await _until(lambda: link.system_named("lauv-noptilus-1") is not None, 30.0), link.stats
            s = link.system_named("lauv-noptilus-1")
            assert s.imc_id == 0x001A and s.address == f"{DUNE_UDP[0]}:{DUNE_UDP[1]}"
            assert await _until(lambda: s.position is not None and s.op_mode == "SERVICE", 30.0), (s.op_mode, s)
            assert s.position == pytest.approx(DEPOT, abs=0.002)
            assert link.stats["skipped"] > 10 * link.stats["decoded"]  # DUNE's flood, dropped on the header
            assert await _until(lambda: s.entities is not None, 15.0)
            assert "Daemon" in s.entities

            opts = FleetOptions(kind="imc", time_scale=MULT, bindings={"noptilus-1": "lauv-noptilus-1"})
            fleet = ImcFleet(plan, m, opts, link)
            await _dispatch(fleet)
            notices = fleet.drain_notices()
            assert any(n["kind"] == "dispatched" and "plan loaded" in n["message"] for n in notices), notices
            seen_steps: set[int] = set()

            def step():
                fleet.advance(0.0, 0.0)
                for e in fleet.drain_events():
                    if e["kind"] == "start":
                        seen_steps.add(e["step"])

            assert await _until(lambda: fleet.done, 150.0, step), (fleet.vehicle_views(), s.plan, fleet.failure)
            assert fleet.failure is None, fleet.failure
            assert seen_steps == set(range(len(plan.steps)))  # every step's maneuver reported by DUNE
            recs = list(fleet.records.values())
            assert all(r.status == "done" for r in recs), [r.to_dict() for r in recs]
            rows = {(r["vehicle"], r["action"]): r for r in fleet.discrepancy()}
            assert {("noptilus-1", "move"), ("noptilus-1", "sample"), ("noptilus-1", "communicate")} <= set(rows)
            # DUNE's durations, in DUNE's time: a communicate is a timed station keeping (+0.1 s in the issue)
            assert abs(rows[("noptilus-1", "communicate")]["mean_s"]) < 15.0, rows
            assert fleet.delivered() == {"ctd-near"}
            assert any(n["kind"] == "plan_completed" for n in fleet.drain_notices())
            assert s.plan.last_outcome == "SUCCESS" and s.plan.state != "EXECUTING"

            # again, and STOP once it runs
            plan2 = plan.model_copy(update={"id": plan.id + "-2"})
            fleet2 = ImcFleet(plan2, m, opts, link)
            await _dispatch(fleet2)
            assert await _until(lambda: s.plan.state == "EXECUTING" and s.plan.plan_id.startswith(plan2.id), 20.0,
                                lambda: fleet2.advance(0, 0))
            await fleet2.hold()
            assert fleet2.done
            assert await _until(lambda: s.plan.state != "EXECUTING", 20.0), s.plan
            assert any(r.status in ("abandoned", "cancelled") for r in fleet2.records.values())
        finally:
            await link.close()

    asyncio.run(go())
