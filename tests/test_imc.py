"""IMC export: what is written decodes with imcpy to the plan's maneuvers."""

from __future__ import annotations

import copy
import json
import math

import imcpy
import pytest

from conftest import load_example
from pierside.core.geo import LocalFrame, distance_m
from pierside.core.planner import plan_mission
from pierside.execution import imc_export
from pierside.execution import maneuvers as mv
from pierside.models.mission import Mission
from pierside.models.plan import PlanDocument

IMC_TYPE = {"Goto": "Goto", "ScheduledGoto": "ScheduledGoto", "FollowPath": "FollowPath", "Loiter": "Loiter",
            "StationKeeping": "StationKeeping", "PopUp": "PopUp"}


@pytest.fixture(scope="module")
def solved() -> tuple[PlanDocument, Mission]:
    p1, p2 = load_example("leixoes-phase1.json"), load_example("leixoes-phase2.json")
    m = copy.deepcopy(p1)
    m["name"] = "leixoes-mixed"
    m["tasks"] = p1["tasks"][:3] + p2["tasks"][:5]
    mission = Mission.model_validate(m)
    plan = plan_mission(mission, engine="fleet", time_limit_s=1.0, mission_id="m-imc").plan
    assert plan.status == "solved", plan.message
    return plan, mission


def _busy_vehicles(plan: PlanDocument) -> list[str]:
    return sorted({s.vehicle for s in plan.steps})


def test_round_trip_matches_the_plan(solved):
    plan, mission = solved
    for vid in _busy_vehicles(plan):
        data = imc_export.export_vehicle_plan(plan, mission, vid)
        assert isinstance(data, bytes) and len(data) > 50
        spec = imc_export.decode_plan(data)
        assert spec["plan_id"] == f"{plan.id}-{vid}"
        mans = mv.vehicle_maneuvers(plan, mission, vid)
        got = spec["maneuvers"]
        assert [g["id"] for g in got] == [m.man_id for m in mans]  # same maneuvers, same order
        assert spec["start_man_id"] == mans[0].man_id
        assert len(spec["transitions"]) == len(mans) - 1
        assert all(t["conditions"] == "ManeuverIsDone" for t in spec["transitions"])
        # decoded steps follow the vehicle's steps in plan order
        order = list(dict.fromkeys(g["step"] for g in got))
        assert order == [i for i, _ in mv.vehicle_steps(plan, vid)]
        for g, m in zip(got, mans, strict=True):
            s = plan.steps[m.step]
            assert g["type"] == IMC_TYPE[m.kind]
            assert g["lat"] == pytest.approx(math.radians(m.lat), abs=1e-12)
            assert g["lon"] == pytest.approx(math.radians(m.lon), abs=1e-12)
            assert g["z"] == pytest.approx(m.z) and g["z_units"] == m.z_units
            assert g["speed"] == pytest.approx(m.speed_mps) and g["speed_units"] == "METERS_PS"
            assert g["action"] == s.action and g["step"] == m.step
            if s.action in ("sample", "communicate"):
                assert g["duration"] == round(s.duration_s)
            if s.action == "move" and m.role == "step":
                assert g["z_units"] == "DEPTH" and g["z"] == 3.0
                assert math.degrees(g["lat"]) == pytest.approx(s.path[-1][1], abs=1e-9)
            if g["type"] == "FollowPath":
                # offsets in metres (x north, y east) from the reference point rebuild the path
                frame = LocalFrame(math.degrees(g["lon"]), math.degrees(g["lat"]))
                pts = [frame.to_lonlat((p["y"], p["x"])) for p in g["points"]]
                assert len(pts) == len(s.path)
                assert max(distance_m(a, b) for a, b in zip(pts, s.path, strict=True)) < 0.01
                assert g["z_units"] == "ALTITUDE"
            if m.payload:
                assert g["start_actions"] == [{"type": "SetEntityParameters", "entity": mv.payload_entity(m.payload),
                                               "params": {"Active": "true"}}]
                assert g["end_actions"][0]["params"] == {"Active": "false"}
            else:
                assert g["start_actions"] == [] and g["end_actions"] == []


def test_every_vehicle_has_its_steps_once(solved):
    plan, mission = solved
    seen: list[int] = []
    for vid in _busy_vehicles(plan):
        got = imc_export.decode_plan_specification(imc_export.export_vehicle_plan(plan, mission, vid))
        seen += list(dict.fromkeys(g["step"] for g in got))
        # durations: the timed holds carry exactly the plan's durations
        for i, s in mv.vehicle_steps(plan, vid):
            if s.action in ("sample", "communicate"):
                assert sum(g["duration"] for g in got if g["step"] == i) == round(s.duration_s)
    assert sorted(seen) == list(range(len(plan.steps)))


def test_timed_export_has_absolute_arrivals(solved):
    plan, mission = solved
    pad, at = 60.0, 1_800_000_000.0
    sched = mv.padded_schedule(plan, pad)
    vid = _busy_vehicles(plan)[0]
    got = imc_export.decode_plan_specification(
        imc_export.export_vehicle_plan(plan, mission, vid, timed=True, padding_s=pad, dispatch_at=at))
    sg = [g for g in got if g["type"] == "ScheduledGoto"]
    moves = [i for i, s in mv.vehicle_steps(plan, vid) if s.action == "move"]
    assert [g["step"] for g in sg if g["role"] == "step"] == moves
    for g in sg:
        i = g["step"]
        want = sched[i] + (plan.steps[i].duration_s if g["role"] == "step" else 0.0)
        assert g["arrival_time"] == pytest.approx(at + want, abs=1e-6)
        assert g["delayed"] == "RESUME"
    assert not any(g["type"] == "Goto" for g in got)


def test_decode_refuses_other_bytes():
    with pytest.raises(ValueError):
        imc_export.decode_plan(b"not an imc message at all")
    goto = imcpy.Goto()
    with pytest.raises(ValueError, match="not a PlanSpecification"):
        imc_export.decode_plan(imcpy.Packet.serialize(goto))


def test_unsolved_plan_and_unknown_vehicle(solved):
    plan, mission = solved
    with pytest.raises(KeyError):
        imc_export.export_vehicle_plan(plan, mission, "nobody")
    bad = plan.model_copy(update={"status": "unsolvable", "steps": []})
    with pytest.raises(ValueError):
        imc_export.export_vehicle_plan(bad, mission, mission.vehicles[0].id)


def test_cli(solved, tmp_path):
    plan, mission = solved
    pf, mf, out = tmp_path / "plan.json", tmp_path / "mission.json", tmp_path / "out.imc"
    pf.write_text(plan.model_dump_json(by_alias=True))
    mf.write_text(json.dumps(mission.model_dump(mode="json", exclude_none=True)))
    vid = _busy_vehicles(plan)[0]
    assert imc_export.main([str(pf), str(mf), vid, "-o", str(out)]) == 0
    got = imc_export.decode_plan_specification(out.read_bytes())
    assert len(got) == len(mv.vehicle_maneuvers(plan, mission, vid))
    assert imc_export.main([str(pf), str(mf), vid, "-o", str(out), "--timed", "--padding-s", "30",
                            "--dispatch-at", "1000"]) == 0
    assert any(g["type"] == "ScheduledGoto" for g in imc_export.decode_plan_specification(out.read_bytes()))
    assert imc_export.main([str(pf), str(mf), "nobody", "-o", str(out)]) == 2
    assert imc_export.main([str(tmp_path / "missing.json"), str(mf), vid, "-o", str(out)]) == 2
