"""The IMC link and the IMC fleet against a DUNE stand-in over loopback UDP (tests/imc_standin.py)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import AsyncIterator, Callable, Iterator

import pytest
from imc_standin import VehicleStandIn, small_mission
from waiting import until

from pierside.core.planner import plan_mission
from pierside.execution import imc_export
from pierside.execution.fleet import BindingError, DispatchError, FleetOptions
from pierside.execution.imc_fleet import ImcFleet
from pierside.execution.imc_link import ImcLink
from pierside.models.mission import Mission
from pierside.models.plan import PlanDocument

LINK_PORT = 6102  # Pierside's side in these tests (6101-6110 are this suite's)
OWN_ID = 0x4F50


@pytest.fixture(scope="module")
def solved() -> tuple[PlanDocument, Mission]:
    mission = small_mission()
    plan = plan_mission(mission, engine="fleet", time_limit_s=1.0, mission_id="m-imc-small").plan
    assert plan.status == "solved", plan.message
    assert {s.vehicle for s in plan.steps} == {"auv-1", "auv-2"}
    return plan, mission


def run(coro):
    return asyncio.run(coro)


class Rig:
    """Stand-ins and one link, wired to each other, closed at the end."""

    def __init__(self, *standins: VehicleStandIn, port: int = LINK_PORT, keep_standins: bool = False) -> None:
        self.standins = list(standins)
        self.keep_standins = keep_standins
        self.link = ImcLink(("127.0.0.1", port), [s.address for s in standins], OWN_ID)

    async def __aenter__(self) -> Rig:
        await self.link.start()
        for s in self.standins:
            s.start()
        assert await until(lambda: len(self.link.systems) == len(self.standins)), "stand-ins not heard"
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.link.close()
        for s in self.standins if not self.keep_standins else ():
            s.close()


def standin(name: str, imc_id: int, **kw) -> VehicleStandIn:
    return VehicleStandIn(name, imc_id, [("127.0.0.1", LINK_PORT)], **kw)


def bindings() -> dict[str, str]:
    return {"auv-1": "auv-a", "auv-2": "auv-b"}


def drive(fleet: ImcFleet) -> Callable[[], None]:
    return lambda: fleet.advance(0.0, 0.0)


# -- the link ------------------------------------------------------------------------------------
def test_systems_heard_named_and_placed_noise_skipped():
    async def go():
        a = standin("auv-a", 0x0101, fuel_pct=80.0)
        quiet = standin("x", 0x001A, announce=False)  # no Announce: named from the IMC address table
        async with Rig(a, quiet) as rig:
            link = rig.link
            assert await until(lambda: link.systems[0x0101].name == "auv-a" and link.systems[0x0101].position)
            s = link.systems[0x0101]
            assert s.address == f"127.0.0.1:{a.port}"
            assert s.last_heard_s() < 2.0
            lon, lat = a.position()
            assert s.position == pytest.approx((lon, lat), abs=1e-6)
            assert s.op_mode == "SERVICE" and s.plan.state == "READY"
            assert await until(lambda: s.entities is not None)
            assert "Sidescan" in s.entities
            assert link.systems[0x001A].name == "lauv-noptilus-1"
            assert await until(lambda: link.stats["skipped"] > 100)
            assert await until(lambda: s.fuel_pct is not None)
            assert s.fuel_pct == 80.0 and s.fuel_confidence == 90.0
            assert link.stats["decoded"] < link.stats["datagrams"] / 3  # the noise is never decoded
            await asyncio.sleep(1.0)
            assert link.systems[0x0101].last_heard_s() < 1.0  # still heard, and ageing only while silent
    run(go())


def test_announce_and_heartbeat_sent_to_peers_at_1hz():
    async def go():
        a = standin("auv-a", 0x0101)
        async with Rig(a):
            a.received.clear()
            await asyncio.sleep(4.0)
            beats = a.received["Heartbeat"]
            assert 3 <= beats <= 6, beats  # 1 Hz
            # Announce at start (before clear) and every 10 s: at most one in these 4 s
            assert a.received["Announce"] <= 1
        assert a.received["Announce"] + beats > 0
    run(go())


def test_datagrams_from_non_peers_and_malformed_ones_are_dropped():
    async def go():
        a = standin("auv-a", 0x0101)
        stranger = standin("stranger", 0x0202)
        async with Rig(a) as rig:
            stranger.start()
            try:
                assert await until(lambda: rig.link.stats["not_peer"] > 20)
                assert 0x0202 not in rig.link.systems
                before = rig.link.stats["malformed"]
                a.sock.sendto(b"\x54\xfe\x5e\x01garbage", ("127.0.0.1", LINK_PORT))
                a.sock.sendto(b"\x00" * 40, ("127.0.0.1", LINK_PORT))
                assert await until(lambda: rig.link.stats["malformed"] >= before + 2)
                seen = rig.link.systems[0x0101].last_heard
                assert await until(lambda: rig.link.systems[0x0101].last_heard > seen)  # still reading
            finally:
                stranger.close()
    run(go())


def test_start_plan_retries_with_the_same_request_id_until_answered(solved):
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, answer=False, seed=7)
        async with Rig(a) as rig:
            a.drop = 0.3  # and seeded losses both ways on top

            async def answer_later():
                await until(lambda: len(a.requests) >= 2, 30.0)
                a.answer = True

            helper = asyncio.create_task(answer_later())
            spec = imc_export.plan_specification(plan, mission, "auv-1")
            res = await rig.link.start_plan("auv-a", spec, deadline_s=30.0)
            await helper
            assert res.ok and res.info == "plan loaded", res
            starts = [r for r in a.requests if r[0] == "START"]
            assert len(starts) >= 3 and res.attempts >= 3
            assert {r[1] for r in starts} == {res.request_id}  # one request, re-sent
            assert {r[2] for r in starts} == {spec.plan_id}
            assert set(a.request_dst) == {0x0101}
            res2 = await rig.link.stop_plan("auv-a", spec.plan_id, deadline_s=30.0)
            assert res2.ok and res2.request_id != res.request_id
    run(go())


def test_start_not_sent_again_once_the_vehicle_runs_the_plan(solved):
    """DUNE restarts a plan on every START (seen on a loaded machine: five restarts of one plan);
    a vehicle whose PlanControlState already runs the plan is not sent the START again while its
    late SUCCESS comes. (Broken once: with the resend unconditional the stand-in ran 3 STARTs.)"""
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, answer_delay_s=4.0)
        async with Rig(a) as rig:
            spec = imc_export.plan_specification(plan, mission, "auv-1")
            res = await rig.link.start_plan("auv-a", spec, deadline_s=15.0)
            assert res.ok, res  # the late "plan loaded", or the PlanControlState running it
            assert a.starts_run == 1 and res.attempts == 1, (a.starts_run, res)
    run(go())


def test_no_answer_ends_at_the_deadline(solved):
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, answer=False)
        async with Rig(a) as rig:
            res = await rig.link.start_plan("auv-a", imc_export.plan_specification(plan, mission, "auv-1"),
                                            deadline_s=3.2)
            assert not res.ok and not res.answered and "no answer" in res.info
            assert res.attempts >= 2
    run(go())


# -- the fleet -----------------------------------------------------------------------------------
def test_failure_words_surface_and_started_vehicles_are_stopped(solved):
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101)
        b = standin("auv-b", 0x0102, refuse="Daemon: CPU usage is too high")
        async with Rig(a, b) as rig:
            fleet = ImcFleet(plan, mission, FleetOptions(kind="imc", time_scale=10, bindings=bindings()), rig.link)
            with pytest.raises(DispatchError) as e:
                await fleet.dispatch()
            assert e.value.reason == "Daemon: CPU usage is too high"
            assert e.value.vehicle == "auv-2" and e.value.system == "auv-b"
            kinds = [n["kind"] for n in fleet.drain_notices()]
            assert "dispatched" not in kinds and kinds.count("dispatch_failed") == 1
            assert [r[0] for r in a.requests] == ["START", "STOP"]  # the one that took its part is stopped
            assert [r[0] for r in b.requests] == ["START"]  # it said FAILURE: it runs nothing to stop
            assert a.state != "EXECUTING"
    run(go())


def test_dispatch_is_all_or_nothing_when_a_vehicle_does_not_answer(solved):
    """The STARTs go out together; a vehicle silent to its START may still take it late, so it is
    stopped as well as the one that took (a CI run on DUNE once left a vehicle running its part
    after the dispatch was refused). Broken once: with the silent one not stopped, b got no STOP."""
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101)
        b = standin("auv-b", 0x0102, answer=False)
        async with Rig(a, b) as rig:
            fleet = ImcFleet(plan, mission, FleetOptions(kind="imc", time_scale=10, bindings=bindings()), rig.link,
                             dispatch_deadline_s=3.0)
            t0 = time.monotonic()
            with pytest.raises(DispatchError) as e:
                await fleet.dispatch()
            # both at once: the refusal comes after one deadline, not one per vehicle in turn
            assert time.monotonic() - t0 < 3.0 + 6.0 + 2.0
            assert e.value.vehicle == "auv-2" and "no answer" in e.value.reason, e.value
            assert "STOP was not acknowledged" not in e.value.reason
            assert [r[0] for r in a.requests] == ["START", "STOP"]
            assert b.requests[-1][0] == "STOP" and {r[0] for r in b.requests[:-1]} == {"START"}
            assert a.state != "EXECUTING"
    run(go())


def test_a_start_seen_executing_has_taken_though_its_success_is_late(solved):
    """A busy DUNE runs the plan and answers long after (or its SUCCESS is lost): its
    PlanControlState naming the plan is the answer, within a few seconds, not the deadline."""
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, answer_delay_s=12.0)
        async with Rig(a) as rig:
            spec = imc_export.plan_specification(plan, mission, "auv-1")
            t0 = time.monotonic()
            res = await rig.link.start_plan("auv-a", spec, deadline_s=20.0)
            assert res.ok and "PlanControlState" in res.info, res
            assert time.monotonic() - t0 < 10.0 and a.starts_run == 1
            a.answer_delay_s = 0.0
    run(go())


def test_bindings_unbound_unheard_and_busy(solved):
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101)
        b = standin("auv-b", 0x0102)
        async with Rig(a, b) as rig:
            with pytest.raises(BindingError) as e:
                ImcFleet(plan, mission, FleetOptions(kind="imc", bindings={"auv-1": "auv-a"}), rig.link)
            assert e.value.vehicle == "auv-2" and not e.value.conflict
            with pytest.raises(BindingError) as e:
                ImcFleet(plan, mission, FleetOptions(kind="imc", bindings={"auv-1": "auv-a", "auv-2": "ghost"}),
                         rig.link)
            assert e.value.conflict and "not heard" in str(e.value)
            # auv-b runs a plan of someone else
            other = imc_export.plan_specification(plan, mission, "auv-2")
            other.plan_id = "not-ours"
            assert (await rig.link.start_plan("auv-b", other)).ok
            assert await until(lambda: rig.link.systems[0x0102].plan.state == "EXECUTING")
            with pytest.raises(BindingError) as e:
                ImcFleet(plan, mission, FleetOptions(kind="imc", bindings=bindings()), rig.link)
            assert e.value.conflict and "another plan" in str(e.value)
    run(go())


def test_telemetry_drives_step_records_to_done(solved):
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, mult=40, seed=3, entities=("Daemon", "CTD"))
        b = standin("auv-b", 0x0102, mult=40, seed=4, entities=("Daemon",))
        async with Rig(a, b) as rig:
            b.duplicate, b.reorder = 0.2, 0.2  # a lossy, shuffling link to one of them
            fleet = ImcFleet(plan, mission, FleetOptions(kind="imc", time_scale=40, bindings=bindings()), rig.link)
            await fleet.dispatch()
            assert await until(lambda: fleet.done, 90.0, drive(fleet)), fleet.vehicle_views()
            assert fleet.failure is None
            recs = list(fleet.records.values())
            assert recs and all(r.status == "done" for r in recs), [r.to_dict() for r in recs]
            for r in recs:
                assert r.actual_start_s is not None and r.actual_end_s >= r.actual_start_s
            # a vehicle's steps follow one another, as its maneuvers did
            for v in ("auv-1", "auv-2"):
                mine = sorted((r for r in recs if r.vehicle == v), key=lambda r: r.actual_start_s)
                assert [r.step for r in mine] == sorted(r.step for r in mine)
                for p, q in zip(mine, mine[1:], strict=False):
                    assert q.actual_start_s == pytest.approx(p.actual_end_s)
            events = fleet.drain_events()
            assert sum(1 for e in events if e["kind"] == "start") == len(recs)
            ends = [e for e in events if e["kind"] == "end"]
            assert len(ends) == len(recs) and all("delta_s" in e for e in ends)
            rows = fleet.discrepancy()
            assert {(r["vehicle"], r["action"]) for r in rows} >= {("auv-1", "move"), ("auv-1", "sample"),
                                                                   ("auv-2", "communicate")}
            assert fleet.delivered() == {"ctd-1", "ctd-2"}
            notices = fleet.drain_notices()
            assert sum(1 for n in notices if n["kind"] == "plan_completed") == 2
            # auv-b has no CTD entity: said before dispatch (the CTD's label is checked by EntityList)
            missing = [n for n in notices if n["kind"] == "entity_missing"]
            assert [n["vehicle"] for n in missing] == ["auv-2"] and "CTD" in missing[0]["message"]
            views = fleet.vehicle_views()
            assert views["auv-1"]["system"] == "auv-a" and views["auv-1"]["status"] == "done"
            assert views["auv-1"]["position"] == pytest.approx(list(a.position()), abs=1e-5)
            # no FuelLevel: the energy model spent the plan's energy of the steps done
            spent = sum(s.energy_wh for s in plan.steps if s.vehicle == "auv-1")
            assert fleet.battery_wh("auv-1") == pytest.approx(700 - spent, abs=1e-6)
            assert fleet.progress()["fraction"] == 1.0
            assert fleet.actual_makespan() > 0 and fleet.planned_makespan() == pytest.approx(plan.makespan_s, abs=1)
    run(go())


def test_failure_mid_plan_in_the_vehicles_words(solved):
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, mult=40, fail_at=1)
        b = standin("auv-b", 0x0102, mult=40)
        async with Rig(a, b) as rig:
            fleet = ImcFleet(plan, mission, FleetOptions(kind="imc", time_scale=40, bindings=bindings()), rig.link)
            await fleet.dispatch()
            assert await until(lambda: fleet.failure is not None, 60.0, drive(fleet))
            assert fleet.failure == "auv-1 (auv-a): Attitude: no valid altitude measurements"
            kinds = {(n["kind"], n["vehicle"]) for n in fleet.drain_notices()}
            assert ("plan_failed", "auv-1") in kinds and ("vehicle_error", "auv-1") in kinds
            mine = [r for r in fleet.records.values() if r.vehicle == "auv-1"]
            assert any(r.status == "abandoned" for r in mine) and not any(r.status == "pending" for r in mine)
            assert await until(lambda: fleet.done, 90.0, drive(fleet))  # the other one still finishes
    run(go())


def test_contact_lost_and_regained_then_abort_stops(solved):
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, mult=2)
        b = standin("auv-b", 0x0102, mult=2)
        async with Rig(a, b) as rig:
            fleet = ImcFleet(plan, mission, FleetOptions(kind="imc", time_scale=2, bindings=bindings()), rig.link,
                             contact_lost_s=1.0)
            await fleet.dispatch()
            fleet.drain_notices()
            a.silent = True
            assert await until(lambda: any(n["kind"] == "contact_lost" for n in fleet._notices), 10.0, drive(fleet))
            a.silent = False
            assert await until(lambda: any(n["kind"] == "contact_regained" for n in fleet._notices), 10.0,
                               drive(fleet))
            assert {n["vehicle"] for n in fleet.drain_notices()} == {"auv-1"}
            await fleet.hold({"auv-2"})
            assert b.requests[-1][0] == "STOP" and b.requests[-1][2] == imc_export.plan_id_for(plan, "auv-2")
            assert a.requests[-1][0] == "START" and not fleet.done
            await fleet.hold()
            assert a.requests[-1][0] == "STOP" and fleet.done
            assert all(r.status in ("abandoned", "cancelled", "done") for r in fleet.records.values())
            assert await until(lambda: a.state == "READY" and b.state == "READY")
    run(go())


@contextlib.contextmanager
def kept_standins(mult: float) -> Iterator[tuple[VehicleStandIn, VehicleStandIn]]:
    """Two stand-ins that outlive a link (the vehicles run on while the server restarts)."""
    a = standin("auv-a", 0x0101, mult=mult)
    b = standin("auv-b", 0x0102, mult=mult)
    try:
        yield a, b
    finally:
        a.close()
        b.close()


@contextlib.asynccontextmanager
async def second_link(a: VehicleStandIn, b: VehicleStandIn) -> AsyncIterator[ImcLink]:
    """A new link on the same port, as the restarted server has; closed at the end."""
    link2 = ImcLink(("127.0.0.1", LINK_PORT), [a.address, b.address], OWN_ID)
    await link2.start()
    try:
        yield link2
    finally:
        await link2.close()


def test_snapshot_restore_goes_on_without_redispatch(solved):
    plan, mission = solved
    opts = FleetOptions(kind="imc", time_scale=20, bindings=bindings())

    async def go():
        with kept_standins(20) as (a, b):
            async with Rig(a, b, keep_standins=True) as rig:
                fleet = ImcFleet(plan, mission, opts, rig.link)
                await fleet.dispatch()
                assert await until(lambda: any(r.status == "done" for r in fleet.records.values()), 60.0,
                                   drive(fleet))
                snap = json.loads(json.dumps(fleet.snapshot()))  # what the store keeps
                done_before = {k: r.to_dict() for k, r in fleet.records.items() if r.status == "done"}
            # the server is down a moment (the stand-ins run on), then a new link on the same port
            await asyncio.sleep(1.0)
            async with second_link(a, b) as link2:
                starts = len(a.requests) + len(b.requests)
                # the executive may hand only the kind: bindings and time scale come from the snapshot
                fleet2 = ImcFleet.restore(snap, [(plan, mission)], FleetOptions(kind="imc"), link2)
                assert fleet2.options.bindings == bindings() and fleet2.time_scale == 20
                assert not fleet2.done
                assert await until(lambda: fleet2.done, 90.0, drive(fleet2)), fleet2.vehicle_views()
                assert len(a.requests) + len(b.requests) == starts  # nothing sent again
                assert fleet2.failure is None
                for k, d in done_before.items():
                    assert fleet2.records[k].to_dict() == d  # kept as they were
                assert all(r.status == "done" for r in fleet2.records.values())
                assert fleet2.delivered() == {"ctd-1", "ctd-2"}
                assert fleet2.t >= snap["sim_time_s"]
    run(go())


def test_restore_folds_in_what_was_stored_after_the_snapshot(solved):
    """A SIGKILL lands between two snapshots: the step events stored after the last one happened
    on the vehicles and the telemetry cannot say them again. The restored fleet takes them as
    they are and does not say them again. (On DUNE the events stored before the kill changed.)"""
    plan, mission = solved
    opts = FleetOptions(kind="imc", time_scale=20, bindings=bindings())

    async def go():
        with kept_standins(20) as (a, b):
            async with Rig(a, b, keep_standins=True) as rig:
                fleet = ImcFleet(plan, mission, opts, rig.link)
                await fleet.dispatch()
                snap = json.loads(json.dumps(fleet.snapshot()))  # the last snapshot before the kill
                later: list[dict] = []

                def step() -> None:
                    fleet.advance(0.0, 0.0)
                    later.extend({"type": "event", **e} for e in fleet.drain_events())
                    later.extend({"type": "vehicle", **n} for n in fleet.drain_notices())

                assert await until(lambda: any(r.status == "done" for r in fleet.records.values()), 60.0, step)
                stored = {k: r.to_dict() for k, r in fleet.records.items() if r.status != "pending"}
            async with second_link(a, b) as link2:
                fleet2 = ImcFleet.restore(snap, [(plan, mission)], FleetOptions(kind="imc"), link2)
                assert fleet2.fold_in(later) is True
                for k, d in stored.items():
                    if d["status"] == "done":
                        assert fleet2.records[k].to_dict() == d
                    else:  # running at the kill: its start is kept
                        assert fleet2.records[k].actual_start_s == d["actual_start_s"]
                said: list[dict] = []

                def step2() -> None:
                    fleet2.advance(0.0, 0.0)
                    said.extend(fleet2.drain_events())

                assert await until(lambda: fleet2.done, 90.0, step2), fleet2.vehicle_views()
                assert fleet2.failure is None
                done_keys = {(d["plan_id"], d["step"]) for d in stored.values() if d["status"] == "done"}
                assert not [e for e in said if (e["plan_id"], e["step"]) in done_keys], said
                assert all(r.status == "done" for r in fleet2.records.values())
    run(go())


def test_switch_after_a_vehicle_ended_its_part_unseen_does_not_fail(solved):
    """At a replan on DUNE one vehicle had just completed its part (the executive, paused for the
    solve, had not folded it in yet): the STOP sent to it was answered FAILURE "no plan is
    running, request ignored", without a plan id, and that answer failed the execution. Broken
    once: with every PlanControl FAILURE taken as the plan's, this fails with those words."""
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, mult=20)
        b = standin("auv-b", 0x0102, mult=20)
        async with Rig(a, b) as rig:
            fleet = ImcFleet(plan, mission, FleetOptions(kind="imc", time_scale=20, bindings=bindings()), rig.link)
            await fleet.dispatch()
            # the vehicles run to the end of their parts while nothing is folded in
            assert await until(lambda: a.state == "READY" and b.state == "READY", 90.0)
            assert all(bd.status == "active" for bd in fleet.bound.values())
            new = plan.model_copy(update={"id": plan.id + "-r2"})
            await fleet.switch_plan(new, mission)
            assert a.requests[1][0] == "STOP" and a.requests[-1][0] == "START"
            assert await until(lambda: any(r.status == "running" for r in fleet.records.values() if r.plan_no == 1),
                               20.0, drive(fleet))
            assert fleet.failure is None, fleet.failure
            assert {bd.status for bd in fleet.bound.values()} == {"active"}
            await fleet.hold()
    run(go())


def test_switch_plan_stops_and_dispatches_the_new_one(solved):
    plan, mission = solved

    async def go():
        a = standin("auv-a", 0x0101, mult=5)
        b = standin("auv-b", 0x0102, mult=5)
        async with Rig(a, b) as rig:
            fleet = ImcFleet(plan, mission, FleetOptions(kind="imc", time_scale=5, bindings=bindings()), rig.link)
            await fleet.dispatch()
            assert await until(lambda: any(r.status == "running" for r in fleet.records.values()), 20.0,
                               drive(fleet))
            new = plan.model_copy(update={"id": plan.id + "-r"})
            await fleet.switch_plan(new, mission)
            assert [r[0] for r in a.requests] == ["START", "STOP", "START"]
            assert a.requests[-1][2] == imc_export.plan_id_for(new, "auv-1")
            assert len(fleet.plans) == 2 and fleet.plans[1]["offset_s"] > 0
            old = [r for r in fleet.records.values() if r.plan_no == 0]
            assert {r.status for r in old} <= {"abandoned", "cancelled", "done"}
            assert any(r.status == "abandoned" for r in old)
            assert any(e["kind"] == "abandoned" for e in fleet.drain_events())
            assert await until(lambda: any(r.status == "running" for r in fleet.records.values() if r.plan_no == 1),
                               20.0, drive(fleet))
            await fleet.hold()
    run(go())


# -- the app ---------------------------------------------------------------------------------------
def test_systems_route_lists_the_heard_systems(tmp_path):
    from fastapi.testclient import TestClient

    from pierside.api.app import create_app
    from pierside.config import load_settings

    a = VehicleStandIn("auv-a", 0x0101, [("127.0.0.1", 6103)]).start()
    try:
        env = {"PIERSIDE_DATA_DIR": str(tmp_path), "PIERSIDE_OPERATOR_TOKEN": "t" * 24,
               "PIERSIDE_IMC_BIND": "127.0.0.1:6103", "PIERSIDE_IMC_PEERS": f"127.0.0.1:{a.port}"}
        with TestClient(create_app(load_settings(env))) as client:
            deadline = time.monotonic() + 20
            body: list = []
            while time.monotonic() < deadline and not (body and body[0]["name"] == "auv-a"):
                body = client.get("/api/systems").json()
                time.sleep(0.1)
            assert len(body) == 1
            s = body[0]
            assert s["name"] == "auv-a" and s["imc_id"] == 0x0101 and s["address"] == f"127.0.0.1:{a.port}"
            assert s["plan"]["state"] == "READY" and s["op_mode"] == "SERVICE" and s["commanded"] is False
            assert len(s["position"]) == 2
        with TestClient(create_app(load_settings({**env, "PIERSIDE_IMC_PEERS": ""}))) as client:
            assert client.get("/api/systems").json() == []
    finally:
        a.close()


def test_non_loopback_imc_settings_are_refused(tmp_path):
    from pierside.config import load_settings

    env = {"PIERSIDE_DATA_DIR": str(tmp_path), "PIERSIDE_OPERATOR_TOKEN": "t" * 24}
    with pytest.raises(SystemExit, match="not on loopback"):
        load_settings({**env, "PIERSIDE_IMC_PEERS": "127.0.0.1:6002,10.0.10.85:6002"})
    with pytest.raises(SystemExit, match="host:port"):
        load_settings({**env, "PIERSIDE_IMC_PEERS": "127.0.0.1"})
    s = load_settings({**env, "PIERSIDE_IMC_PEERS": "127.0.0.1:6002, 127.0.0.1:6003", "PIERSIDE_IMC_ID": "0x4f51"})
    assert s.imc_peers == [("127.0.0.1", 6002), ("127.0.0.1", 6003)] and s.imc_id == 0x4F51
    assert load_settings(env).imc_peers == []


def test_fleet_provider_kinds_create_and_restore(solved):
    from pierside.execution.fleets import Fleets
    from pierside.execution.simulator import FleetSimulator

    plan, mission = solved
    sim_only = Fleets(None)
    assert sim_only.kinds() == {"sim"}
    assert isinstance(sim_only.create(plan, mission, FleetOptions(seed=3)), FleetSimulator)
    with pytest.raises(ValueError, match="PIERSIDE_IMC_PEERS"):
        sim_only.create(plan, mission, FleetOptions(kind="imc", bindings=bindings()))
    with pytest.raises(ValueError, match="sea"):
        sim_only.create(plan, mission, FleetOptions(sea="typhoon"))
    with pytest.raises(ValueError, match="snapshot cannot be read"):  # the simulator resumes only from its own
        sim_only.restore({}, [(plan, mission)], FleetOptions())

    async def go():
        a = standin("auv-a", 0x0101)
        b = standin("auv-b", 0x0102, fuel_pct=55.0)
        async with Rig(a, b) as rig:
            fleets = Fleets(rig.link)
            assert fleets.kinds() == {"sim", "imc"}
            fleet = fleets.create(plan, mission, FleetOptions(kind="imc", time_scale=5, bindings=bindings()))
            assert isinstance(fleet, ImcFleet) and fleet.kind == "imc"
            # battery: FuelLevel when the vehicle sends it (percent of the mission's battery_wh)
            assert await until(lambda: rig.link.systems[0x0102].fuel_pct is not None)
            assert fleet.battery_wh("auv-2") == pytest.approx(0.55 * 700)
            assert fleet.battery_wh("auv-1") == pytest.approx(700)  # none sent: the energy model, nothing spent
            with pytest.raises(ValueError, match="never dispatched"):
                fleets.restore(fleet.snapshot(), [(plan, mission)], FleetOptions(kind="imc", bindings=bindings()))
            with pytest.raises(BindingError):
                fleets.create(plan, mission, FleetOptions(kind="imc", bindings={"auv-1": "auv-a", "ghost": "auv-b"}))
    run(go())


def test_cli_systems_and_dispatch_talk_to_the_server(tmp_path, capsys):
    import threading

    import uvicorn
    from imc_standin import free_udp_port

    from pierside.api.app import create_app
    from pierside.cli import main
    from pierside.config import load_settings

    a = VehicleStandIn("auv-a", 0x0101, [("127.0.0.1", 6104)]).start()
    port = free_udp_port()  # a free TCP port is as likely free; the server says if not
    env = {"PIERSIDE_DATA_DIR": str(tmp_path), "PIERSIDE_OPERATOR_TOKEN": "t" * 24,
           "PIERSIDE_IMC_BIND": "127.0.0.1:6104", "PIERSIDE_IMC_PEERS": f"127.0.0.1:{a.port}"}
    server = uvicorn.Server(uvicorn.Config(create_app(load_settings(env)), host="127.0.0.1", port=port,
                                           log_level="warning"))
    t = threading.Thread(target=server.run, daemon=True)
    t.start()
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            capsys.readouterr()
            if main(["systems", "--server", url]) == 0 and "auv-a" in capsys.readouterr().out:
                break
            time.sleep(0.3)
        assert main(["systems", "--server", url]) == 0
        out = capsys.readouterr().out
        assert "auv-a" in out and "0x101" in out and "READY" in out
        assert main(["dispatch", "p-none", "--bind", "auv-1", "--server", url]) == 2  # not VEHICLE=SYSTEM
        # the executions route answers for itself (an unknown plan here): its error is printed, rc 1
        assert main(["dispatch", "p-none", "--bind", "auv-1=auv-a", "--server", url, "--token", "t" * 24]) == 1
        assert '"detail"' in capsys.readouterr().out
    finally:
        server.should_exit = True
        t.join(10)
        a.close()
