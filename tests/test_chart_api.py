"""The chart routes through FastAPI's TestClient: the depth layer and its bands, warnings before
planning, the depth under the pointer, and reading depth (DUNE bathymetry, XYZ, grids) and
keep-out areas (GeoJSON) from files. Bad input is a 422 naming the field, never a 500."""

from __future__ import annotations

import copy
import importlib.util
import json
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from shapely.geometry import MultiPolygon, Polygon, shape
from shapely.ops import unary_union
from shapely.validation import make_valid

from conftest import load_example
from pierside.api.app import create_app
from pierside.api.routes import chart as chart_routes
from pierside.config import load_settings
from pierside.core.geo import LocalFrame

TOKEN = "op-" + "t" * 29

def _plain(m: dict) -> dict:
    """The example without its chart (the examples may carry one): the tests make their own."""
    m = copy.deepcopy(m)
    m.pop("keep_out", None)
    m.pop("depth", None)
    for v in m["vehicles"]:
        v.pop("min_depth_m", None)
    return m


PHASE1 = _plain(load_example("leixoes-phase1.json"))
LON0, LON1, LAT0, LAT1 = -8.7100, -8.6960, 41.1780, 41.1880


def depth_of(lon: float, lat: float) -> float:
    """The synthetic sea floor: 0.5 m in the west to 15.5 m in the east, whatever the latitude."""
    return 0.5 + (lon - LON0) / (LON1 - LON0) * 15.0


def soundings(nx: int = 15, ny: int = 11) -> list[list[float]]:
    pts = []
    for i in range(nx):
        for j in range(ny):
            lon = LON0 + (LON1 - LON0) * i / (nx - 1)
            lat = LAT0 + (LAT1 - LAT0) * j / (ny - 1)
            pts.append([round(lon, 7), round(lat, 7), round(depth_of(lon, lat), 3)])
    return pts


def rect(lon_a: float, lat_a: float, lon_b: float, lat_b: float) -> dict:
    ring = [[lon_a, lat_a], [lon_b, lat_a], [lon_b, lat_b], [lon_a, lat_b], [lon_a, lat_a]]
    return {"type": "Polygon", "coordinates": [ring]}


def charted(**extra) -> dict:
    m = copy.deepcopy(PHASE1)
    m["depth"] = {"soundings": soundings(), "source": "synthetic, for the tests"}
    m.update(extra)
    return m


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    chart_routes.clear_caches()
    settings = load_settings({"PIERSIDE_DATA_DIR": str(tmp_path / "data"), "PIERSIDE_OPERATOR_TOKEN": TOKEN})
    with TestClient(create_app(settings)) as c:
        yield c


def post_chart(c: TestClient, mission: dict, **body) -> dict:
    r = c.post("/api/tools/chart", json={"mission": mission, **body})
    assert r.status_code == 200, r.text
    return r.json()


# -- the depth layer ------------------------------------------------------------------------------
def test_a_mission_without_a_chart_has_no_layer_and_no_warnings(client):
    out = post_chart(client, PHASE1)
    assert out == {"known": False, "hull": None, "bands": [], "min_m": None, "max_m": None, "source": None,
                   "soundings": 0, "warnings": []}


def test_bands_between_the_default_levels_clipped_to_the_data(client):
    out = post_chart(client, charted())
    assert out["known"] is True
    assert out["min_m"] == pytest.approx(0.5) and out["max_m"] == pytest.approx(15.5)
    assert out["source"] == "synthetic, for the tests" and out["soundings"] == 15 * 11
    edges = [(b["from_m"], b["to_m"]) for b in out["bands"]]
    # 0.5 .. 15.5 m: from the level under the least sounding to the level over the greatest
    assert edges == [(0, 2), (2, 4), (4, 6), (6, 8), (8, 10), (10, 15), (15, 20)]
    hull = shape(out["hull"])
    assert hull.bounds == pytest.approx((LON0, LAT0, LON1, LAT1), abs=1e-6)
    bands = [shape(b["area"]) for b in out["bands"]]
    assert all(isinstance(g, MultiPolygon) and g.is_valid for g in bands)
    # the bands tile the hull (simplified to ~2 m: a little slack), and do not overlap
    assert unary_union(bands).area == pytest.approx(hull.area, rel=0.01)
    assert sum(g.area for g in bands) == pytest.approx(hull.area, rel=0.01)
    # each band lies where the sea floor is that deep: a band's points are within its depths
    for b, g in zip(out["bands"], bands, strict=True):
        p = g.representative_point()
        assert b["from_m"] - 0.2 <= depth_of(p.x, p.y) <= b["to_m"] + 0.2, (b["from_m"], b["to_m"])
    # the 4-6 m band is the strip of longitudes where depth_of is in [4, 6)
    four_six = bands[2].bounds
    lon4 = LON0 + (4 - 0.5) / 15 * (LON1 - LON0)
    lon6 = LON0 + (6 - 0.5) / 15 * (LON1 - LON0)
    assert four_six[0] == pytest.approx(lon4, abs=5e-5) and four_six[2] == pytest.approx(lon6, abs=5e-5)


def test_levels_given_by_the_caller(client):
    out = post_chart(client, charted(), levels=[10, 5, 5])
    assert [(b["from_m"], b["to_m"]) for b in out["bands"]] == [(0.5, 5), (5, 10), (10, 15.5)]
    r = client.post("/api/tools/chart", content=json.dumps({"mission": charted(), "levels": [float("nan")]}),
                    headers={"Content-Type": "application/json"})
    assert r.status_code == 422


def test_the_answer_is_cached_per_mission_content(client, monkeypatch):
    m = charted()
    first = post_chart(client, m)
    calls = []
    real = chart_routes._layer
    monkeypatch.setattr(chart_routes, "_layer", lambda *a: calls.append(1) or real(*a))
    assert post_chart(client, m) == first
    assert calls == []
    # a task changed: the warnings are worked out again, the depth layer is the one already made
    m2 = copy.deepcopy(m)
    m2["tasks"][0]["id"] = "area-renamed"
    assert post_chart(client, m2)["bands"] == first["bands"]
    assert calls == []
    # other soundings: another layer
    m3 = copy.deepcopy(m)
    m3["depth"]["soundings"][0][2] = 3.0
    post_chart(client, m3)
    assert calls == [1]


def test_an_invalid_mission_is_a_422_naming_the_field(client):
    bad = charted()
    bad["depth"]["soundings"][3] = [-8.70, 41.18]
    r = client.post("/api/tools/chart", json={"mission": bad})
    assert r.status_code == 422
    assert "soundings" in json.dumps(r.json()["detail"])
    bad = charted(keep_out=[{"id": "x", "area": {"type": "Polygon", "coordinates": [[[0, 0], [1, 1], [0, 0]]]}}])
    r = client.post("/api/tools/chart", json={"mission": bad})
    assert r.status_code == 422
    assert "keep_out" in json.dumps(r.json()["detail"])


# -- warnings before planning ---------------------------------------------------------------------
def test_warnings_name_the_vehicle_task_and_area(client):
    m = charted()
    depot1 = m["vehicles"][0]["depot"]
    m["keep_out"] = [
        {"id": "pier", "reason": "the fuel pier", "area": rect(depot1[0] - 0.0002, depot1[1] - 0.0002,
                                                               depot1[0] + 0.0002, depot1[1] + 0.0002)},
        # covers all of area-2 (and more)
        {"id": "lane", "reason": "shipping lane", "area": rect(-8.7025, 41.1836, -8.6998, 41.1850)},
    ]
    m["vehicles"][1]["min_depth_m"] = 9.0  # its depot is in ~7.5 m of water
    m["vehicles"][2]["position"] = [-8.7095, 41.1830]  # ~1 m of water
    m["vehicles"][2]["min_depth_m"] = 2.0
    m["tasks"].append({"id": "contact-west", "type": "sample", "payload": "camera", "point": [-8.7090, 41.1830]})
    m["tasks"].append({"id": "contact-lane", "type": "sample", "payload": "camera", "point": [-8.7010, 41.1843]})
    # noptilus-1 and -3 carry the camera; -3 needs 2 m, -1 needs nothing: the western contact is fine
    out = post_chart(client, m)
    w = {(x.get("vehicle") or x.get("task"), x["kind"]): x for x in out["warnings"]}
    assert w[("noptilus-1", "keep_out")]["area"] == "pier"
    assert "the fuel pier" in w[("noptilus-1", "keep_out")]["message"]
    assert w[("noptilus-1", "keep_out")]["at"] == pytest.approx(depot1)
    assert "9 m" in w[("noptilus-2", "shallow")]["message"]
    assert "noptilus-3" in w[("noptilus-3", "shallow")]["message"] and "2 m" in w[("noptilus-3", "shallow")]["message"]
    assert w[("contact-lane", "keep_out")]["area"] == "lane"
    assert w[("area-2", "survey")]["area"] == "lane"
    assert "nothing of it is left" in w[("area-2", "survey")]["message"]
    assert ("contact-west", "shallow") not in w
    # now every camera vehicle needs 2 m: the western contact (~1 m) is too shallow for all of them
    m["vehicles"][0]["min_depth_m"] = 2.5
    out = post_chart(client, m)
    w = {(x.get("vehicle") or x.get("task"), x["kind"]): x for x in out["warnings"]}
    assert "every vehicle carrying camera needs at least 2 m" in w[("contact-west", "shallow")]["message"]
    # an unavailable vehicle is not planned: nothing said about it
    m["vehicles"][0]["available"] = False
    out = post_chart(client, m)
    assert not any(x.get("vehicle") == "noptilus-1" for x in out["warnings"])


def test_a_survey_mostly_out_of_reach_is_warned_about(client):
    m = charted()
    a1 = shape(m["tasks"][0]["area"])  # area-1, sidescan: noptilus-1 and -3
    minx, miny, maxx, maxy = a1.bounds
    # a keep-out area over 70 % of its width
    m["keep_out"] = [{"id": "divers", "reason": "", "area": rect(minx - 0.0001, miny - 0.0001,
                                                                   minx + 0.7 * (maxx - minx), maxy + 0.0001)}]
    out = post_chart(client, m)
    (w,) = [x for x in out["warnings"] if x.get("task") == "area-1"]
    assert w["kind"] == "survey" and w["area"] == "divers"
    assert "70 %" in w["message"] and "only the rest is surveyed" in w["message"]
    # under half: no warning
    m["keep_out"][0]["area"] = rect(minx - 0.0001, miny - 0.0001, minx + 0.3 * (maxx - minx), maxy + 0.0001)
    assert not [x for x in post_chart(client, m)["warnings"] if x.get("task") == "area-1"]
    # too shallow for every sidescan vehicle: area-1 lies in ~6.5 to 9 m of water
    m["keep_out"] = None
    for v in m["vehicles"]:
        v["min_depth_m"] = 12.0
    (w,) = [x for x in post_chart(client, m)["warnings"] if x.get("task") == "area-1"]
    assert w["kind"] == "survey" and w["area"] is None and "shallower than 12 m" in w["message"]


# -- the depth under the pointer ------------------------------------------------------------------
def test_depth_at_points(client):
    m = charted()
    pts = [[-8.7040, 41.1830], [-8.6970, 41.1870], [-8.6800, 41.1830]]
    r = client.post("/api/tools/depth", json={"mission": m, "points": pts})
    assert r.status_code == 200, r.text
    d = r.json()["depths"]
    assert d[0] == pytest.approx(depth_of(*pts[0]), abs=0.02)
    assert d[1] == pytest.approx(depth_of(*pts[1]), abs=0.02)
    assert d[2] is None  # outside the soundings
    r = client.post("/api/tools/depth", json={"mission": PHASE1, "points": pts})
    assert r.json() == {"depths": [None, None, None]}
    r = client.post("/api/tools/depth", json={"mission": m, "points": [[-8.7, 41.18]] * 1001})
    assert r.status_code == 422
    r = client.post("/api/tools/depth", json={"mission": m, "points": [[-8.7, 95.0]]})
    assert r.status_code == 422 and "points" in json.dumps(r.json()["detail"])


def test_depth_agrees_with_the_planner_frame(client):
    """The depth read out is the chart the planner uses (the same frame, the same triangulation)."""
    from pierside.core.chart import Chart
    from pierside.models.mission import Mission

    m = charted()
    m["depth"]["soundings"] = [[lon, lat, d + (7 * i % 5)] for i, (lon, lat, d) in enumerate(m["depth"]["soundings"])]
    mission = Mission.model_validate(m)
    frame = LocalFrame.around(v.depot for v in mission.vehicles)
    pts = [[-8.7031, 41.1813], [-8.6991, 41.1861]]
    want = Chart.of(mission, frame).depth_at(frame.to_xy_array(pts))
    got = client.post("/api/tools/depth", json={"mission": m, "points": pts}).json()["depths"]
    assert got == pytest.approx(list(want), abs=0.01)


# -- depth from files -----------------------------------------------------------------------------
DUNE_INI = """# a DUNE bathymetry, as etc/simulation/bathymetry-*.ini has it
[General]
Vehicle = lauv-noptilus-1

[Bathymetry]
Latitude (degrees)  = 41.1800
Longitude (degrees) = -8.7000
Data = 0 0 5.0,
       100 0 6.0,
       0 100 7.5,
       100 100 8.25
"""


def test_import_a_dune_bathymetry(client):
    r = client.post("/api/tools/import-depth", params={"format": "dune", "filename": "bathymetry-apdl.ini"},
                    content=DUNE_INI.encode(), headers={"Content-Type": "text/plain"})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["count"] == 4 and out["source"] == "DUNE bathymetry bathymetry-apdl.ini"
    assert (out["min_m"], out["max_m"]) == (5.0, 8.25)
    first, north = out["soundings"][0], out["soundings"][1]
    assert first == pytest.approx([-8.7, 41.18, 5.0])
    assert north[1] == pytest.approx(41.18 + 100 / 111_100, abs=2e-5) and north[0] == pytest.approx(-8.7, abs=1e-7)
    # what comes back is a mission's depth as it is
    m = charted(depth={"soundings": out["soundings"], "source": out["source"]})
    assert client.post("/api/tools/chart", json={"mission": m}).status_code == 200


def test_import_xyz_soundings(client):
    text = "lon,lat,depth\n-8.7010,41.1830,4.5\n-8.7000,41.1830,5.5\n-8.7005,41.1840,-6\n"
    r = client.post("/api/tools/import-depth?format=xyz&negative_down=false", content=text)
    assert r.status_code == 200, r.text
    assert r.json()["count"] == 3 and r.json()["min_m"] == -6
    r = client.post("/api/tools/import-depth?format=xyz&negative_down=true", content=text)
    assert [s[2] for s in r.json()["soundings"]] == [-4.5, -5.5, 6]


@pytest.mark.parametrize(("query", "body", "words"), [
    ("format=dune", b"[General]\nx = 1\n", "no [Bathymetry] section"),
    ("format=xyz", b"-8.70 41.18 3\n-8.70 nope 3\n", "line 2"),
    ("format=xyz", b"-8.70 95.0 3\n", "not [lon, lat]"),
    ("format=xyz", b"-8.70 41.18 20000\n", "soundings"),
    ("format=xyz", b"   \n", "empty"),
    ("format=xyz", b"\xff\xfe\x00garbage", "no soundings"),
])
def test_import_depth_refuses_what_is_not_depth_with_a_422(client, query, body, words):
    r = client.post(f"/api/tools/import-depth?{query}", content=body)
    assert r.status_code == 422, r.text
    assert words in json.dumps(r.json()["detail"])
    assert r.json()["detail"][0]["loc"][0] == "body"


def test_import_depth_needs_a_known_format(client):
    assert client.post("/api/tools/import-depth", content=b"1 2 3").status_code == 422
    r = client.post("/api/tools/import-depth?format=tiff", content=b"1 2 3")
    assert r.status_code == 422 and "format" in json.dumps(r.json()["detail"])


@pytest.mark.skipif(importlib.util.find_spec("rasterio") is not None, reason="rasterio is installed here")
def test_a_grid_without_rasterio_is_a_clear_422(client):
    r = client.post("/api/tools/import-depth?format=grid&filename=gebco.tif", content=b"II*\x00 not really")
    assert r.status_code == 422
    assert "rasterio is not installed" in r.json()["detail"][0]["msg"]


# -- keep-out areas from GeoJSON (core/keepout_import.py reads them) -----------------------------
def test_import_keep_out_from_a_feature_collection(client):
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "North breakwater", "reason": "land"},
         "geometry": rect(-8.7080, 41.1830, -8.7060, 41.1870)},
        {"type": "Feature", "id": "piers", "properties": {"kind": "pier"},
         "geometry": {"type": "MultiPolygon", "coordinates": [rect(-8.70, 41.18, -8.699, 41.181)["coordinates"],
                                                               rect(-8.698, 41.18, -8.697, 41.181)["coordinates"]]}},
        {"type": "Feature", "properties": {"name": "buoy"}, "geometry": {"type": "Point", "coordinates": [-8.7, 41.18]}},
        {"type": "Feature", "properties": {"reason": "divers"},  # with altitudes, as exports often have them
         "geometry": {"type": "Polygon", "coordinates": [[[-8.69, 41.17, 0], [-8.689, 41.17, 0], [-8.689, 41.171, 0],
                                                          [-8.69, 41.17, 0]]]}},
    ]}
    r = client.post("/api/tools/import-keep-out?filename=harbour.geojson", content=json.dumps(fc),
                    headers={"Content-Type": "application/geo+json"})
    assert r.status_code == 200, r.text
    out = r.json()
    assert len(out["keep_out"]) == 3
    ids = [z["id"] for z in out["keep_out"]]
    assert len({i.lower() for i in ids}) == 3 and "piers" in ids
    assert out["keep_out"][0]["reason"] == "land" and out["keep_out"][2]["reason"] == "divers"
    assert out["keep_out"][1]["area"]["type"] == "MultiPolygon"
    assert all(len(p) == 2 for p in out["keep_out"][2]["area"]["coordinates"][0])
    assert any("Point" in s for s in out["skipped"])
    # they go into a mission as they are
    m = charted(keep_out=out["keep_out"])
    assert client.post("/api/missions", json=m, headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 201
    assert post_chart(client, m)["known"] is True


def test_import_keep_out_takes_a_bare_geometry_and_repairs_a_bow_tie(client):
    bow = {"type": "Polygon", "coordinates": [[[-8.70, 41.18], [-8.69, 41.19], [-8.69, 41.18], [-8.70, 41.19],
                                               [-8.70, 41.18]]]}
    r = client.post("/api/tools/import-keep-out", content=json.dumps(bow))
    assert r.status_code == 200, r.text
    area = unary_union([shape(z["area"]) for z in r.json()["keep_out"]])
    assert area.is_valid
    assert area.area == pytest.approx(make_valid(Polygon(bow["coordinates"][0])).area, rel=1e-3)


def test_import_keep_out_simplifies_a_long_coastline(client):
    import math

    ring = [[-8.70 + 0.005 * math.cos(2 * math.pi * k / 5000), 41.18 + 0.004 * math.sin(2 * math.pi * k / 5000)]
            for k in range(5000)]
    ring.append(ring[0])
    r = client.post("/api/tools/import-keep-out", content=json.dumps({"type": "Polygon", "coordinates": [ring]}))
    assert r.status_code == 200, r.text
    (z,) = r.json()["keep_out"]
    assert len(z["area"]["coordinates"][0]) <= 2000


@pytest.mark.parametrize(("body", "loc", "words"), [
    (b"{not json", ["body"], "not JSON"),
    (b"   ", ["body"], "empty"),
    (b"[1, 2]", ["body"], "GeoJSON"),
    (json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "LineString", "coordinates": [[0, 0], [1, 1]]}}]}).encode(),
     ["body"], "no Polygon"),
    (json.dumps({"type": "Feature", "properties": {},
                 "geometry": rect(-8.70, 41.18, -8.0, 41.19)}).encode(), ["body"], "0.5"),
    (json.dumps({"type": "Feature", "properties": {},
                 "geometry": rect(-8.70, 89.0, -8.69, 89.1)}).encode(), ["body"], "latitude"),
    (json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": rect(-8.70, 41.18, -8.69, 41.19)},
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": "nope"}}]}).encode(),
     ["body", "features", 1], "features[1]"),
])
def test_import_keep_out_refuses_with_a_422_naming_the_feature(client, body, loc, words):
    r = client.post("/api/tools/import-keep-out", content=body)
    assert r.status_code == 422, r.text
    d = r.json()["detail"][0]
    assert d["loc"] == loc
    assert words in d["msg"]


def test_import_keep_out_of_a_file_gdal_cannot_read_is_a_422(client):
    # pyogrio is a dependency: a GeoPackage that is not one is GDAL's refusal, in words, not a 500
    r = client.post("/api/tools/import-keep-out?filename=chart.gpkg", content=b"SQLite format 3\x00...")
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["msg"]


# -- the OpenAPI document -------------------------------------------------------------------------
def test_the_routes_and_their_models_are_in_the_openapi_document(client):
    doc = client.get("/openapi.json").json()
    for path in ("/api/tools/chart", "/api/tools/depth", "/api/tools/import-depth", "/api/tools/import-keep-out"):
        assert "post" in doc["paths"][path], path
    schemas = doc["components"]["schemas"]
    for name in ("ChartIn", "ChartOut", "DepthBand", "ChartWarning", "DepthIn", "DepthOut", "DepthImportOut",
                 "KeepOutImportOut", "GeoMultiPolygon", "GeoPolygon"):
        assert name in schemas, name
    assert set(schemas["ChartOut"]["required"]) >= {"known", "hull", "bands", "min_m", "max_m", "warnings"}
    body = doc["paths"]["/api/tools/import-depth"]["post"]["requestBody"]["content"]
    assert "text/plain" in body
    fmt = [p for p in doc["paths"]["/api/tools/import-depth"]["post"]["parameters"] if p["name"] == "format"][0]
    assert fmt["required"] is True


def test_a_plan_that_crosses_a_keep_out_area_drawn_since_is_not_dispatched(client):
    """Issue 19, before dispatch: the mission's chart changed after planning (a keep-out area across
    the planned route); the dispatch is refused naming the area, and a replan is dispatched."""
    auth = {"Authorization": f"Bearer {TOKEN}"}
    doc = {"name": "dispatch-chart", "vehicles": [{"id": "auv-1", "depot": [-8.7040, 41.1860], "speed_mps": 1.0,
                                                    "battery_wh": 700, "payloads": ["camera"]}],
           "tasks": [{"id": "cast-1", "type": "sample", "payload": "camera", "point": [-8.7040, 41.1806]}]}
    mid = client.post("/api/missions", json=doc, headers=auth).json()["id"]
    plan = client.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 3}, headers=auth).json()
    assert plan["status"] == "solved"
    wall = [[-8.7065, 41.1835], [-8.7015, 41.1835], [-8.7015, 41.1831], [-8.7065, 41.1831], [-8.7065, 41.1835]]
    doc["keep_out"] = [{"id": "new-wall", "reason": "works", "area": {"type": "Polygon", "coordinates": [wall]}}]
    assert client.put(f"/api/missions/{mid}", json=doc, headers=auth).status_code == 200
    r = client.post(f"/api/plans/{plan['id']}/executions", json={"time_scale": 60, "seed": 1}, headers=auth)
    assert r.status_code == 409, r.text
    assert "new-wall" in r.json()["detail"] and "chart" in r.json()["detail"]
    again = client.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 3}, headers=auth).json()
    assert again["status"] == "solved"
    r = client.post(f"/api/plans/{again['id']}/executions", json={"time_scale": 60, "seed": 1}, headers=auth)
    assert r.status_code == 201, r.text
    client.post(f"/api/executions/{r.json()['id']}/abort", headers=auth)
