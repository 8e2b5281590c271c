"""Issue 20 on the IMC stand-in (tests/imc_standin.py): the vehicles' own clock times an execution, the
pre-flight check (each item's fail path, the gate, the confirmation, the route and the CLI), no vehicle
left unwatched, a lost contact's alert, stop and emergency abort. The same on real DUNE:
tests/test_dune_safety.py."""

from __future__ import annotations

import asyncio
import contextlib
import re
import threading
import time
from collections.abc import AsyncIterator
from typing import Any

import pytest
from imc_standin import VehicleStandIn, free_udp_port, small_mission
from waiting import until

from pierside.core.planner import plan_mission
from pierside.execution import imc_export, preflight
from pierside.execution.fleet import FleetOptions
from pierside.execution.fleets import Fleets
from pierside.execution.imc_fleet import ImcFleet, step_of
from pierside.execution.imc_link import ImcLink
from pierside.execution.manager import ExecutionManager
from pierside.execution.preflight import PreflightError
from pierside.models.execution import EXECUTION_MESSAGES
from pierside.models.mission import Mission
from pierside.models.plan import PlanDocument
from pierside.store.sqlite import SqliteStore

LINK_PORT = 6121  # 6121-6129 are this file's
OWN_ID = 0x4F52
HEALTHY = ("Daemon", "Attitude", "Path Control", "CTD")


@pytest.fixture(scope="module")
def solved() -> tuple[PlanDocument, Mission]:
    mission = small_mission()
    plan = plan_mission(mission, engine="fleet", time_limit_s=1.0, mission_id="m-imc-safety").plan
    assert plan.status == "solved", plan.message
    assert {s.vehicle for s in plan.steps} == {"auv-1", "auv-2"}
    return plan, mission


DEPOTS = {"auv-a": (41.186, -8.704), "auv-b": (41.1863, -8.7034)}  # (lat, lon) of auv-1's and auv-2's depots


def standin(name: str, imc_id: int, port: int = LINK_PORT, **kw: Any) -> VehicleStandIn:
    """A stand-in at its plan vehicle's depot, with the CTD entity its part switches."""
    kw.setdefault("entities", HEALTHY)
    kw.setdefault("lat", DEPOTS[name][0])
    kw.setdefault("lon", DEPOTS[name][1])
    return VehicleStandIn(name, imc_id, [("127.0.0.1", port)], **kw)


def bindings() -> dict[str, str]:
    return {"auv-1": "auv-a", "auv-2": "auv-b"}


@contextlib.asynccontextmanager
async def rig(*standins: VehicleStandIn, port: int = LINK_PORT, clocks: bool = True) -> AsyncIterator[ImcLink]:
    """The stand-ins and a link, each heard by name with a position, a mode, a fix and (with `clocks`)
    a measured clock rate; all closed at the end."""
    link = ImcLink(("127.0.0.1", port), [s.address for s in standins], OWN_ID)
    await link.start()
    try:
        for s in standins:
            s.start()

        def ready() -> bool:
            got = [link.system_named(s.name) for s in standins]
            return all(x is not None and x.position is not None and x.gps is not None and x.op_mode is not None
                       and (x.clock_rate is not None or not clocks) and (x.fuel_pct is not None or s.fuel_pct is None)
                       for s, x in zip(standins, got, strict=True))

        assert await until(ready, 20.0), {k: (v.name, v.clock_rate) for k, v in link.systems.items()}
        yield link
    finally:
        await link.close()
        for s in standins:
            s.close()


def drive(fleet: ImcFleet):
    return lambda: fleet.advance(0.0, 0.0)


# -- the vehicles' own clock ------------------------------------------------------------------------
def test_the_link_reads_each_vehicles_clock_from_its_timestamps():
    async def go():
        a = standin("auv-a", 0x0101, mult=10, clock_offset_s=500.0)  # a DUNE at --mult 10
        b = standin("auv-b", 0x0102, mult=10, clock_rate=1.0, clock_offset_s=-2.0)  # a real vehicle, 2 s behind
        async with rig(a, b) as link:
            assert await until(lambda: all(s.clock_rate is not None and s.clock_at - s.clock_samples[0][0] > 4
                                           for s in link.systems.values()), 20.0)
            assert link._kernel_stamps  # Linux: the kernel's receive times
            sa, sb = link.system_named("auv-a"), link.system_named("auv-b")
            assert sa.clock_rate == pytest.approx(10.0, rel=0.03)
            assert sb.clock_rate == pytest.approx(1.0, abs=0.03)
            assert sb.clock_offset_s == pytest.approx(-2.0, abs=0.3)
            assert sa.vehicle_now() == pytest.approx(a.vclock(), abs=1.0)  # 50 ms of staleness at x10
            assert sb.vehicle_now() == pytest.approx(b.vclock(), abs=0.2)
            # an event carries the vehicle's clock of the message that made it
            seq = link.last_seq
            b.op_mode = "ERROR"
            assert await until(lambda: any(e.kind == "vehicle_state" for e in link.events_since(seq)))
            ev = next(e for e in link.events_since(seq) if e.kind == "vehicle_state")
            assert ev.ts == pytest.approx(b.vclock(), abs=1.0) and abs(ev.ts - ev.wall) > 1.5
    asyncio.run(go())


def test_a_reader_that_fell_behind_does_not_bend_a_vehicles_clock():
    """When a datagram came is the kernel's stamp (SO_TIMESTAMPNS), not when the reader got to it: a
    reader 1 s behind at x10 would put the vehicle's clock 10 s off. (Broken once, with the reader's own
    time: the clock came out 1 s late, its offset 1 s short.)"""
    import socket
    import struct

    link = ImcLink(("127.0.0.1", LINK_PORT + 7), [("127.0.0.1", 6999)], OWN_ID)
    unix, mono = time.time(), time.monotonic()
    came = unix - 1.0  # it came a second before the reader read it
    anc = [(socket.SOL_SOCKET, 35, struct.pack("qq", int(came), int((came % 1) * 1e9)))]
    link._apply([], {0x0101: ("127.0.0.1:6999", mono, came + 500.0, anc, mono)})
    s = link.systems[0x0101]
    assert s.clock_at == pytest.approx(mono - 1.0, abs=0.01)
    assert s.clock_offset_s == pytest.approx(500.0, abs=0.01)
    assert s.vehicle_now() == pytest.approx(time.time() + 500.0, abs=0.05)  # rate 1 until measured


def test_an_execution_is_timed_by_the_vehicles_clocks_not_a_multiplier(solved):
    """Two vehicles whose clocks run x20 (their kinematics' rate), one an hour ahead of ours, one 100 s
    behind; the request's time_scale is a wrong 60. Every step's times are each vehicle's own clock
    since its dispatch. (Broken once with wall seconds x time_scale: every duration came out 3x.)"""
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, mult=20, clock_offset_s=3600.0)
        b = standin("auv-b", 0x0102, mult=20, clock_offset_s=-100.0)
        async with rig(a, b) as link:
            fleet = ImcFleet(plan, mission, FleetOptions(kind="imc", time_scale=60, bindings=bindings()), link)
            await fleet.dispatch()
            assert await until(lambda: fleet.done, 60.0, drive(fleet)), fleet.vehicle_views()
            assert fleet.failure is None
            clocks = fleet.clocks()
            for vid, sb in (("auv-1", a), ("auv-2", b)):
                t0, spec = sb.specs[0][0], sb.specs[0][1]
                assert spec.plan_id == imc_export.plan_id_for(plan, vid)
                assert clocks[vid]["rate"] == pytest.approx(20.0, rel=0.05)
                assert clocks[vid]["dispatched_at"] == pytest.approx(t0, abs=1.0)
                # the stand-in's own log of its maneuvers, in its clock since it took the plan
                log = [(t - t0, m) for t, m in sb.man_log if t >= t0 - 1e-6]
                end = next(t for t, m in log if m == "completed")
                mine = sorted((r for r in fleet.records.values() if r.vehicle == vid), key=lambda r: r.step)
                assert max(r.actual_end_s for r in mine) == pytest.approx(end, abs=2.5)  # one telemetry tick
                starts = {}
                for t, m in log:
                    k = step_of(m)
                    if k is not None:
                        starts.setdefault(k, t)
                for r in mine:
                    assert r.actual_start_s == pytest.approx(starts[r.step], abs=2.5), (vid, r.to_dict(), starts)
            assert fleet.actual_makespan() == pytest.approx(fleet.t, abs=3.0)
            assert fleet.actual_makespan() < 1.5 * plan.makespan_s  # x60 would have made it ~3x
    asyncio.run(go())


def test_a_timed_plan_is_sent_in_the_vehicles_clock(solved):
    """ScheduledGoto arrivals are absolute times of the vehicle's clock: its own at dispatch plus the
    plan's seconds. (Broken once with our wall clock as dispatch_at: 5,000 s in the past of a vehicle
    whose clock runs ahead.)"""
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, mult=10, clock_offset_s=5000.0)
        b = standin("auv-b", 0x0102, mult=10)
        async with rig(a, b) as link:
            fleet = ImcFleet(plan, mission, FleetOptions(kind="imc", timed=True, padding_s=10, bindings=bindings()),
                             link)
            await fleet.dispatch()
            got, spec = a.specs[0]
            arrivals = [pm.data.arrival_time - got for pm in spec.maneuvers if pm.data.msg_name == "ScheduledGoto"]
            assert arrivals, [pm.data.msg_name for pm in spec.maneuvers]
            assert all(-2.0 <= x <= plan.makespan_s + 10 * len(plan.steps) for x in arrivals), arrivals
            await fleet.hold()
    asyncio.run(go())


# -- pre-flight -------------------------------------------------------------------------------------
async def _report(plan: PlanDocument, mission: Mission, faulty: dict[str, Any], *, port: int = LINK_PORT + 1,
                  before=None, bind: dict[str, str] | None = None) -> Any:
    """The checklist with auv-a healthy (a real-time clock, a fix, CTD) and auv-b as `faulty` says."""
    a = standin("auv-a", 0x0101, port=port, clock_rate=1.0)
    b = standin("auv-b", 0x0102, port=port, **{"clock_rate": 1.0, **faulty})
    async with rig(a, b, port=port, clocks=False) as link:
        if before is not None:
            await before(link, a, b)
        return await preflight.check(plan, mission, FleetOptions(kind="imc", bindings=bind or bindings()), link)


def _items(report, vehicle: str) -> dict[str, Any]:
    v = next(x for x in report.vehicles if x.vehicle == vehicle)
    return {i.item: i for i in v.items}


def test_preflight_passes_healthy_vehicles_and_says_what_is_not_reported(solved):
    plan, mission = solved
    report = asyncio.run(_report(plan, mission, {}))
    assert report.status == "pass" and not report.failures and not report.warnings, report
    for vid in ("auv-1", "auv-2"):
        items = _items(report, vid)
        assert list(items) == ["heard", "op_mode", "plan", "gps", "fuel", "entities", "position", "clock", "chart"]
        assert {k for k, i in items.items() if i.status != "pass"} == {"fuel", "chart"}
        # a mission without a chart: Pierside says it does not know, neither a warning nor a fail
        assert items["chart"].status == "not_reported" and "no chart" in items["chart"].message
        assert items["fuel"].status == "not_reported" and "not reported" in items["fuel"].message
        assert items["gps"].value == 9 and "STANDALONE" in items["gps"].message
        assert items["entities"].message.startswith("switches CTD")
        assert items["position"].value < 5 and items["position"].unit == "m"
        assert abs(items["clock"].value) < 1.0


def _charted(mission: Mission, keep_out: list[dict[str, Any]], soundings: list[list[float]]) -> Mission:
    doc = mission.model_dump(mode="json", by_alias=True, exclude_none=True)
    doc["keep_out"] = keep_out
    if soundings:
        doc["depth"] = {"soundings": soundings, "source": "test grid"}
    for v in doc["vehicles"]:
        v["min_depth_m"] = 3.0
    return Mission.model_validate(doc)


def _grid(depth_of) -> list[list[float]]:
    """Soundings every ~80 m over the stand-in missions' water (41.1845-41.1875 N, 8.7055-8.7010 W)."""
    return [[round(-8.7055 + 0.001 * i, 6), round(41.1845 + 0.0007 * j, 6), depth_of(i, j)]
            for i in range(6) for j in range(6)]


def test_preflight_reads_each_part_against_the_chart(solved):
    """The `chart` item: the water found along each part, a fail where the part crosses what the chart
    of the mission it is dispatched under forbids (charted after planning), and where depth is not
    known, said so. Broken once (the item always passing): the fail and not_reported asserts failed."""
    plan, mission = solved
    deep = _charted(mission, [], _grid(lambda i, j: 12.0 + i))
    items = {v: _items(asyncio.run(_report(plan, deep, {})), v)["chart"] for v in ("auv-1", "auv-2")}
    for it in items.values():
        assert it.status == "pass", it
        assert it.unit == "m" and 12.0 <= it.value <= 17.0 and it.limit == 3.0
        assert "clear of 0 keep-out area(s)" in it.message and "needs 3 m" in it.message
    # a zone across auv-1's cast, drawn after planning: its part is refused, auv-2's is not
    cast = next(t.point for t in mission.tasks if t.id == "ctd-1")
    box = [[cast[0] - 0.0003, cast[1] - 0.0003], [cast[0] + 0.0003, cast[1] - 0.0003],
           [cast[0] + 0.0003, cast[1] + 0.0003], [cast[0] - 0.0003, cast[1] + 0.0003], [cast[0] - 0.0003, cast[1] - 0.0003]]
    zone = {"id": "dredger", "reason": "works", "area": {"type": "Polygon", "coordinates": [box]}}
    report = asyncio.run(_report(plan, _charted(mission, [zone], _grid(lambda i, j: 12.0)), {}))
    bad = _items(report, "auv-1")["chart"]
    assert report.status == "fail" and bad.status == "fail" and "'dredger'" in bad.message, bad
    assert any(f.startswith("auv-1 (auv-a) chart:") for f in report.failures), report.failures
    assert _items(report, "auv-2")["chart"].status == "pass"
    # shallow water across the parts, and a chart with keep-out areas but no depth
    shallow = _items(asyncio.run(_report(plan, _charted(mission, [], _grid(lambda i, j: 1.5)), {})), "auv-2")["chart"]
    assert shallow.status == "fail" and "1.5 m of water" in shallow.message, shallow
    far = {"id": "far", "reason": "land", "area": {"type": "Polygon", "coordinates": [
        [[-8.60, 41.10], [-8.59, 41.10], [-8.59, 41.11], [-8.60, 41.10]]]}}
    blind = _items(asyncio.run(_report(plan, _charted(mission, [far], []), {})), "auv-1")["chart"]
    assert blind.status == "not_reported" and "no depth data" in blind.message and "clear of 1" in blind.message


@pytest.mark.parametrize("item,faulty,words", [
    ("op_mode", {"mode": "ERROR"}, "ERROR, not SERVICE"),
    ("gps", {"gps_valid": False}, "no valid position"),
    ("fuel", {"fuel_pct": 0.05}, "not enough for its part"),  # 0.35 Wh of the ~0.9 Wh its part needs
    ("position", {"lat": 41.206}, "the plan does not start there"),
])
def test_preflight_fails_name_the_vehicle_and_the_item(solved, item, faulty, words):
    """Each fail path (broken once per item by making it pass: each test then failed)."""
    plan, mission = solved
    report = asyncio.run(_report(plan, mission, faulty))
    assert report.status == "fail"
    items = _items(report, "auv-2")
    assert items[item].status == "fail" and words in items[item].message, items[item]
    assert [f for f in report.failures if f.startswith(f"auv-2 (auv-b) {item}: ")], report.failures
    assert _items(report, "auv-1")[item].status in ("pass", "not_reported")  # auv-a sends no FuelLevel
    with pytest.raises(PreflightError) as e:
        preflight.gate(report, True, "alice")  # a fail is never confirmed away
    assert e.value.failed and f"auv-2 (auv-b) {item}" in str(e.value)


def test_preflight_fails_an_unheard_and_a_silent_vehicle(solved, monkeypatch):
    plan, mission = solved
    report = asyncio.run(_report(plan, mission, {}, bind={"auv-1": "auv-a", "auv-2": "ghost"}))
    assert _items(report, "auv-2")["heard"].status == "fail" and report.failures == ["auv-2 (ghost) heard: ghost is not heard"]

    monkeypatch.setattr(preflight, "HEARD_FAIL_S", 1.0)
    monkeypatch.setattr(preflight, "HEARD_PASS_S", 0.5)

    async def silence(link, a, b):
        b.silent = True
        await asyncio.sleep(1.5)

    report = asyncio.run(_report(plan, mission, {}, before=silence))
    heard = _items(report, "auv-2")["heard"]
    assert heard.status == "fail" and "not heard for" in heard.message and heard.value >= 1.0


def test_preflight_fails_a_vehicle_running_a_plan(solved):
    plan, mission = solved

    async def busy(link, a, b):
        other = imc_export.plan_specification(plan, mission, "auv-2")
        other.plan_id = "someone-elses"
        assert (await link.start_plan("auv-b", other)).ok
        assert await until(lambda: link.system_named("auv-b").plan.state == "EXECUTING")

    report = asyncio.run(_report(plan, mission, {}, before=busy))
    item = _items(report, "auv-2")["plan"]
    assert item.status == "fail" and "someone-elses" in item.message


@pytest.mark.parametrize("item,faulty,words", [
    ("fuel", {"fuel_pct": 15.0}, "less than the 20% reserve"),
    ("entities", {"entities": ("Daemon", "Attitude")}, "no entity CTD"),
    ("position", {"lat": 41.1869}, "more than 50 m"),
    ("clock", {"clock_offset_s": 30.0}, "more than 3 s"),
    ("gps", {"satellites": 4}, "fewer than 6"),
])
def test_preflight_warnings_need_a_named_confirmation(solved, item, faulty, words):
    plan, mission = solved
    report = asyncio.run(_report(plan, mission, faulty))
    assert report.status == "warn" and not report.failures
    got = _items(report, "auv-2")[item]
    assert got.status == "warn" and words in got.message, got
    assert report.warnings == [f"auv-2 (auv-b) {item}: {got.message}"]
    for confirm, who in ((False, None), (True, None), (False, "alice")):
        with pytest.raises(PreflightError) as e:
            preflight.gate(report, confirm, who)
        assert not e.value.failed and "confirm" in str(e.value) and f"auv-2 (auv-b) {item}" in str(e.value)
    ok = preflight.gate(report, True, "alice")
    assert ok.confirmed_by == "alice" and ok.confirmed_at
    assert "confirmed by alice" in preflight.summary(ok)


def test_preflight_fuel_reported_and_enough_passes(solved):
    plan, mission = solved
    report = asyncio.run(_report(plan, mission, {"fuel_pct": 80.0}))
    fuel = _items(report, "auv-2")["fuel"]
    assert fuel.status == "pass" and fuel.value == 80.0 and "560.0 Wh of 700 Wh" in fuel.message


def test_a_simulations_clock_passes_with_its_rate_said(solved):
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, port=LINK_PORT + 2, mult=10)
        b = standin("auv-b", 0x0102, port=LINK_PORT + 2, mult=10, clock_offset_s=200.0)
        async with rig(a, b, port=LINK_PORT + 2) as link:
            return await preflight.check(plan, mission, FleetOptions(kind="imc", bindings=bindings()), link)

    report = asyncio.run(go())
    clock = _items(report, "auv-2")["clock"]
    assert clock.status == "pass" and clock.unit == "x" and clock.value == pytest.approx(10, rel=0.05)
    assert "simulation" in clock.message


# -- the executive: pre-flight gate, no vehicle left unwatched, stop and abort --------------------------
class Bus:
    def __init__(self) -> None:
        self.messages: list[dict[str, Any]] = []

    def publish(self, topic: str, message: dict[str, Any]) -> None:
        self.messages.append(message)


class NoPlanner:
    async def plan(self, mission, mission_id, engine, time_limit_s):
        raise AssertionError("not asked to plan")

    def ensure_capacity(self, time_limit_s: float) -> None:
        raise RuntimeError("busy")


def _manager(tmp_path, link: ImcLink, plan: PlanDocument, mission: Mission) -> tuple[ExecutionManager, Bus]:
    store = SqliteStore(tmp_path / "s.sqlite3")
    store.create_mission(plan.mission_id, mission.model_dump(mode="json", by_alias=True, exclude_none=True))
    store.save_plan(plan.model_dump(mode="json", by_alias=True))
    bus = Bus()
    return ExecutionManager(store=store, publisher=bus, planner=NoPlanner(), fleets=Fleets(link)), bus


def test_one_failed_part_does_not_stop_the_following_of_the_others(tmp_path, solved):
    """auv-a fails at its second maneuver: the alert says so at once (which vehicle, its words), the
    execution goes on following auv-b to the end of its part, and only then ends `failed`. (Broken once
    by ending the execution at the failure: auv-b's plan_completed never came and the test failed.)"""
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, port=LINK_PORT + 3, mult=20, fail_at=1)
        b = standin("auv-b", 0x0102, port=LINK_PORT + 3, mult=20)
        async with rig(a, b, port=LINK_PORT + 3) as link:
            mgr, bus = _manager(tmp_path, link, plan, mission)
            await mgr.startup()
            view = await mgr.start(plan.id, FleetOptions(kind="imc", bindings=bindings()))
            assert view.preflight is not None and view.preflight.status == "pass"
            assert view.time_scale is None and view.fleet == "imc"
            await until(lambda: any(m["type"] == "alert" for m in bus.messages), 60.0)
            alert = next(m for m in bus.messages if m["type"] == "alert")
            assert alert["vehicle"] == "auv-1" and "failed its part" in alert["message"]
            assert "Attitude: no valid altitude measurements" in alert["message"] and "auv-2" in alert["message"]
            run = mgr.runs[view.id]
            assert run.status == "running" and b.state == "EXECUTING"
            assert "followed to the end" in (await mgr.get(view.id)).message
            assert await until(lambda: run.status != "running", 60.0)
            final = await mgr.get(view.id, steps=True)
            assert final.status == "failed" and final.message.startswith("auv-1 (auv-a): Attitude")
            kinds = [(m["type"], m.get("kind"), m.get("vehicle")) for m in bus.messages if m["type"] != "state"]
            i_alert = kinds.index(("alert", None, "auv-1"))
            i_b_done = kinds.index(("vehicle", "plan_completed", "auv-2"))
            assert i_alert < i_b_done < len(kinds) - 1 and kinds[-1][0] == "done"
            assert all(s.status == "done" for s in final.steps if s.vehicle == "auv-2")
            assert final.vehicles["auv-2"].status == "done" and final.vehicles["auv-1"].status == "failed"
            assert [m for m in bus.messages if m.get("kind") == "preflight"][0]["message"].startswith("pre-flight")
            for m in bus.messages:
                assert EXECUTION_MESSAGES.validate_python(m).model_dump(mode="json") == m
            await mgr.shutdown()
    asyncio.run(go())


def test_a_lost_contact_is_an_alert_with_its_last_position_and_how_long_ago(solved):
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, port=LINK_PORT + 4, mult=2)
        b = standin("auv-b", 0x0102, port=LINK_PORT + 4, mult=2)
        async with rig(a, b, port=LINK_PORT + 4) as link:
            fleet = ImcFleet(plan, mission, FleetOptions(kind="imc", bindings=bindings()), link, contact_lost_s=1.0)
            await fleet.dispatch()
            assert await until(lambda: fleet.vehicle_views()["auv-1"]["action"] is not None, 10.0, drive(fleet))
            lon, lat = a.position()
            a.silent = True
            assert await until(lambda: fleet._alerts, 10.0, drive(fleet))
            got = fleet.drain_alerts()
            assert [x["vehicle"] for x in got] == ["auv-1"] and got[0]["threshold_s"] == 1.0
            msg = got[0]["message"]
            assert "contact lost with auv-1 (auv-a): last heard 1 s ago" in msg or "last heard 2 s ago" in msg, msg
            where = re.search(r"at \[(-?[\d.]+), (-?[\d.]+)\]", msg)
            assert where and (float(where[1]), float(where[2])) == pytest.approx((lon, lat), abs=2e-5), msg
            assert re.search(r"\(t = \d+ s of its clock\)", msg), msg
            assert not fleet.done
            await fleet.hold()
    asyncio.run(go())


def test_emergency_abort_is_not_a_stop_and_not_a_failure(solved):
    """Abort (IMC Abort) to one vehicle: DUNE's FAILURE "got abort request" to its plan is not taken as
    its part's failure; the other runs on; a stop (PlanControl STOP) is another message."""
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, port=LINK_PORT + 5, mult=2)
        b = standin("auv-b", 0x0102, port=LINK_PORT + 5, mult=2)
        async with rig(a, b, port=LINK_PORT + 5) as link:
            fleet = ImcFleet(plan, mission, FleetOptions(kind="imc", bindings=bindings()), link)
            await fleet.dispatch()
            assert await until(lambda: a.state == "EXECUTING" and b.state == "EXECUTING")
            said = await fleet.emergency_abort({"auv-1"})
            assert a.aborts >= 1 and b.aborts == 0 and [r[0] for r in a.requests] == ["START"]
            assert said == {"auv-1": "Abort taken by auv-a: got abort request from system unknown - 0x4F52 @ 0xFF"}
            assert await until(lambda: a.state != "EXECUTING", 5.0, drive(fleet))
            await asyncio.sleep(0.5)
            fleet.advance(0, 0)
            assert fleet.failure is None and fleet.bound["auv-1"].status == "aborted"
            assert fleet.bound["auv-2"].status == "active" and b.state == "EXECUTING"
            await fleet.hold({"auv-2"})
            assert b.requests[-1][0] == "STOP" and b.aborts == 0 and fleet.done
    asyncio.run(go())


# -- the routes and the CLI -----------------------------------------------------------------------------
def test_preflight_route_dispatch_gate_confirmation_events_and_cli(tmp_path, solved, capsys):
    import httpx
    import uvicorn

    from pierside.api.app import create_app
    from pierside.cli import main
    from pierside.config import load_settings

    plan, mission = solved
    port = LINK_PORT + 6
    a = standin("auv-a", 0x0101, port=port, mult=5).start()
    b = standin("auv-b", 0x0102, port=port, mult=5, entities=("Daemon",), gps_valid=False).start()
    token = "t" * 24
    env = {"PIERSIDE_DATA_DIR": str(tmp_path), "PIERSIDE_OPERATOR_TOKEN": token,
           "PIERSIDE_IMC_BIND": f"127.0.0.1:{port}", "PIERSIDE_IMC_PEERS": f"127.0.0.1:{a.port},127.0.0.1:{b.port}"}
    http = free_udp_port()
    server = uvicorn.Server(uvicorn.Config(create_app(load_settings(env)), host="127.0.0.1", port=http,
                                           log_level="warning"))
    t = threading.Thread(target=server.run, daemon=True)
    t.start()
    url = f"http://127.0.0.1:{http}"
    op = {"Authorization": f"Bearer {token}"}
    try:
        c = httpx.Client(base_url=url, timeout=60)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            with contextlib.suppress(httpx.HTTPError):
                sy = {s["name"]: s for s in c.get("/api/systems").json()}
                if {"auv-a", "auv-b"} <= set(sy) and all(s["position"] for s in sy.values()):
                    break
            time.sleep(0.2)
        mid = c.post("/api/missions", json=mission.model_dump(mode="json", exclude_none=True), headers=op).json()["id"]
        p = c.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 2}, headers=op).json()
        assert p["status"] == "solved", p
        pid = p["id"]
        contract = {"fleet": "imc", "vehicles": bindings()}
        deadline = time.monotonic() + 20
        while not all(x["clock_rate"] and x["gps"] for x in c.get("/api/systems").json()):  # the clocks' rate measured
            assert time.monotonic() < deadline, c.get("/api/systems").json()
            time.sleep(0.3)
        sy = {x["name"]: x for x in c.get("/api/systems").json()}
        assert sy["auv-a"]["gps"]["valid_pos"] and not sy["auv-b"]["gps"]["valid_pos"]
        assert sy["auv-a"]["clock_rate"] == pytest.approx(5.0, rel=0.03) and sy["auv-b"]["clock_offset_s"] > 0

        assert c.post(f"/api/plans/{pid}/preflight", json=contract).status_code == 401  # it asks the vehicles
        r = c.post(f"/api/plans/{pid}/preflight", json=contract, headers=op)
        assert r.status_code == 200, r.text
        rep = r.json()
        assert rep["status"] == "fail" and rep["plan_id"] == pid
        assert rep["failures"] and rep["failures"][0].startswith("auv-2 (auv-b) gps: ")
        assert {v["vehicle"]: v["status"] for v in rep["vehicles"]} == {"auv-1": "pass", "auv-2": "fail"}
        assert c.post(f"/api/plans/{pid}/preflight", json={"vehicles": bindings()}, headers=op).status_code == 422  # fleet sim
        r = c.post(f"/api/plans/{pid}/preflight", json={"fleet": "imc", "vehicles": {"auv-1": "auv-a"}}, headers=op)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "vehicles", "auv-2"]
        assert c.post("/api/plans/p-none/preflight", json=contract, headers=op).status_code == 404

        # the CLI says the same: a fail is exit 1
        capsys.readouterr()
        assert main(["preflight", pid, "--bind", "auv-1=auv-a", "--bind", "auv-2=auv-b", "--server", url, "--token", token]) == 1
        out = capsys.readouterr().out
        assert "FAIL gps" in out and "auv-2 -> auv-b: fail" in out and "refused" in out

        # a fail refuses the dispatch, confirmed or not, naming the vehicle and the item
        for body in (contract, {**contract, "confirm_warnings": True, "confirmed_by": "alice"}):
            r = c.post(f"/api/plans/{pid}/executions", json=body, headers=op)
            assert r.status_code == 409 and "pre-flight check failed: auv-2 (auv-b) gps" in r.json()["detail"], r.text
        assert a.requests == [] and b.requests == []  # nothing was sent

        b.gps_valid = True  # now only a warning: auv-b has no CTD entity
        deadline = time.monotonic() + 10
        while c.post(f"/api/plans/{pid}/preflight", json=contract, headers=op).json()["status"] == "fail":
            assert time.monotonic() < deadline, "the fix did not come"
            time.sleep(0.3)
        assert main(["preflight", pid, "--bind", "auv-1=auv-a", "--bind", "auv-2=auv-b", "--server", url, "--token", token]) == 3
        assert "WARN entities" in capsys.readouterr().out
        r = c.post(f"/api/plans/{pid}/executions", json=contract, headers=op)
        assert r.status_code == 409 and "need the operator's confirmation" in r.json()["detail"]
        assert "auv-2 (auv-b) entities: no entity CTD" in r.json()["detail"]
        r = c.post(f"/api/plans/{pid}/executions", json={**contract, "confirm_warnings": True}, headers=op)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "confirmed_by"]
        assert main(["dispatch", pid, "--bind", "auv-1=auv-a", "--bind", "auv-2=auv-b", "--server", url,
                     "--token", token, "--confirm-warnings"]) == 2
        r = c.post(f"/api/plans/{pid}/executions", json={**contract, "confirm_warnings": True,
                                                         "confirmed_by": "alice"}, headers=op)
        assert r.status_code == 201, r.text
        ex = r.json()
        assert ex["preflight"]["confirmed_by"] == "alice" and ex["preflight"]["status"] == "warn"
        assert ex["time_scale"] is None and set(ex["clocks"]) == {"auv-1", "auv-2"}
        assert ex["clocks"]["auv-1"]["rate"] == pytest.approx(5.0, rel=0.05)
        eid = ex["id"]
        events = c.get(f"/api/executions/{eid}/events").json()
        pre = [e for e in events if e.get("kind") == "preflight"]
        assert len(pre) == 1 and "warnings confirmed by alice" in pre[0]["message"] and pre[0]["seq"] == 1
        assert "auv-2 (auv-b) entities" in pre[0]["message"]

        # emergency abort of one vehicle, then a stop of all: two things, both recorded
        assert c.post(f"/api/executions/{eid}/emergency-abort", json={"vehicles": ["auv-1"]}).status_code == 401
        r = c.post(f"/api/executions/{eid}/emergency-abort", json={"vehicles": ["nobody"]}, headers=op)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "vehicles", 0]
        r = c.post(f"/api/executions/{eid}/emergency-abort", json={"vehicles": ["auv-1"]}, headers=op)
        assert r.status_code == 200 and r.json()["status"] == "running", r.text
        assert r.json()["vehicles"]["auv-1"]["status"] == "aborted" and a.aborts >= 1 and b.aborts == 0
        r = c.post(f"/api/executions/{eid}/abort", json={}, headers=op)
        assert r.status_code == 200 and r.json()["status"] == "aborted"
        assert b.requests[-1][0] == "STOP" and [x[0] for x in a.requests] == ["START"]
        events = c.get(f"/api/executions/{eid}/events").json()
        ab = [e for e in events if e.get("kind") == "emergency_abort"]
        assert [e["vehicle"] for e in ab] == ["auv-1"] and "got abort request" in ab[0]["message"]
        st = [e for e in events if e.get("kind") == "stopped"]
        assert [e["vehicle"] for e in st] == ["auv-2"] and "PlanControl STOP" in st[0]["message"]
        assert events[-1]["type"] == "done" and events[-1]["status"] == "aborted"
        r = c.post(f"/api/executions/{eid}/emergency-abort", json={}, headers=op)  # still followed: all of them
        assert r.status_code == 200 and a.aborts >= 2 and b.aborts >= 1
        assert c.post("/api/executions/x-none/emergency-abort", json={}, headers=op).status_code == 404
        c.close()
    finally:
        server.should_exit = True
        t.join(10)
        a.close()
        b.close()
