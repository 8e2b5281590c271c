"""What a vehicle holds on board before its part starts (execution/imc_onboard.py): the limits derived
from its part and the chart, its part and the lost-comms plan in its plan database, each read back;
against the DUNE stand-in (tests/imc_standin.py) over loopback UDP, link on 127.0.0.1:6131 (this
file's ports: 6131-6139), and the derivation alone. tests/test_dune_onboard.py does it on DUNE.
"""

from __future__ import annotations

import asyncio
import hashlib
import math
import time

import imcpy
import pytest
from imc_standin import VehicleStandIn, small_mission
from waiting import until

from pierside.core.planner import plan_mission
from pierside.execution import imc_export, imc_onboard
from pierside.execution import maneuvers as mv
from pierside.execution.fleet import DispatchError, FleetOptions
from pierside.execution.imc_fleet import ImcFleet
from pierside.execution.imc_link import ImcLink
from pierside.models.execution import VehicleMessage
from pierside.models.mission import Mission
from pierside.models.plan import PlanDocument

LINK_PORT = 6131
OWN_ID = 0x4F50
ENTITIES = ("Daemon", "Attitude", "Path Control", "Operational Limits")


@pytest.fixture(scope="module")
def solved() -> tuple[PlanDocument, Mission]:
    mission = small_mission()
    plan = plan_mission(mission, engine="fleet", time_limit_s=1.0, mission_id="m-imc-onboard").plan
    assert plan.status == "solved", plan.message
    return plan, mission


def standin(name: str, imc_id: int, **kw) -> VehicleStandIn:
    return VehicleStandIn(name, imc_id, [("127.0.0.1", LINK_PORT)], noise_per_s=0.0, **kw)


async def _rig(*standins: VehicleStandIn) -> ImcLink:
    link = ImcLink(("127.0.0.1", LINK_PORT), [s.address for s in standins], OWN_ID)
    await link.start()
    for s in standins:
        s.start()
    assert await until(lambda: len(link.systems) == len(standins) and all(x.entities is not None
                                                                          for x in link.systems.values()))
    return link


def _inside(area: imc_onboard.Area, p: tuple[float, float]) -> bool:
    """DUNE's test (Monitors.OperationalLimits, orientation 0): |north| <= length/2, |east| <= width/2."""
    north = math.radians(p[1] - area.lat) * 6378137.0
    east = math.radians(p[0] - area.lon) * 6378137.0 * math.cos(math.radians(area.lat))
    return abs(north) <= area.length_m / 2 and abs(east) <= area.width_m / 2


def test_dispatch_holds_limits_and_plans_on_board_and_starts_the_part_by_id(solved):
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, entities=(*ENTITIES, "Lost Comms"))
        b = standin("auv-b", 0x0102, entities=ENTITIES)  # its lost-comms supervisor is off
        link = await _rig(a, b)
        try:
            fleet = ImcFleet(plan, mission, FleetOptions(kind="imc", time_scale=10,
                                                         bindings={"auv-1": "auv-a", "auv-2": "auv-b"}), link)
            await fleet.dispatch()
            notices = fleet.drain_notices()
            onboard = {n["vehicle"]: n for n in notices if n["kind"] == "onboard"}
            assert set(onboard) == {"auv-1", "auv-2"}, notices
            for n in onboard.values():  # what the execution stores and sends: the wire model
                VehicleMessage(execution_id="x", seq=1, **n)
            for vid, sb, supervisor in (("auv-1", a, True), ("auv-2", b, False)):
                ob = onboard[vid]["onboard"]
                pid = imc_export.plan_id_for(plan, vid)
                # started by id from its plan database: the spec it runs is the one it holds
                assert sb.specs and sb.specs[0][1] is sb.db[pid]
                assert [r[0] for r in sb.requests] == ["START"] and sb.requests[0][2] == pid
                assert ob["plan_id"] == pid
                assert ob["plan_md5"] == hashlib.md5(bytes(sb.db[pid].serialize_fields())).hexdigest()
                assert ob["limits_read_back"] == ob["limits_sent"]
                assert bytes(sb.limits.serialize_fields()) == bytes(
                    imc_onboard.to_message(imc_onboard.Limits(**{**ob["limits_sent"], "area": imc_onboard.Area(
                        **ob["limits_sent"]["area"])})).serialize_fields())
                derived = ob["limits_derived"]
                assert derived["max_depth_m"] == pytest.approx(3.0 + imc_onboard.DEPTH_MARGIN_M)  # CTD at 3 m
                assert derived["max_speed_mps"] is None  # DUNE's own: its simulation's waves beat any from the plan
                assert derived["min_altitude_m"] is None  # nothing at an altitude
                assert ob["limits_before"]["max_depth_m"] == 50.0  # what it had
                area = imc_onboard.Area(**derived["area"])
                mans = fleet.bound[vid].mans.values()
                assert all(_inside(area, p) for m in mans for p in [m.lonlat, *getattr(m, "points", [])])
                assert _inside(area, tuple(mission.vehicle(vid).start))
                assert ob["lost_comms_supervisor"] is supervisor
                assert ("lost_comms" in sb.db) is supervisor
                assert [(op, p) for op, _r, p in sb.db_requests] == [("SET", pid), ("GET", pid)] + (
                    [("SET", "lost_comms"), ("GET", "lost_comms")] if supervisor else [])
            lc = a.db["lost_comms"]
            kinds = [pm.data.msg_name for pm in lc.maneuvers]
            assert kinds == ["Goto", "StationKeeping"] and lc.start_man_id == "lc1-goto"
            depot = mission.vehicle("auv-1").depot
            for pm in lc.maneuvers:
                assert (math.degrees(pm.data.lon), math.degrees(pm.data.lat)) == pytest.approx(tuple(depot))
                assert pm.data.z == 0.0 and pm.data.z_units == imcpy.ZUnits.DEPTH
            assert lc.maneuvers[1].data.duration == 0  # keeps station until an operator takes over
            assert onboard["auv-1"]["onboard"]["lost_comms_point"] == pytest.approx(list(depot))
            assert "limits read back: max depth 5.0 m" in onboard["auv-1"]["message"]
            assert {n["kind"] for n in notices} >= {"onboard", "dispatched"}
        finally:
            await link.close()
            a.close()
            b.close()
    asyncio.run(go())


@pytest.mark.parametrize("fault, step", [
    ({"db_answer": False}, "plan database SET p-"),
    ({"db_refuse": "database is corrupt"}, "plan database SET p-"),
    ({"limits_answer": False}, "operational limits (GetOperationalLimits): no OperationalLimits"),
    ({"limits_skew": 1.0}, "operational limits: auv-b holds other operational limits than those sent"),
])
def test_a_vehicle_that_does_not_hold_its_part_is_a_dispatch_error_and_nothing_starts(solved, monkeypatch, fault,
                                                                                      step):
    """No answer, a refusal, limits said back otherwise: the dispatch fails in a few seconds, naming the
    vehicle and the step, and no vehicle was sent a START. (Broken once: with a failed step not
    raised, every case failed: the dispatch went on to the STARTs.)"""
    plan, mission = solved
    monkeypatch.setattr(imc_onboard, "STEP_DEADLINE_S", 2.0)

    async def go():
        a = standin("auv-a", 0x0101, entities=ENTITIES)
        b = standin("auv-b", 0x0102, entities=ENTITIES, **fault)
        link = await _rig(a, b)
        try:
            fleet = ImcFleet(plan, mission, FleetOptions(kind="imc", time_scale=10,
                                                         bindings={"auv-1": "auv-a", "auv-2": "auv-b"}), link)
            t0 = time.monotonic()
            with pytest.raises(DispatchError) as e:
                await fleet.dispatch()
            assert time.monotonic() - t0 < 2.0 * 3 + 3.0  # the steps' deadlines, not a hang
            assert e.value.vehicle == "auv-2" and e.value.system == "auv-b"
            assert e.value.reason.startswith(step), e.value.reason
            if "db_refuse" in fault:
                assert e.value.reason.endswith(": database is corrupt")
            assert a.requests == [] and b.requests == []  # no START to anyone
            notices = fleet.drain_notices()
            assert [n["vehicle"] for n in notices if n["kind"] == "dispatch_failed"] == ["auv-2"]
            assert [n["vehicle"] for n in notices if n["kind"] == "onboard"] == ["auv-1"]
            assert all(r.status != "running" for r in fleet.records.values())
        finally:
            await link.close()
            a.close()
            b.close()
    asyncio.run(go())


def test_start_by_id_of_a_plan_the_vehicle_does_not_hold_is_refused_in_its_words():
    async def go():
        a = standin("auv-a", 0x0101)
        link = await _rig(a)
        try:
            res = await link.start_plan_by_id("auv-a", "not-stored", deadline_s=3.0)
            assert not res.ok and res.answered and res.info == "plan load failed: undefined plan", res
            res = await link.plan_db("auv-a", "GET", "not-stored", deadline_s=3.0)
            assert not res.ok and res.answered and res.info == "undefined plan"
        finally:
            await link.close()
            a.close()
    asyncio.run(go())


# -- the derivation ------------------------------------------------------------------------------------
def _mission(**extra) -> Mission:
    lon, lat = -8.704, 41.186
    doc = {"name": "onboard", "vehicles": [{"id": "v", "depot": [lon, lat], "speed_mps": 1.2, "battery_wh": 700,
                                            "payloads": ["sidescan"], "min_depth_m": 2.0}],
           "tasks": [{"id": "s", "type": "sample", "payload": "sidescan", "point": [lon + 0.002, lat]}], **extra}
    return Mission.model_validate(doc)


def _mans(lon: float = -8.704, lat: float = 41.186) -> list[mv.Maneuver]:
    common = {"vehicle": "v", "action": "survey", "task": "s", "speed_mps": 1.2, "planned_start_s": 0.0,
              "planned_duration_s": 60.0}
    return [mv.Goto(man_id="001-s0-move", step=0, lon=lon + 0.002, lat=lat, z=3.0, z_units="DEPTH", **common),
            mv.FollowPath(man_id="002-s1-survey", step=1, lon=lon + 0.002, lat=lat, z=5.0, z_units="ALTITUDE",
                          points=[(lon + 0.002, lat), (lon + 0.004, lat + 0.001)], **common)]


def test_limits_of_a_part_at_an_altitude_come_from_the_chart_or_are_left_to_the_vehicle():
    lon, lat = -8.704, 41.186
    soundings = [[lon + dx, lat + dy, 20.0 + 100 * dx] for dx in (-0.01, 0.0, 0.01) for dy in (-0.01, 0.01)]
    charted = _mission(depth={"soundings": soundings})
    chart = imc_onboard.chart_of(charted)
    lim, notes = imc_onboard.derive_limits(charted, "v", _mans(), chart=chart)
    # the water deepens eastwards: the survey's deepest is at its east end
    deepest = float(chart.depth_at([chart.frame.to_xy((lon + 0.004, lat + 0.001))])[0])
    assert lim.max_depth_m == pytest.approx(deepest - 5.0 + imc_onboard.CHART_DEPTH_MARGIN_M, abs=0.01)
    assert lim.min_altitude_m == pytest.approx(0.5)  # half of min(5 m altitude, the 1 m kept at a depth)
    assert lim.max_speed_mps is None and any(n.startswith("no max speed") for n in notes)
    assert any(n.startswith("max depth") for n in notes)

    bare = _mission()
    lim2, notes2 = imc_onboard.derive_limits(bare, "v", _mans())
    assert lim2.max_depth_m is None and any("no max depth derived" in n for n in notes2)
    before = imc_onboard.Limits(max_depth_m=50.0, max_vrate_mps=0.8)
    sent = imc_onboard.merge(lim2, before)
    assert sent.max_depth_m == 50.0 and sent.max_vrate_mps == 0.8 and sent.area == lim2.area
    # and what DUNE would say back of them is them, at its fp32 precision
    msg = imc_onboard.to_message(sent)
    said = imcpy.Packet.deserialize(bytes(imcpy.Packet.serialize(msg)))
    got = imc_onboard.from_message({k: getattr(said, k) for k in ("mask", "max_depth", "min_altitude", "max_altitude",
                                                                   "min_speed", "max_speed", "max_vrate", "lat", "lon",
                                                                   "orientation", "width", "length")})
    assert imc_onboard.differences(sent, got) == []
    assert imc_onboard.differences(sent, imc_onboard.merge(imc_onboard.Limits(max_depth_m=4.0), None)) != []


def test_the_lost_comms_point_is_the_depot_unless_the_chart_forbids_it_there():
    lon, lat = -8.704, 41.186
    # 1 m of water at the depot, 10 m further east: the vehicle needs 2 m
    soundings = [[lon - 0.001, lat - 0.001, 1.0], [lon - 0.001, lat + 0.001, 1.0], [lon + 0.0005, lat, 1.0],
                 [lon + 0.0015, lat - 0.001, 10.0], [lon + 0.0015, lat + 0.001, 10.0], [lon + 0.006, lat, 10.0]]
    shallow = _mission(depth={"soundings": soundings})
    point, why = imc_onboard.lost_comms_point(shallow, "v", _mans(), imc_onboard.chart_of(shallow))
    assert point == pytest.approx((lon + 0.002, lat)) and "nearest its depot" in why
    point2, why2 = imc_onboard.lost_comms_point(_mission(), "v", _mans())
    assert point2 == (lon, lat) and why2 == "its depot"
