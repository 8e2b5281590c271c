"""IMC export: what is written decodes with imcpy to the plan's maneuvers."""

from __future__ import annotations

import json
import math

import imcpy
import pytest
from requirements import require

from pierside.core.geo import LocalFrame, distance_m
from pierside.execution import imc_export
from pierside.execution import maneuvers as mv
from pierside.models.plan import PlanDocument

IMC_TYPE = {"Goto": "Goto", "ScheduledGoto": "ScheduledGoto", "FollowPath": "FollowPath", "Loiter": "Loiter",
            "StationKeeping": "StationKeeping", "PopUp": "PopUp"}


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
            if s.action == "communicate":
                assert g["duration"] == round(s.duration_s)
            if s.action == "sample":  # on the circle; the run out to it is planned on top
                assert g["duration"] == round(s.duration_s - s.loiter_join_s)
            if "timeout" in g:  # every maneuver that has one: the plan's time for it, with a margin
                assert g["timeout"] == imc_export.timeout_s(m.expected_s)
                assert g["timeout"] >= 2 * m.expected_s + 120 - 1e-6
            if g["type"] == "Goto":
                assert g["yaw"] == -1.0  # DUNE's "don't care"
            if g["type"] == "PopUp":
                flags = imcpy.PopUp.FlagsBits
                assert g["flags"] == int(flags.CURR_POS) | int(flags.WAIT_AT_SURFACE) | int(flags.STATION_KEEP)
                assert g["duration"] == mv.POPUP_SURFACE_S
            if s.action == "move" and m.role == "step":
                assert g["z_units"] == "DEPTH" and g["z"] == 3.0
                if g["type"] == "Goto":  # a FollowPath's points are checked below
                    assert math.degrees(g["lat"]) == pytest.approx(s.path[-1][1], abs=1e-9)
            if g["type"] == "FollowPath":
                # offsets in metres (x north, y east) from the reference point rebuild the path
                frame = LocalFrame(math.degrees(g["lon"]), math.degrees(g["lat"]))
                pts = [frame.to_lonlat((p["y"], p["x"])) for p in g["points"]]
                assert len(pts) == len(s.path)
                assert max(distance_m(a, b) for a, b in zip(pts, s.path, strict=True)) < 0.01
                assert g["z_units"] == ("ALTITUDE" if s.action == "survey" else "DEPTH")
            if m.payload:
                ent = mv.payload_entity(m.payload, mission.vehicle(vid))
                assert g["start_actions"] == [{"type": "SetEntityParameters", "entity": ent,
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
        # durations: the holds carry exactly the plan's durations (a sample's less its run-out)
        for i, s in mv.vehicle_steps(plan, vid):
            if s.action in ("sample", "communicate"):
                assert sum(g["duration"] for g in got if g["step"] == i) == round(s.duration_s - (s.loiter_join_s or 0))
    assert sorted(seen) == list(range(len(plan.steps)))


def test_timed_export_holds_until_absolute_departures(solved):
    plan, mission = solved
    pad, at = 60.0, 1_800_000_000.0
    sched = mv.padded_schedule(plan, pad)
    for vid in _busy_vehicles(plan):
        v = mission.vehicle(vid)
        got = imc_export.decode_plan_specification(
            imc_export.export_vehicle_plan(plan, mission, vid, timed=True, padding_s=pad, dispatch_at=at))
        sg = [g for g in got if g["type"] == "ScheduledGoto"]
        assert sg and all(g["role"] == "wait" for g in sg)
        for g in sg:
            assert g["arrival_time"] == pytest.approx(at + sched[g["step"]], abs=1e-6)
            assert g["delayed"] == "RESUME"
        # every move at the planned pace: a Goto (or FollowPath) with the vehicle's speed
        moves = [g for g in got if g["action"] == "move" and g["role"] == "step"]
        assert [g["step"] for g in moves] == [i for i, s in mv.vehicle_steps(plan, vid) if s.action == "move"]
        assert all(g["type"] in ("Goto", "FollowPath") and g["speed"] == pytest.approx(v.speed_mps) for g in moves)


def test_no_altimeter_vehicle_gets_no_altitude(solved):
    plan, mission = solved
    vid = next(v for v in _busy_vehicles(plan)
               if any(g["z_units"] == "ALTITUDE" for g in imc_export.decode_plan_specification(
                   imc_export.export_vehicle_plan(plan, mission, v))))
    blind = mission.model_copy(update={"vehicles": [v.model_copy(update={"altimeter": v.id != vid})
                                                    for v in mission.vehicles]})
    got = imc_export.decode_plan_specification(imc_export.export_vehicle_plan(plan, blind, vid))
    assert {g["z_units"] for g in got} == {"DEPTH"}
    assert {g["z"] for g in got if g["action"] in ("survey", "sample")} == {3.0}


def test_planned_moves_include_popups_and_pass_both_checkers(solved, oracle):
    require("checker")
    plan, mission = solved
    assert any(s.popup_s for s in plan.steps) and any(s.loiter_join_s for s in plan.steps)
    assert plan.check is not None and plan.check.valid
    errs = oracle(mission.model_dump(mode="json", exclude_none=True), plan.model_dump(mode="json", by_alias=True))
    assert errs == []
    # the contract's outside checker also runs as a program on the files
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from requirements import CONTRACT

    with tempfile.TemporaryDirectory() as d:
        mf, pf = Path(d) / "m.json", Path(d) / "p.json"
        mf.write_text(json.dumps(mission.model_dump(mode="json", exclude_none=True)))
        pf.write_text(plan.model_dump_json(by_alias=True))
        out = subprocess.run([sys.executable, str(CONTRACT / "check_plan.py"), str(mf), str(pf)],
                             capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    for s in plan.steps:
        if s.popup_s:
            moves = [g for g in imc_export.decode_plan_specification(
                imc_export.export_vehicle_plan(plan, mission, s.vehicle)) if g["step"] == plan.steps.index(s)]
            assert [g["type"] for g in moves][-1] == "PopUp"


def test_parse_instant():
    assert imc_export.parse_instant("1781600000.5") == 1781600000.5
    assert imc_export.parse_instant("2026-12-16T05:00:00Z") == 1797397200.0
    assert imc_export.parse_instant("2026-12-16T05:00:00") == 1797397200.0  # no zone: UTC
    assert imc_export.parse_instant("2026-12-16T06:00:00+01:00") == 1797397200.0
    for bad in ("soon", "-5", "nan"):
        with pytest.raises(ValueError, match="dispatch-at"):
            imc_export.parse_instant(bad)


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
    assert imc_export.main([str(pf), str(mf), vid, "-o", str(out), "--timed", "--dispatch-at", "whenever"]) == 2
    assert imc_export.main([str(pf), str(mf), "nobody", "-o", str(out)]) == 2
    assert imc_export.main([str(tmp_path / "missing.json"), str(mf), vid, "-o", str(out)]) == 2


def test_pierside_imc_stamps_the_dispatch_time(solved, tmp_path):
    from pierside import cli

    plan, mission = solved
    pf, mf, out = tmp_path / "plan.json", tmp_path / "mission.json", tmp_path / "out.imc"
    pf.write_text(plan.model_dump_json(by_alias=True))
    mf.write_text(json.dumps(mission.model_dump(mode="json", exclude_none=True)))
    vid = _busy_vehicles(plan)[0]
    sched = mv.padded_schedule(plan, 30.0)
    for stamp, at in (("2026-12-16T05:00:00Z", 1797397200.0), ("1797397200", 1797397200.0)):
        assert cli.main(["imc", str(pf), str(mf), vid, "-o", str(out), "--timed", "--padding", "30",
                         "--dispatch-at", stamp]) == 0
        waits = [g for g in imc_export.decode_plan_specification(out.read_bytes()) if g["type"] == "ScheduledGoto"]
        assert waits and all(g["arrival_time"] == pytest.approx(at + sched[g["step"]]) for g in waits)
    with pytest.raises(SystemExit, match="dispatch-at"):
        cli.main(["imc", str(pf), str(mf), vid, "-o", str(out), "--timed", "--dispatch-at", "later"])
    with pytest.raises(SystemExit, match="no vehicle"):
        cli.main(["imc", str(pf), str(mf), "nobody", "-o", str(out)])
