"""Limits on board and the plan database (issue 20, items 2 and 3) on a real DUNE.

One DUNE (lauv-noptilus-1, instance 12: udp 127.0.0.1:6014, x10, `--lost-comms 30`) sends its
telemetry to Pierside's IMC link (127.0.0.1:6451) and to a passive listener of the test's own
(127.0.0.1:6452, `dune_harness.Watch`: it sends no Heartbeat), which keeps what DUNE said of its
plans in DUNE's own clock. The link runs on one event loop in a thread for the whole module, so its
Heartbeat never stops between the tests (the lost-comms supervisor would start its plan 3 s of wall
clock after it did). The mission: a CTD sample ~130 m from the depot and a communicate there.
The DUNE started here is stopped by its PID in the fixture. Loopback only.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import threading
import time
from collections.abc import Coroutine
from typing import Any

import pytest
from dune_harness import Watch, start_vehicles, stop_vehicles
from requirements import require
from waiting import until

from pierside.core.planner import plan_mission
from pierside.execution import imc_export, imc_onboard
from pierside.execution.fleet import DispatchError, FleetOptions
from pierside.execution.imc_fleet import ImcFleet
from pierside.execution.imc_link import ImcLink
from pierside.models.mission import Mission
from pierside.models.plan import PlanDocument

INSTANCE, MULT, LOST_COMMS_S = 12, 10, 30
LINK = ("127.0.0.1", 6451)
WATCH_PORT = 6452
NAME, VID, IMC_ID = "lauv-noptilus-1", "noptilus-1", 0x001A
LON, LAT = -8.704, 41.186
TRANSIENT = ("CPU usage is too high", "entity state timeout", "no answer from lauv-noptilus-")
SHALLOW_M = 1.5  # the max depth test (b) sends: the plan's transits are at 3 m


class LoopThread:
    """One asyncio loop in a thread for the module: the link on it keeps beating between tests."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, name="dune-onboard-loop", daemon=True)
        self.thread.start()

    def run(self, coro: Coroutine[Any, Any, Any], timeout: float = 300.0) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5.0)
        self.loop.close()


@dataclasses.dataclass
class Rig:
    loop: LoopThread
    link: ImcLink
    watch: Watch
    plan: PlanDocument
    mission: Mission
    breached: dict[str, Any] = dataclasses.field(default_factory=dict)


def mission() -> Mission:
    return Mission.model_validate({
        "name": "dune-onboard",
        "vehicles": [{"id": VID, "depot": [LON, LAT], "speed_mps": 1.0, "battery_wh": 700, "move_w": 14,
                      "payloads": ["ctd"], "entities": {"ctd": None}}],
        "tasks": [{"id": "ctd-1", "type": "sample", "payload": "ctd", "point": [LON + 0.0014, LAT - 0.0004]}],
        "settings": {"communicate_s": 20, "sample_s": 30}})


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    require("dune")
    m = mission()
    plan = plan_mission(m, engine="fleet", time_limit_s=1.0, mission_id="m-dune-onboard").plan
    assert plan.status == "solved", plan.message
    watch = Watch(WATCH_PORT)
    loop = LoopThread()
    link = ImcLink(LINK, [("127.0.0.1", 6002 + INSTANCE)], 0x4F50)
    procs: list = []
    try:
        loop.run(link.start())
        procs = start_vehicles([(INSTANCE, NAME, LON, LAT)], f"{LINK[0]}:{LINK[1]}", MULT,
                               tmp_path_factory.mktemp("dune-onboard"), more_peers=(watch.address,),
                               args=("--lost-comms", str(LOST_COMMS_S)))

        async def ready() -> bool:
            return await until(lambda: (s := link.system_named(NAME)) is not None and s.position is not None
                               and s.op_mode == "SERVICE" and s.entities is not None, 60.0)

        assert loop.run(ready()), link.systems
        yield Rig(loop, link, watch, plan, m)
    finally:
        stop_vehicles(procs)
        if link.running:
            loop.run(link.close())
        loop.close()
        watch.close()


async def _dispatch(fleet: ImcFleet) -> None:
    """As an operator would: DUNE's refusals right after its start are sent again."""
    said = []
    for _ in range(6):
        try:
            await fleet.dispatch()
            return
        except DispatchError as e:
            assert any(w in e.reason for w in TRANSIENT), e.reason
            said.append(e.reason)
            await asyncio.sleep(3.0)
    raise AssertionError(f"DUNE kept refusing: {said}")


def _onboard(notices: list[dict[str, Any]]) -> dict[str, Any]:
    got = [n for n in notices if n["kind"] == "onboard"]
    assert len(got) >= 1, notices
    return got[-1]["onboard"]


def _limits(doc: dict[str, Any]) -> imc_onboard.Limits:
    area = doc["area"]
    return imc_onboard.Limits(**{**doc, "area": imc_onboard.Area(**area) if area else None})


def test_limits_read_back_from_dune_equal_those_derived_and_it_runs_its_part_from_its_plan_database(rig):
    require("dune")
    link = rig.link
    opts = FleetOptions(kind="imc", time_scale=MULT, bindings={VID: NAME})

    async def go() -> dict[str, Any]:
        fleet = ImcFleet(rig.plan, rig.mission, opts, link)
        await _dispatch(fleet)
        ob = _onboard(fleet.drain_notices())
        s = link.system_named(NAME)
        assert s is not None
        # what DUNE says it holds, asked again here: the limits derived from the part, exactly
        res = await link.read_limits(NAME)
        assert res.ok and res.data is not None, res
        held = imc_onboard.from_message(res.data)
        derived = _limits(ob["limits_derived"])
        assert imc_onboard.differences(held, _limits(ob["limits_sent"])) == []
        assert [d for d in imc_onboard.differences(held, derived) if not d.startswith(
            ("max_altitude", "min_speed", "max_speed", "max_vrate"))] == []  # those it had are kept (none here)
        assert held.max_depth_m == pytest.approx(3.0 + imc_onboard.DEPTH_MARGIN_M)
        assert held.max_speed_mps is None  # none derived (the surface's waves), none held by a stock LAUV
        assert held.area is not None and held.area.width_m > 2 * imc_onboard.AREA_MARGIN_M
        print("limits before:", ob["limits_before"], "\nlimits on board:", imc_onboard.describe(held))
        # its part and lost_comms are in its plan database, as sent
        pid = imc_export.plan_id_for(rig.plan, VID)
        got = await link.plan_db(NAME, "GET", pid)
        assert got.ok and got.data is not None, got
        assert got.data["spec_fields"] == imc_onboard.fields_of(imc_export.plan_specification(rig.plan, rig.mission, VID))
        lc = await link.plan_db(NAME, "GET", imc_onboard.LOST_COMMS_PLAN_ID)
        assert lc.ok and lc.data is not None, lc
        assert ob["lost_comms_supervisor"] is True and ob["lost_comms_plan_id"] == "lost_comms"
        info = await link.plan_db(NAME, "GET_INFO", imc_onboard.LOST_COMMS_PLAN_ID)
        assert info.ok and info.data is not None and info.data["md5"] == ob["lost_comms_md5"], info
        # started by its id: DUNE runs the plan of that id
        assert await until(lambda: s.plan.state == "EXECUTING" and s.plan.plan_id == pid, 20.0), s.plan
        await fleet.hold()
        assert await until(lambda: s.plan.state != "EXECUTING", 20.0)
        return {"outcome": s.plan.last_outcome, "state": s.plan.state}

    after_stop = rig.loop.run(go())
    print("after STOP:", after_stop)


def _shallow(real):
    """A test helper's limits: the derived ones with a max depth shallower than the plan's transits."""
    def derive(*a: Any, **kw: Any) -> tuple[imc_onboard.Limits, list[str]]:
        lim, notes = real(*a, **kw)
        return dataclasses.replace(lim, max_depth_m=SHALLOW_M), [*notes, f"test: max depth {SHALLOW_M} m"]
    return derive


def _breach(rig: Rig, monkeypatch: pytest.MonkeyPatch) -> dict[str, Any]:
    """Dispatch with a max depth of SHALLOW_M and follow the part until DUNE stops it."""
    monkeypatch.setattr(imc_onboard, "derive_limits", _shallow(imc_onboard.derive_limits))
    link = rig.link
    fleet = ImcFleet(rig.plan, rig.mission, FleetOptions(kind="imc", time_scale=MULT, bindings={VID: NAME}), link)

    async def go() -> dict[str, Any]:
        await _dispatch(fleet)
        notices = fleet.drain_notices()
        ob = _onboard(notices)
        t0 = link.system_named(NAME).clock_ts
        alerts: list[dict[str, Any]] = []

        def step() -> None:
            fleet.advance(0.0, 0.0)
            notices.extend(fleet.drain_notices())
            alerts.extend(fleet.drain_alerts())

        assert await until(lambda: fleet.failure is not None and alerts, 60.0, step), fleet.vehicle_views()
        return {"failure": fleet.failure, "alerts": alerts, "notices": notices, "onboard": ob,
                "stopped_after_s": link.system_named(NAME).clock_ts - t0}

    out = rig.loop.run(go())
    monkeypatch.undo()
    rig.breached.update(out)
    return out


def test_dune_stops_a_vehicle_driven_past_its_limits_and_the_execution_says_why(rig, monkeypatch):
    require("dune")
    out = _breach(rig, monkeypatch)
    print("DUNE stopped it after", round(out["stopped_after_s"], 1), "s of its clock:", out["failure"])
    assert out["onboard"]["limits_read_back"]["max_depth_m"] == SHALLOW_M
    words = f"Operational Limits: depth:{SHALLOW_M:.2f}"  # DUNE's: "Operational Limits: depth:1.55 > 1.50;"
    assert out["failure"].startswith(f"{VID} ({NAME}): Operational Limits: depth:"), out["failure"]
    assert f"> {SHALLOW_M:.2f}" in out["failure"]
    assert any("failed its part: Operational Limits: depth:" in a["message"] for a in out["alerts"]), out["alerts"]
    failed = [n for n in out["notices"] if n["kind"] == "plan_failed"]
    assert failed and failed[0]["message"].startswith("Operational Limits: depth:"), out["notices"]
    assert words[:len("Operational Limits: depth:")] in failed[0]["message"]
    # DUNE's own words to the plan's START, as the listener heard them
    said = [a for a in rig.watch.answers.get(IMC_ID, []) if a[1] == "FAILURE" and a[2] == "START"]
    assert any(a[4].startswith("Operational Limits: depth:") for a in said), said


def test_the_lost_comms_plan_starts_when_the_consoles_heartbeat_stops(rig, monkeypatch):
    """DUNE's Supervisors.AUV.LostComms: after a failed plan, idle at the surface, it starts the
    plan lost_comms once no console's Heartbeat came for its timeout (its clock). Held to what was
    measured: nothing while Pierside beats, the plan Pierside stored once it stops."""
    require("dune")
    if not rig.breached:
        _breach(rig, monkeypatch)
    link, watch = rig.link, rig.watch
    s = link.system_named(NAME)

    async def surfaced() -> bool:
        return await until(lambda: s.depth_m is not None and s.depth_m < 0.2 and s.op_mode == "SERVICE"
                           and s.plan.last_outcome == "FAILURE", 60.0)

    assert rig.loop.run(surfaced()), (s.depth_m, s.op_mode, s.plan)
    lc = rig.loop.run(link.plan_db(NAME, "GET", imc_onboard.LOST_COMMS_PLAN_ID))
    assert lc.ok and lc.data["spec_fields"] is not None  # Pierside's, stored again at this dispatch
    # twice its timeout with Pierside's Heartbeat: it does not start
    seen_from = watch.clock.get(IMC_ID, 0.0)
    time.sleep(2 * LOST_COMMS_S / MULT + 1.0)
    assert not [x for x in watch.states.get(IMC_ID, []) if x[0] >= seen_from and x[2] == "lost_comms"]

    async def last_beat() -> float:
        """Close the link right after it sent a Heartbeat (1 a second of ours: 10 s of DUNE's clock at
        x10): DUNE's clock then, when its timer last started again."""
        n = link.stats["heartbeats_sent"]
        assert await until(lambda: link.stats["heartbeats_sent"] > n, 3.0, every_s=0.002)
        at = watch.clock[IMC_ID]
        await link.close()  # no Heartbeat from here on
        return at

    silent_from = rig.loop.run(last_beat())
    end = time.monotonic() + 4 * LOST_COMMS_S / MULT + 20.0

    def started() -> list[tuple[float, str, str, str, str]]:
        return [x for x in watch.states.get(IMC_ID, []) if x[0] >= silent_from and x[1] == "EXECUTING"
                and x[2] == "lost_comms"]

    while not started() and time.monotonic() < end:
        time.sleep(0.2)
    got = started()
    assert got, watch.states.get(IMC_ID, [])[-10:]
    after = got[0][0] - silent_from
    print(f"lost_comms started {after:.1f} s of DUNE's clock after the last Heartbeat (timeout {LOST_COMMS_S} s)")
    assert LOST_COMMS_S - 1.0 <= after <= LOST_COMMS_S + 15.0, after
    req = [a for a in watch.answers.get(IMC_ID, []) if a[3] == "lost_comms" and a[1] == "SUCCESS"]
    assert req and req[0][4] == "plan loaded", req
    assert got[0][3] == "lc1-goto"
    # it goes to the point at the surface and keeps station there
    while time.monotonic() < end and not [x for x in watch.states[IMC_ID] if x[3] == "lc2-station"]:
        time.sleep(0.2)
    assert [x for x in watch.states[IMC_ID] if x[3] == "lc2-station"], watch.states[IMC_ID][-5:]
    point = rig.breached["onboard"]["lost_comms_point"]
    assert math.dist(point, [LON, LAT]) < 1e-9  # its depot
