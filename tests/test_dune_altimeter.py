"""A vehicle without an altimeter on the real DUNE: lauv-xplore-1 started with `--altimeter false`
(the stock Xplore configuration), instance 0 (udp 127.0.0.1:6002), telemetry to our link on
127.0.0.1:6001. What happens today, measured: a plan whose maneuvers keep a depth (CTD samples,
moves, communicates) runs to "plan completed"; a plan with an ALTITUDE maneuver (a sidescan
survey: the export flies it at the payload's altitude) is accepted ("plan loaded") and then fails
at that maneuver with DUNE's words "Attitude: no valid altitude measurements", which the
execution's failure carries. The mission model has no altimeter capability yet (another branch
adds `altimeter: false`): nothing says so before dispatch. The DUNE is stopped by its PID.
"""

from __future__ import annotations

import asyncio
import subprocess

import pytest
from requirements import DUNE_DIR, require
from test_dune_link import _dispatch, _until

from pierside.core.planner import plan_mission
from pierside.execution.fleet import FleetOptions
from pierside.execution.imc_fleet import ImcFleet
from pierside.execution.imc_link import ImcLink
from pierside.models.mission import Mission

LINK = ("127.0.0.1", 6001)
DEPOT = (-8.7034, 41.1863)
MULT = 10
NAME = "lauv-xplore-1"


@pytest.fixture(scope="module")
def xplore(tmp_path_factory):
    require("dune")
    work = tmp_path_factory.mktemp("dune-xplore")
    lon, lat = DEPOT
    with open(work / "dune.log", "wb") as log:
        proc = subprocess.Popen(
            [str(DUNE_DIR / "start-dune"), "--vehicle", NAME, "--instance", "0", "--peer", f"{LINK[0]}:{LINK[1]}",
             "--lat", str(lat), "--lon", str(lon), "--mult", str(MULT), "--altimeter", "false",
             "--workdir", str(work / "run")], stdout=log, stderr=subprocess.STDOUT)
    try:
        yield proc
    finally:
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def _mission(with_survey: bool) -> Mission:
    lon, lat = DEPOT
    tasks = [{"id": "ctd-1", "type": "sample", "payload": "ctd", "point": [lon + 0.0012, lat - 0.0010]}]
    if with_survey:  # a small sidescan box in ~12 m of DUNE's water, flown at the sidescan's altitude
        x, y = lon + 0.0012, lat - 0.0016
        tasks.append({"id": "box-1", "type": "survey", "payload": "sidescan", "area": {"type": "Polygon", "coordinates": [
            [[x, y], [x + 0.0006, y], [x + 0.0006, y + 0.0003], [x, y + 0.0003], [x, y]]]}})
    return Mission.model_validate({
        "name": "xplore-no-altimeter",
        "vehicles": [{"id": "xplore-1", "depot": list(DEPOT), "speed_mps": 1.0, "battery_wh": 700, "move_w": 14,
                      "payloads": ["ctd", "sidescan"]}],
        "tasks": tasks, "settings": {"communicate_s": 20, "sample_s": 30}})


def _plan(m: Mission, mission_id: str):
    plan = plan_mission(m, engine="fleet", time_limit_s=5.0, mission_id=mission_id).plan
    assert plan.status == "solved", plan.message
    return plan


def test_without_altimeter_depth_plans_complete_altitude_plans_fail_in_dunes_words(xplore):
    require("dune")

    async def go():
        link = ImcLink(LINK, [("127.0.0.1", 6002)], 0x4F50)
        await link.start()
        try:
            assert await _until(lambda: link.system_named(NAME) is not None, 30.0), link.stats
            s = link.system_named(NAME)
            assert await _until(lambda: s.position is not None and s.op_mode == "SERVICE", 30.0), s
            opts = FleetOptions(kind="imc", time_scale=MULT, bindings={"xplore-1": NAME})

            # 1. depth only (the CTD sample keeps the transit depth): completed
            m1 = _mission(with_survey=False)
            plan1 = _plan(m1, "m-xplore-1")
            assert all(st.action != "survey" for st in plan1.steps)
            fleet = ImcFleet(plan1, m1, opts, link)
            await _dispatch(fleet)
            assert await _until(lambda: fleet.done, 150.0, lambda: fleet.advance(0, 0)), fleet.vehicle_views()
            assert fleet.failure is None, fleet.failure
            assert all(r.status == "done" for r in fleet.records.values())
            assert await _until(lambda: s.plan.state != "EXECUTING", 10.0)

            # 2. a sidescan survey, flown at an ALTITUDE: loaded, then refused in DUNE's words at that maneuver
            m2 = _mission(with_survey=True)
            plan2 = _plan(m2, "m-xplore-2")
            survey = next(i for i, st in enumerate(plan2.steps) if st.action == "survey")
            fleet2 = ImcFleet(plan2, m2, opts, link)
            await _dispatch(fleet2)
            notices = fleet2.drain_notices()
            assert any(n["kind"] == "dispatched" and "plan loaded" in n["message"] for n in notices), notices
            assert await _until(lambda: fleet2.done, 150.0, lambda: fleet2.advance(0, 0)), fleet2.vehicle_views()
            assert fleet2.failure is not None and "no valid altitude measurements" in fleet2.failure, fleet2.failure
            rec = fleet2.records[(0, survey)]
            assert rec.status != "done", rec.to_dict()  # the survey was not flown
            print("xplore-1 without altimeter:", fleet2.failure, [r.to_dict()["status"] for r in fleet2.records.values()])
        finally:
            await link.close()

    asyncio.run(go())
