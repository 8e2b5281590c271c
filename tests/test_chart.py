"""The chart (contract v1.2): plans round keep-out areas and shallow water, cut surveys, diagnoses.

Every solved plan here is also read by the contract's own checker (the `oracle` fixture).
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import shapely
from requirements import DUNE_DIR, require
from shapely.geometry import LineString, Polygon, shape

from pierside.core.chart import Chart
from pierside.core.geo import LocalFrame
from pierside.core.instance import compile_mission
from pierside.core.planner import plan_mission
from pierside.models.mission import Mission

DEPOT = (-8.7040, 41.1860)
# a sample point 600 m south of the depot, and a wall across the straight line between them
POINT = (-8.7040, 41.1806)
WALL = [[-8.7065, 41.1835], [-8.7015, 41.1835], [-8.7015, 41.1831], [-8.7065, 41.1831], [-8.7065, 41.1835]]


def base(**vehicle) -> dict:
    v = {"id": "auv-1", "depot": list(DEPOT), "speed_mps": 1.0, "battery_wh": 700, "move_w": 14,
         "payloads": ["sidescan", "camera"], **vehicle}
    return {"name": "chart", "vehicles": [v],
            "tasks": [{"id": "cast-1", "type": "sample", "payload": "camera", "point": list(POINT)}]}


def plan(doc: dict, engine: str = "fleet", limit: float = 4.0):
    return plan_mission(Mission.model_validate(doc), engine=engine, time_limit_s=limit, mission_id="m-chart").plan


def dump(p) -> dict:
    return p.model_dump(mode="json", by_alias=True)


def local(doc: dict):
    frame = LocalFrame.around(v["depot"] for v in doc["vehicles"])
    return frame, lambda pts: LineString([frame.to_xy(p) for p in pts])


def moves(p):
    return [s for s in p.steps if s.action == "move"]


@pytest.mark.parametrize("engine", ["fleet", "ortools", "pyvrp", "lpg"])
def test_every_engine_goes_round_a_wall(engine, oracle):
    doc = base()
    doc["keep_out"] = [{"id": "wall", "reason": "breakwater", "area": {"type": "Polygon", "coordinates": [WALL]}}]
    p = plan(doc, engine, limit=6.0 if engine == "lpg" else 4.0)
    assert p.status == "solved", p.message
    frame, line = local(doc)
    wall = frame.geom_to_xy(Polygon(WALL))
    for s in moves(p):
        assert line(s.path).intersection(wall).length == 0.0, s.path
        assert s.duration_s * 1.0 >= line(s.path).length * 0.999
    out = moves(p)[0]
    assert len(out.path) > 2  # it bends
    assert line(out.path).length > 700.0  # round the wall's end, 210 m off the straight 600 m
    assert oracle(doc, dump(p)) == []


def test_without_the_wall_the_move_is_straight(oracle):
    p = plan(base())
    assert p.status == "solved"
    assert all(len(s.path) == 2 for s in moves(p))
    assert oracle(base(), dump(p)) == []


def test_a_point_in_a_keep_out_area_is_unsolvable_naming_task_and_area():
    doc = base()
    box = [[-8.7045, 41.1810], [-8.7035, 41.1810], [-8.7035, 41.1802], [-8.7045, 41.1802], [-8.7045, 41.1810]]
    doc["keep_out"] = [{"id": "dredger", "reason": "dredging", "area": {"type": "Polygon", "coordinates": [box]}}]
    p = plan(doc)
    assert p.status == "unsolvable"
    issue = p.diagnosis.issues[0]
    assert (issue.kind, issue.task, issue.area) == ("in_keep_out", "cast-1", "dredger")
    assert "cast-1" in p.diagnosis.summary and "dredger" in p.diagnosis.summary
    assert any(r.kind == "drop_task" and r.task == "cast-1" for r in p.diagnosis.relaxations)


def test_a_depot_in_a_keep_out_area_is_unsolvable_naming_the_vehicle():
    doc = base()
    box = [[-8.7045, 41.1865], [-8.7035, 41.1865], [-8.7035, 41.1855], [-8.7045, 41.1855], [-8.7045, 41.1865]]
    doc["keep_out"] = [{"id": "pier", "reason": "pier", "area": {"type": "Polygon", "coordinates": [box]}}]
    p = plan(doc)
    assert p.status == "unsolvable"
    assert any(i.kind == "in_keep_out" and i.vehicle == "auv-1" and i.area == "pier" for i in p.diagnosis.issues)


def test_a_survey_half_in_a_keep_out_area_covers_the_rest_and_says_so(oracle):
    doc = base()
    area = [[-8.7050, 41.1845], [-8.7030, 41.1845], [-8.7030, 41.1838], [-8.7050, 41.1838], [-8.7050, 41.1845]]
    half = [[-8.7060, 41.1850], [-8.7040, 41.1850], [-8.7040, 41.1830], [-8.7060, 41.1830], [-8.7060, 41.1850]]
    doc["tasks"] = [{"id": "box", "type": "survey", "payload": "sidescan", "area": {"type": "Polygon", "coordinates": [area]}}]
    doc["keep_out"] = [{"id": "quay", "reason": "quay wall", "area": {"type": "Polygon", "coordinates": [half]}}]
    p = plan(doc)
    assert p.status == "solved", p.message
    frame, line = local(doc)
    quay = frame.geom_to_xy(Polygon(half)).buffer(-1.0)
    for s in p.steps:
        if s.path:
            assert line(s.path).intersection(quay).length == 0.0
    note = next(n for n in p.notes if n.startswith("box:"))
    assert "'quay'" in note and "50 %" in note, note
    assert oracle(doc, dump(p)) == []


# -- depth -----------------------------------------------------------------------------------------

def soundings(shoal_centre: tuple[float, float], shoal_r_m: float, shoal_m: float = 1.0, deep_m: float = 12.0):
    """A grid of soundings every ~25 m over the test's waters, `shoal_m` deep within a disc."""
    frame = LocalFrame(*DEPOT)
    cx, cy = frame.to_xy(shoal_centre)
    out = []
    for x in np.arange(-500, 501, 25.0):
        for y in np.arange(-800, 101, 25.0):
            d = shoal_m if math.hypot(x - cx, y - cy) <= shoal_r_m else deep_m
            lon, lat = frame.to_lonlat((x, y))
            out.append([lon, lat, d])
    return out


SHOAL = (-8.7040, 41.1833)  # on the straight line, 300 m south of the depot


def test_a_deep_vehicle_goes_round_a_shoal_a_shallow_one_over_it(oracle):
    doc = base(min_depth_m=3.0)
    doc["vehicles"].append({"id": "auv-2", "depot": [-8.7030, 41.1860], "speed_mps": 1.0, "battery_wh": 700,
                            "move_w": 14, "payloads": ["camera"], "min_depth_m": 0.5})
    doc["tasks"].append({"id": "cast-2", "type": "sample", "payload": "camera", "point": [-8.7030, 41.1806]})
    doc["depth"] = {"soundings": soundings(SHOAL, 120.0)}
    # each vehicle does the cast under its own depot: pin them by payload-free positions
    doc["tasks"][0]["point"] = list(POINT)
    p = plan(doc)
    assert p.status == "solved", p.message
    assert oracle(doc, dump(p)) == []
    inst = compile_mission(Mission.model_validate(doc))
    chart = inst.chart
    frame, line = local(doc)
    for s in moves(p):
        need = 3.0 if s.vehicle == "auv-1" else 0.5
        ln = line(s.path)
        pts = np.array([ln.interpolate(d).coords[0] for d in np.linspace(0, ln.length, int(ln.length / 2) + 2)])
        assert np.nanmin(chart.depth_at(pts)) >= need - 0.1, (s.vehicle, s.path)
    # the deep vehicle's ways are longer than the straight line wherever the shoal is in the way
    assert inst.move_m("auv-1", "auv-1-depot", "cast-1-point") > inst.move_m("auv-2", "auv-1-depot", "cast-1-point") + 20


def test_a_point_too_shallow_for_every_capable_vehicle_is_unsolvable_with_a_lower_depth_offered():
    doc = base(min_depth_m=3.0)
    doc["depth"] = {"soundings": soundings(POINT, 60.0, shoal_m=1.5)}
    p = plan(doc)
    assert p.status == "unsolvable"
    issue = p.diagnosis.issues[0]
    assert issue.kind == "too_shallow" and issue.task == "cast-1"
    assert abs(issue.depth_m - 1.5) < 0.05 and issue.need_m == 3.0
    lower = [r for r in p.diagnosis.relaxations if r.kind == "lower_min_depth"]
    assert lower and lower[0].vehicle == "auv-1" and lower[0].min_depth_m <= 1.5
    relaxed = copy.deepcopy(doc)
    relaxed["vehicles"][0]["min_depth_m"] = lower[0].min_depth_m
    assert plan(relaxed).status == "solved"


def test_a_survey_over_a_shoal_covers_the_deep_part_and_says_how_much(oracle):
    doc = base(min_depth_m=3.0)
    area = [[-8.7052, 41.1840], [-8.7028, 41.1840], [-8.7028, 41.1826], [-8.7052, 41.1826], [-8.7052, 41.1840]]
    doc["tasks"] = [{"id": "basin", "type": "survey", "payload": "sidescan", "area": {"type": "Polygon", "coordinates": [area]}}]
    doc["depth"] = {"soundings": soundings(SHOAL, 50.0)}
    p = plan(doc)
    assert p.status == "solved", p.message
    note = next(n for n in p.notes if n.startswith("basin:"))
    assert "shallower than the 3 m" in note and "surveyed" in note, note
    assert oracle(doc, dump(p)) == []
    # broken on purpose: the same path checked for a vehicle that may go anywhere misses the shoal's water
    doc["vehicles"][0]["min_depth_m"] = 0.0
    assert any("covers" in e for e in oracle(doc, dump(p)))


def test_no_depth_data_is_said():
    p = plan(base(min_depth_m=3.0) | {"keep_out": [{"id": "wall", "reason": "", "area": {"type": "Polygon", "coordinates": [WALL]}}]})
    assert p.status == "solved"
    assert any("no depth data" in n for n in p.notes)


def test_the_bound_reads_the_shortest_ways():
    doc = base()
    doc["keep_out"] = [{"id": "wall", "reason": "breakwater", "area": {"type": "Polygon", "coordinates": [WALL]}}]
    p = plan(doc)
    straight = plan(base())
    assert p.lower_bound_s is not None and p.lower_bound_s <= p.makespan_s + 1e-6
    assert p.lower_bound_s > straight.makespan_s  # the wall lengthens what the bound proves too


def test_depth_is_linear_over_the_triangles():
    frame = LocalFrame(0.0, 0.0)
    pts = [[*frame.to_lonlat(xy), d] for xy, d in (((0, 0), 2.0), ((100, 0), 4.0), ((0, 100), 6.0), ((100, 100), 8.0))]
    doc = {"name": "d", "vehicles": [{"id": "a", "depot": [0.0, 0.0], "speed_mps": 1, "battery_wh": 10}],
           "depth": {"soundings": pts}}
    chart = Chart.of(Mission.model_validate(doc), frame)
    got = chart.depth_at(np.array([[50.0, 0.01], [0.01, 50.0], [25.0, 25.0], [500.0, 0.0]]))
    assert np.allclose(got[:3], [3.0, 4.0, 2.0 + 0.25 * 2 + 0.25 * 4], atol=1e-3)
    assert math.isnan(got[3])
    region = chart.shallow(3.0)  # x < 50 on the bottom edge
    assert region.contains(shapely.Point(10, 1)) and not region.contains(shapely.Point(90, 90))


def test_leixoes_with_the_apdl_soundings_and_a_wall(oracle):
    require("dune")
    from conftest import load_example
    from pierside.core.depth_import import dune_bathymetry

    doc = load_example("leixoes-phase1.json")
    doc["depth"] = {"soundings": dune_bathymetry((DUNE_DIR / "etc/simulation/bathymetry-apdl.ini").read_text())}
    doc.setdefault("keep_out", []).append({"id": "test-wall", "reason": "a wall across the basin", "area": {
        "type": "Polygon", "coordinates": [[[-8.7060, 41.1852], [-8.7025, 41.1852], [-8.7025, 41.1850],
                                            [-8.7060, 41.1850], [-8.7060, 41.1852]]]}})
    for v in doc["vehicles"]:
        v["min_depth_m"] = 3.0
    p = plan(doc, limit=8.0)
    assert p.status == "solved", p.message
    assert oracle(doc, dump(p)) == []
    wall = shape(doc["keep_out"][-1]["area"])
    assert not any(LineString(s.path).intersects(wall) for s in p.steps if s.path)


def test_a_plan_whose_chart_changed_since_planning_is_refused_by_the_chart_check():
    from pierside.core.checker import chart_problems

    doc = base()
    p = plan(doc)
    assert p.status == "solved"
    mission = Mission.model_validate(doc)
    assert chart_problems(mission, p) == []  # no chart, nothing to refuse
    doc["keep_out"] = [{"id": "wall", "reason": "breakwater", "area": {"type": "Polygon", "coordinates": [WALL]}}]
    later = Mission.model_validate(doc)
    problems = chart_problems(later, p)
    assert problems and all("'wall'" in x for x in problems), problems
    assert any("enters keep-out area 'wall'" in x for x in problems)
    replanned = plan(doc)
    assert chart_problems(later, replanned) == []
