"""A routed two-vehicle plan on the real DUNE (../shared/dune): each action and each part as planned.

Two DUNEs at once (instances 15 and 16, udp 6017/6018, telemetry to 127.0.0.1:6461/6462, x10),
started and stopped by their PIDs, each sending only the few messages the test reads (an
`--ini` of its UDP transport's list: 124 messages/s instead of ~7,700, so two of them and the
test's readers keep up on two cores). The mission lies in the part of DUNE's bathymetry (APDL,
Leixões) with 9-12 m of water and carries those soundings: a dredger's zone and a mooring field
bend the transits (FollowPath with corners), a sidescan survey is flown as lawnmower rows, a
CTD cast and a camera sample are loiters, a transit over 300 m ends with a PopUp. Planned by the
product (engine auto) with `min_depth_m` 3 m, exported, run; each maneuver's time is read in the
vehicle's clock from PlanControlState.man_id.

The tolerances are issue 19's: each plan step (a move with its PopUp, a survey, a sample, a
communicate) within 10 s of its planned duration, each vehicle's part within 2 % of its planned
end. Measured, docs/dune.md ("Table I with routed plans"): steps -2.9 to +2.6 s, parts +0.09 to
+0.57 % (two runs). About 2.5 minutes of wall clock (parts of ~960 and ~1,270 s of vehicle time).
Broken once (the previous commit's timing, docs/dune.md's "before"): moves out of a loiter
+12.3 and +12.7 s, a part +2.5 %.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from dune_harness import Dune, Run
from requirements import DUNE_DIR, require

from pierside.core.depth_import import dune_bathymetry
from pierside.core.geo import LocalFrame
from pierside.core.planner import plan_mission
from pierside.execution import imc_export
from pierside.execution import maneuvers as mv
from pierside.models.mission import Mission
from pierside.models.plan import PlanDocument

DEPOT_A = (-8.7030, 41.1824)  # ~12 m of water, as everything below
STEP_TOL_S = 10.0
PART_TOL = 0.02
INSTANCES = {"auv-a": (15, 6461), "auv-b": (16, 6462)}  # this helper's DUNE instances and ports
# what the test reads of DUNE's telemetry; everything else it would send stays home
LEAN_INI = """[Transports.UDP]
Transports                              = PlanControlState,
                                          PlanControl,
                                          VehicleState,
                                          EntityList,
                                          LogBookEntry
"""
# DUNE's own health checks when the machine starves it of CPU (test_dune_export's list): retried
STARVED = ("entity state timeout", "no measurements available", "CPU usage is too high", "vehicle state timeout")


def _mission() -> Mission:
    frame = LocalFrame(*DEPOT_A)

    def at(x: float, y: float) -> list[float]:
        return list(frame.to_lonlat((x, y)))

    def box(x0: float, y0: float, x1: float, y1: float) -> dict:
        (w, s), (e, n) = frame.to_lonlat((x0, y0)), frame.to_lonlat((x1, y1))
        return {"type": "Polygon", "coordinates": [[[w, s], [e, s], [e, n], [w, n], [w, s]]]}

    soundings = dune_bathymetry((DUNE_DIR / "etc" / "simulation" / "bathymetry-apdl.ini").read_text())
    return Mission.model_validate({
        "name": "dune-routes",
        "vehicles": [
            {"id": "auv-a", "depot": list(DEPOT_A), "speed_mps": 1.0, "battery_wh": 700, "payloads": ["sidescan"],
             "min_depth_m": 3.0, "entities": {"sidescan": None}},  # DUNE's Simulation profile: no payload entities
            {"id": "auv-b", "depot": at(-50, -300), "speed_mps": 1.0, "battery_wh": 700,
             "payloads": ["camera", "ctd"], "min_depth_m": 3.0, "entities": {"camera": None, "ctd": None}},
        ],
        "tasks": [
            {"id": "box", "type": "survey", "payload": "sidescan", "area": box(-260, -80, -170, 0)},
            {"id": "ctd-1", "type": "sample", "payload": "ctd", "point": at(-20, -410), "duration_s": 40},
            {"id": "cam-1", "type": "sample", "payload": "camera", "point": at(-300, -300), "duration_s": 45},
        ],
        "settings": {"communicate_s": 30},
        "keep_out": [{"id": "dredger", "reason": "dredger at work", "area": box(-140, -200, -110, 140)},
                     {"id": "moorings", "reason": "mooring field", "area": box(-190, -380, -150, -260)}],
        "depth": {"soundings": [list(s) for s in soundings], "source": "DUNE etc/simulation/bathymetry-apdl.ini"},
    })


@pytest.fixture
def lean_ini(tmp_path: Path) -> Path:
    p = tmp_path / "lean-telemetry.ini"
    p.write_text(LEAN_INI)
    return p


@pytest.fixture
def dunes() -> Iterator[list[Dune]]:
    started: list[Dune] = []
    yield started
    for d in started:
        d.stop()


def _run_part(plan: PlanDocument, mission: Mission, vid: str, ini: Path, started: list[Dune]) -> Run:
    """The vehicle's part on a fresh DUNE at its depot; again on another if DUNE starved."""
    instance, port = INSTANCES[vid]
    depot = mission.vehicle(vid).depot
    run = Run(result="not run")
    for _ in range(3):
        d = Dune("lauv-noptilus-1", instance, port, mult=10, lat=depot[1], lon=depot[0], ini=(ini,))
        started.append(d)
        d.wait_ready()
        d.settle(8.0)  # right after start DUNE may refuse a plan: "CPU usage is too high"
        run = d.run_plan(imc_export.plan_specification(plan, mission, vid), timeout_s=300)
        d.stop()
        if not (run.result == "failed" and run.errors and all(any(x in e for x in STARVED) for e in run.errors)):
            return run
    return run


def test_a_routed_plan_runs_on_dune_as_planned(dunes, lean_ini):
    require("dune")
    mission = _mission()
    plan = plan_mission(mission, engine="auto", time_limit_s=10.0, mission_id="m-dune-routes").plan
    assert plan.status == "solved" and plan.check is not None and plan.check.valid, plan.message
    mans = {v.id: mv.vehicle_maneuvers(plan, mission, v.id) for v in mission.vehicles}
    # what the mission is for: bent transits, lawnmower rows, loiters, a PopUp, a move out of a loiter
    flat = [m for ms in mans.values() for m in ms]
    assert any(isinstance(m, mv.FollowPath) and m.action == "move" and len(m.points) > 2 for m in flat)
    assert any(isinstance(m, mv.FollowPath) and m.action == "survey" and len(m.points) >= 6 for m in flat)
    assert any(isinstance(m, mv.PopUp) for m in flat) and sum(isinstance(m, mv.Loiter) for m in flat) == 2
    assert any(isinstance(a, mv.Loiter) and isinstance(b, mv.FollowPath) for ms in mans.values()
               for a, b in zip(ms, ms[1:], strict=False))

    runs: dict[str, Run] = {}

    def part(vid: str) -> None:
        runs[vid] = _run_part(plan, mission, vid, lean_ini, dunes)

    threads = [threading.Thread(target=part, args=(vid,)) for vid in INSTANCES]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    table = []
    for vid, run in runs.items():
        assert run.result == "completed", (vid, run.result, run.errors, run.info[-3:])
        got = run.durations()
        steps = mv.vehicle_steps(plan, vid)
        assert all(m.man_id in got for m in mans[vid]), (vid, sorted(got))
        for i, s in steps:
            actual = sum(got[m.man_id] for m in mans[vid] if m.step == i)
            table.append((vid, i, s.action, round(s.duration_s, 1), round(actual, 1)))
        planned_end = max(s.start_s + s.duration_s for _, s in steps)
        actual_end = max(end for _start, end in run.maneuvers.values())
        table.append((vid, "part", round(planned_end, 1), round(actual_end, 1),
                      f"{100 * (actual_end - planned_end) / planned_end:+.2f} %"))
    print("planned vs DUNE:", table)
    for row in table:
        if row[1] == "part":
            _vid, _, planned, actual, _pct = row
            assert abs(actual - planned) <= PART_TOL * planned, row
        else:
            _vid, _i, _action, planned, actual = row
            assert abs(actual - planned) <= STEP_TOL_S, row
