"""Exported plans on the real DUNE (../shared/dune): what the plan says is what the vehicle does.

Each test starts its own DUNE (instance 5 or 6, udp 6007/6008, telemetry to 127.0.0.1:6201/6202)
and stops it by its PID. Missions are small, in the part of DUNE's bathymetry (APDL, Leixões)
deep enough for a 2 m altitude, and take a quarter of an hour of vehicle time at most.
Tolerances (measured, docs/dune.md): a PopUp within 5 s of its planned 49 s; a loiter (run-out
plus time on the circle) within 10 s; a transit within 15 s + 10 % (the simulated navigation
drifts 30 m along the track on a first dive, and DUNE ends a Goto about 5 m short); a timed hold
releases the vehicle within 12 s of its time (a hold after a loiter first drives back from the
circle to the point).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest
from dune_harness import Dune, Run
from requirements import require

from pierside.core import dune_timing
from pierside.core.planner import plan_mission
from pierside.execution import imc_export
from pierside.execution import maneuvers as mv
from pierside.models.mission import Mission
from pierside.models.plan import PlanDocument

DEPOT = [-8.703397, 41.182031]  # about 11 m of water in DUNE's bathymetry, as are the points below
CAMERA_POINT = [-8.70698, 41.18005]  # 372 m from the depot: a PopUp before the sample
BOX = [[-8.7062, 41.1806], [-8.7056, 41.1806], [-8.7056, 41.1803], [-8.7062, 41.1803], [-8.7062, 41.1806]]
MOVE_TOL, MOVE_TOL_S = 0.10, 15.0
POPUP_TOL_S = 5.0
LOITER_TOL_S = 10.0
HOLD_TOL_S = 12.0


def _move_ok(actual: float, planned: float) -> bool:
    return abs(actual - planned) <= MOVE_TOL_S + MOVE_TOL * planned


def _mission(*, survey: bool, altimeter: bool = True) -> Mission:
    tasks: list[dict] = [{"id": "cam-1", "type": "sample", "payload": "camera", "point": CAMERA_POINT,
                          "duration_s": 30}]
    if survey:
        tasks.append({"id": "box-1", "type": "survey", "payload": "sidescan",
                      "area": {"type": "Polygon", "coordinates": [BOX]}})
    return Mission.model_validate({
        "name": "dune-short",
        "vehicles": [{"id": "auv", "depot": DEPOT, "speed_mps": 1.0, "battery_wh": 700, "altimeter": altimeter,
                      "payloads": ["sidescan", "camera"],
                      # DUNE's Simulation profile has no payload entities: switch nothing
                      "entities": {"sidescan": None, "camera": None}}],
        "tasks": tasks, "settings": {"communicate_s": 30}})


def _plan(mission: Mission) -> PlanDocument:
    plan = plan_mission(mission, engine="fleet", time_limit_s=2.0, mission_id="m-dune").plan
    assert plan.status == "solved" and plan.check is not None and plan.check.valid, plan.message
    return plan


@pytest.fixture
def dune_factory() -> Iterator:
    started: list[Dune] = []

    def start(vehicle: str, instance: int, **kw: object) -> Dune:
        assert instance in (5, 6)  # the instances this helper may use
        d = Dune(vehicle, instance, 6196 + instance, lat=DEPOT[1], lon=DEPOT[0], **kw)  # type: ignore[arg-type]
        started.append(d)
        d.wait_ready()
        d.settle(8.0)  # right after start DUNE may refuse or abort a plan: "CPU usage is too high"
        return d

    yield start
    for d in started:
        d.stop()


# DUNE's own health checks that abort a plan when the machine starves it of CPU (seen at load
# average 20-38 on 2 cores): not the plan's fault, so the run is tried again (twice at most)
STARVED = ("entity state timeout", "no measurements available", "CPU usage is too high", "vehicle state timeout")


def _run(new_dune: Callable[[], Dune], make_spec: Callable[[float], object], *, timed: bool = False,
         late_s: float = 0.0, timeout_s: float = 240) -> Run:
    """Run the plan `make_spec(dispatch_at)` on a DUNE from `new_dune()`, on a fresh one if DUNE
    starved. `dispatch_at` is `late_s` before now in the vehicle's clock; a timed run's times count
    from it."""
    # a starved DUNE (its daemon refuses: "CPU usage is too high", or aborts half-way) is stopped
    # and the plan run again on a fresh one, back at the depot: sent again to the same vehicle it
    # would start from wherever the aborted run left it (a fresh-clone CI run measured a transit
    # 100 s short that way), and one CI run met three refusals in a row
    for _ in range(4):
        d = new_dune()
        at = d.clock + 5.0 - late_s
        run = d.run_plan(make_spec(at), t0=at if timed else None, timeout_s=timeout_s)
        if not (run.result == "failed" and run.errors and all(any(x in e for x in STARVED) for e in run.errors)):
            return run
        d.stop()
    return run


def _rows(mans: list[mv.Maneuver], run: Run) -> list[tuple[mv.Maneuver, float]]:
    got = run.durations()
    return [(m, got[m.man_id]) for m in mans if m.man_id in got]


def test_no_altimeter_vehicle_completes_its_plan(dune_factory):
    require("dune")
    mission = _mission(survey=True, altimeter=False)
    plan = _plan(mission)
    assert any("auv has no altimeter: its sidescan survey of box-1 runs at 3 m depth" in n for n in plan.notes)
    assert {g["z_units"] for g in imc_export.decode_plan_specification(
        imc_export.export_vehicle_plan(plan, mission, "auv"))} == {"DEPTH"}
    run = _run(lambda: dune_factory("lauv-xplore-1", 6, mult=10, altimeter=False),
               lambda _at: imc_export.plan_specification(plan, mission, "auv"))
    assert run.result == "completed", (run.result, run.errors, run.info[-3:])
    assert "plan completed" in run.info
    got = run.durations()
    assert all(k in got for k in (m.man_id for m in mv.vehicle_maneuvers(plan, mission, "auv")))


def test_planned_popups_and_loiters_match_dune(dune_factory):
    require("dune")
    mission = _mission(survey=False)
    plan = _plan(mission)
    mans = mv.vehicle_maneuvers(plan, mission, "auv")
    # out of the loiter a FollowPath from its point: DUNE goes back to it first (dune_timing)
    assert [m.kind for m in mans] == ["Goto", "PopUp", "Loiter", "FollowPath", "StationKeeping"]
    run = _run(lambda: dune_factory("lauv-noptilus-1", 5, mult=10),
               lambda _at: imc_export.plan_specification(plan, mission, "auv"))
    assert run.result == "completed", (run.result, run.errors, run.info[-3:])
    rows = _rows(mans, run)
    assert len(rows) == len(mans)
    for m, actual in rows:
        if isinstance(m, mv.PopUp):
            assert abs(actual - dune_timing.POPUP_S) <= POPUP_TOL_S, (m.man_id, actual)
        elif isinstance(m, mv.Loiter):  # the run-out and the time on the circle, both planned
            assert abs(actual - m.expected_s) <= LOITER_TOL_S, (m.man_id, actual, m.expected_s)
        elif isinstance(m, (mv.Goto, mv.FollowPath)):
            assert _move_ok(actual, m.expected_s), (m.man_id, actual, m.expected_s)
    # each plan step (a move with its PopUp) against the plan's duration for it
    for i, s in enumerate(plan.steps):
        if s.action == "move":
            actual = sum(a for m, a in rows if m.step == i)
            assert _move_ok(actual, s.duration_s), (i, actual, s.duration_s)


def test_timed_plan_keeps_the_planned_pace_when_late(dune_factory):
    require("dune")
    mission = _mission(survey=False)
    plan = _plan(mission)
    late_s = 150.0  # dispatched "150 s ago" in the vehicle's clock: late from the start
    mans = mv.vehicle_maneuvers(plan, mission, "auv", timed=True, padding_s=60.0)
    run = _run(lambda: dune_factory("lauv-noptilus-1", 6, mult=10),
               lambda at: imc_export.plan_specification(plan, mission, "auv", timed=True, padding_s=60.0,
                                                        dispatch_at=at), timed=True, late_s=late_s, timeout_s=300)
    assert run.result == "completed", (run.result, run.errors, run.info[-3:])
    got = run.durations()
    first = next(m for m in mans if m.action == "move" and m.role == "step")
    # the late vehicle moves at its planned 1 m/s (a ScheduledGoto drove it at its 1.6 m/s cap)
    assert _move_ok(got[first.man_id], first.expected_s), (got[first.man_id], first.expected_s)
    # the holds release the vehicle at their planned (padded) times, in the vehicle's clock
    holds = [m for m in mans if isinstance(m, mv.ScheduledGoto) and m.role == "wait"]
    assert holds
    late = 0
    for m in holds:
        start, end = run.maneuvers[m.man_id]
        if start < m.arrival_s:  # reached early: held until its time
            assert abs(end - m.arrival_s) <= HOLD_TOL_S, (m.man_id, start, end, m.arrival_s)
        else:  # reached late: no waiting on top of the delay, only the drive back from the loiter
            # circle to the hold's point (measured 15.6 s at 1 m/s; a wait for the padding is 60 s)
            late += 1
            assert end - start <= dune_timing.LOITER_JOIN_M / 1.0 + 5.0, (m.man_id, start, end, m.arrival_s)
    # dispatched 150 s late with 60 s of padding an action: the run met a hold late (measured: its one
    # hold, 29 s late), the case this test is about, checked above and not skipped by an `if`
    assert late >= 1, [(m.man_id, run.maneuvers[m.man_id], m.arrival_s) for m in holds]


SHALLOW_WARNING = "water column not deep enough"


def test_a_plan_that_knows_the_water_gets_no_shallow_water_warning(dune_factory, tmp_path):
    """Leixões' area-4 lies in 2.2-5 m of water in the APDL soundings DUNE simulates: surveyed at a
    sidescan's 5 m altitude DUNE warns "water column not deep enough for altitude control"; with
    the examples' chart the plan works there at a depth and DUNE has nothing to say. The vehicle
    needs 3 m of water: DUNE's bottom tracking (Control.Path.VectorField) holds 2.5 m above the
    bottom near it and warns the same words in less water at any depth (seen at min depth 2 m:
    "( 2.38 < 2.50 )")."""
    require("dune")
    import json
    import os
    from pathlib import Path

    from conftest import load_example

    example = load_example("leixoes-phase1.json")
    area = next(t for t in example["tasks"] if t["id"] == "area-4")
    doc = {"name": "dune-harbour", "vehicles": [{"id": "auv", "depot": DEPOT, "speed_mps": 1.0, "battery_wh": 700,
                                                  "payloads": ["sidescan"], "min_depth_m": 3.0,
                                                  "entities": {"sidescan": None}}],
           "tasks": [area], "settings": {"communicate_s": 30},
           "keep_out": example["keep_out"], "depth": example["depth"]}
    charted = Mission.model_validate(doc)
    blind = Mission.model_validate({k: v for k, v in doc.items() if k not in ("keep_out", "depth")})
    warnings = {}
    for name, mission, instance in (("charted", charted, 5), ("blind", blind, 6)):
        log = Path(os.environ.get("TMPDIR", "/tmp")) / f"dune-test-{instance}.log"
        plan = _plan(mission)
        units = {g["z_units"] for g in imc_export.decode_plan_specification(
            imc_export.export_vehicle_plan(plan, mission, "auv")) if g["action"] == "survey"}
        assert units == ({"DEPTH"} if name == "charted" else {"ALTITUDE"}), (name, units)
        run = _run(lambda k=instance: dune_factory("lauv-noptilus-1", k, mult=10),
                   lambda _at, p=plan, m=mission: imc_export.plan_specification(p, m, "auv"), timeout_s=300)
        warnings[name] = (run.result, log.read_text(errors="replace").count(SHALLOW_WARNING), run.errors[:1])
        (tmp_path / f"{name}.json").write_text(json.dumps(plan.model_dump(mode="json", by_alias=True)))
    print("DUNE on area-4:", warnings)
    assert warnings["charted"][:2] == ("completed", 0), warnings
    # the same tasks planned blind: DUNE warns in that water at an altitude, or (3 m transits into
    # 3 m of water) does not complete the plan ("Path Control: along-track divergence error" at
    # load 3; at load 26 it timed out): either way not the clean run of the charted plan
    assert warnings["blind"][1] > 0 or warnings["blind"][0] != "completed", warnings
