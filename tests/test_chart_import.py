"""The chart's imports (contract v1.2): depth from DUNE's bathymetry and XYZ / CSV soundings,
keep-out areas from GeoJSON and the formats GDAL reads, the `pierside chart` commands, and the
Leixões examples' chart (APDL soundings from DUNE, keep-out areas from the console's basemap)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import shapely
from pyproj import Geod, Transformer
from requirements import DUNE_DIR, require
from scipy.interpolate import LinearNDInterpolator
from shapely.geometry import Point, shape

from conftest import EXAMPLES, ROOT, load_example
from pierside import cli
from pierside.core.depth_import import DepthFormatError, dune_bathymetry, xyz_soundings
from pierside.core.geo import LocalFrame
from pierside.core.keepout_import import KeepOutFormatError, file_keep_out, geojson_keep_out
from pierside.models.mission import KeepOutArea, Mission

APDL = DUNE_DIR / "etc" / "simulation" / "bathymetry-apdl.ini"
GEOD = Geod(ellps="WGS84")
LAT0, LON0 = 41.159804, -8.693256  # the APDL file's reference point


def _apdl_text() -> str:
    require("dune")
    assert APDL.is_file(), f"DUNE at {DUNE_DIR} has no {APDL.relative_to(DUNE_DIR)}"
    return APDL.read_text(encoding="utf-8")


# -- DUNE bathymetry ---------------------------------------------------------------------------
def test_dune_reads_the_apdl_soundings_of_leixoes():
    pts = np.array(dune_bathymetry(_apdl_text()))
    assert pts.shape == (13_137, 3)
    lon, lat, d = pts.T
    assert -8.711 < lon.min() <= lon.max() < -8.695, (lon.min(), lon.max())
    assert 41.177 < lat.min() <= lat.max() < 41.187, (lat.min(), lat.max())
    assert 0 < d.min() <= d.max() < 20  # metres of water, positive down
    # the first row of Data: 2000.42 m north, -1294.40 m east of the reference point, 12.2 m
    assert tuple(pts[0, 2:]) == (12.2,)
    assert GEOD.inv(LON0, LAT0, lon[0], lat[0])[2] == pytest.approx(math.hypot(2000.42, 1294.40), abs=0.01)


def _dune_displace(lat0: float, lon0: float, north: float, east: float) -> tuple[float, float]:
    """DUNE's WGS84::displace: the offset on the local tangent plane, through ECEF, back to the ellipsoid."""
    to_ecef = Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    x0, y0, z0 = to_ecef.transform(lon0, lat0, 0.0)
    phi, lam = math.radians(lat0), math.radians(lon0)
    e = np.array([-math.sin(lam), math.cos(lam), 0.0])
    n = np.array([-math.sin(phi) * math.cos(lam), -math.sin(phi) * math.sin(lam), math.cos(phi)])
    x, y, z = np.array([x0, y0, z0]) + north * n + east * e
    lon, lat, _h = to_ecef.transform(x, y, z, direction="INVERSE")
    return lon, lat


SYNTHETIC_INI = """\
# a test bathymetry
[General]
Vehicle = lauv-test

[Bathymetry]
Latitude (degrees)  = 41.159804
Longitude (degrees) = -8.693256   # the reference
Data =     1000.00 0.00 5.5,
           0.00 1000.00 6.25,
           # a comment inside the list
           -1500.00 -750.00 7,
           2000.42 -1294.40 12.2

[Simulators/Bathymetry]
Enabled = Simulation
"""


def test_dune_offsets_are_north_east_from_the_reference_point():
    got = dune_bathymetry(SYNTHETIC_INI)
    rows = [(1000.0, 0.0, 5.5), (0.0, 1000.0, 6.25), (-1500.0, -750.0, 7.0), (2000.42, -1294.40, 12.2)]
    assert len(got) == len(rows)
    for (lon, lat, d), (north, east, depth) in zip(got, rows, strict=True):
        elon, elat = _dune_displace(LAT0, LON0, north, east)
        assert GEOD.inv(elon, elat, lon, lat)[2] < 0.01, (north, east)
        assert d == depth
    # 1 km north is north (same longitude, later latitude), 1 km east is east
    assert got[0][0] == pytest.approx(LON0, abs=1e-9) and got[0][1] > LAT0
    assert got[1][1] == pytest.approx(LAT0, abs=1e-4) and got[1][0] > LON0


@pytest.mark.parametrize(("text", "says"), [
    ("Latitude (degrees) = 41\nData = 1 2 3\n", "[Bathymetry]"),
    ("[Bathymetry]\nLongitude (degrees) = -8.69\nData = 1 2 3\n", "Latitude"),
    ("[Bathymetry]\nLatitude (degrees) = north\nLongitude (degrees) = -8.69\nData = 1 2 3\n", "Latitude"),
    ("[Bathymetry]\nLatitude (degrees) = 41.15\nLongitude (degrees) = -8.69\n", "no Data"),
    ("[Bathymetry]\nLatitude (degrees) = 41.15\nLongitude (degrees) = -8.69\nData = 1 2 3,\n 4 5,\n 6 7 8\n",
     "row 2"),
    ("[Bathymetry]\nLatitude (degrees) = 41.15\nLongitude (degrees) = -8.69\nData = 1 2 3,\n 4 five 6\n",
     "row 2"),
])
def test_dune_refuses_what_is_not_a_bathymetry(text: str, says: str):
    with pytest.raises(DepthFormatError) as e:
        dune_bathymetry(text)
    assert says in str(e.value)
    assert isinstance(e.value, ValueError)


# -- XYZ / CSV ---------------------------------------------------------------------------------
@pytest.mark.parametrize("text", [
    "lon,lat,depth\n-8.7040,41.1860,3.9\n-8.7035,41.1858,10.7\n",
    "# soundings of the outer harbour\n# datum: chart datum, metres\nlon lat depth\n"
    "-8.7040 41.1860 3.9\n\n-8.7035   41.1858\t10.7\n",
    "# lon, lat, depth (a comment with commas over space-separated numbers)\n-8.7040 41.1860 3.9\n"
    "-8.7035 41.1858 10.7\n",
    "x;y;z\n-8.7040;41.1860;3.9\n# end of line 2\n-8.7035;41.1858;10.7;extra\n",
    "-8.7040, 41.1860, 3.9\n-8.7035, 41.1858, 10.7\n",
])
def test_xyz_reads_headers_comments_and_delimiters(text: str):
    assert xyz_soundings(text) == [(-8.704, 41.186, 3.9), (-8.7035, 41.1858, 10.7)]


def test_xyz_elevation_and_bad_lines():
    assert xyz_soundings("-8.7 41.18 -12.5\n", negative_down=True) == [(-8.7, 41.18, 12.5)]
    with pytest.raises(DepthFormatError, match=r"line 4: .*'-8.7035 north 10.7'"):
        xyz_soundings("lon lat depth\n-8.7040 41.1860 3.9\n# note\n-8.7035 north 10.7\n")
    with pytest.raises(DepthFormatError, match="line 1"):  # numbers are not a header
        xyz_soundings("-8.7040 41.1860\n-8.7035 41.1858 10.7\n")
    with pytest.raises(DepthFormatError, match="no soundings"):
        xyz_soundings("# nothing\nlon lat depth\n")
    with pytest.raises(DepthFormatError, match="not \\[lon, lat\\]"):
        xyz_soundings("41.18 -8.70 3.9\n-8.70 95.0 4.0\n")


# -- GeoJSON keep-out areas --------------------------------------------------------------------
def _ring(lon: float, lat: float, d: float = 0.001) -> list[list[float]]:
    return [[lon, lat], [lon + d, lat], [lon + d, lat + d], [lon, lat + d], [lon, lat]]


FC = {
    "type": "FeatureCollection",
    "features": [
        {"type": "Feature", "properties": {"kind": "pier", "name": "Quay"},
         "geometry": {"type": "Polygon", "coordinates": [_ring(-8.705, 41.184)]}},
        {"type": "Feature", "properties": {"name": "Quay"},
         "geometry": {"type": "MultiPolygon", "coordinates": [[_ring(-8.702, 41.184)], [_ring(-8.699, 41.184)]]}},
        {"type": "Feature", "properties": {"name": "Buoy"}, "geometry": {"type": "Point", "coordinates": [-8.7, 41.18]}},
        {"type": "Feature", "id": "divers", "properties": {"reason": "divers at work until 16:00"},
         "geometry": {"type": "Polygon", "coordinates": [[[*p, 0.0] for p in _ring(-8.696, 41.184)]]}},
        {"type": "Feature", "properties": {},
         "geometry": {"type": "Polygon", "coordinates": [_ring(-8.693, 41.184)]}},
        {"type": "Feature", "properties": {"name": "Lane"},
         "geometry": {"type": "LineString", "coordinates": [[-8.7, 41.18], [-8.69, 41.18]]}},
    ],
}


def test_geojson_reads_polygons_and_multipolygons_and_skips_the_rest():
    got = geojson_keep_out(json.dumps(FC))
    ids = [a["id"] for a in got.keep_out]
    assert ids == ["quay", "quay-2", "divers", "keep-out"]
    assert len({i.lower() for i in ids}) == len(ids)
    assert [a["reason"] for a in got.keep_out] == ["pier (Quay)", "Quay", "divers at work until 16:00",
                                                  "keep-out area"]
    assert [a["area"]["type"] for a in got.keep_out] == ["Polygon", "MultiPolygon", "Polygon", "Polygon"]
    assert dict(got.skipped) == {"Point": 1, "LineString": 1}
    for a in got.keep_out:
        KeepOutArea.model_validate(a)
    # the same areas, their shapes kept (the 3D one flattened)
    for a, i in zip(got.keep_out, (0, 1, 3, 4), strict=True):
        want = shape(FC["features"][i]["geometry"])
        assert shapely.force_2d(want).symmetric_difference(shape(a["area"])).area < 1e-12
        assert all(len(p) == 2 for p in shapely.get_coordinates(shape(a["area"]), include_z=False))
    # a mission takes them as they are
    m = load_example("paper-example.json")
    m["keep_out"] = got.keep_out
    assert len(Mission.model_validate(m).keep_out) == 4


def test_geojson_feature_geometry_clip_and_crs():
    one = geojson_keep_out(FC["features"][0])
    assert [a["id"] for a in one.keep_out] == ["quay"]
    bare = geojson_keep_out(FC["features"][1]["geometry"])
    assert [a["id"] for a in bare.keep_out] == ["keep-out"] and bare.keep_out[0]["area"]["type"] == "MultiPolygon"
    # clipped to a box over the first polygon only: the rest is left out, and said so
    clipped = geojson_keep_out(FC, clip=(-8.7055, 41.1835, -8.7045, 41.1845))
    assert [a["id"] for a in clipped.keep_out] == ["quay"]
    assert shape(clipped.keep_out[0]["area"]).bounds == pytest.approx((-8.705, 41.184, -8.7045, 41.1845))
    assert clipped.skipped["empty after clipping"] == 3
    # the GeoJSON of 2008 in web mercator is reprojected to degrees
    to_merc = Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True)
    ring = [list(to_merc.transform(*p)) for p in _ring(-8.705, 41.184)]
    merc = {"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::3857"}},
            "features": [{"type": "Feature", "properties": {"name": "Quay"},
                          "geometry": {"type": "Polygon", "coordinates": [ring]}}]}
    back = geojson_keep_out(merc).keep_out[0]["area"]
    assert shape(back).bounds == pytest.approx((-8.705, 41.184, -8.704, 41.185), abs=2e-7)


@pytest.mark.parametrize(("doc", "says"), [
    ("{not json", "not JSON"),
    ('{"type": "Topology"}', "unknown type"),
    ('[1, 2]', "not GeoJSON"),
    ({"type": "FeatureCollection"}, "features"),
    ({"type": "FeatureCollection", "features": [{"type": "Polygon"}]}, "features[0]: not a Feature"),
    ({"type": "Polygon", "coordinates": [[[200, 41], [201, 41], [201, 42], [200, 41]]]}, "not [lon, lat] degrees"),
    ({"type": "Polygon", "coordinates": [_ring(-8.0, 41.0, 0.8)]}, "spans"),
    ({"type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "EPSG:999999"}},
      "features": []}, "unknown CRS"),
])
def test_geojson_errors_name_the_problem(doc, says: str):
    with pytest.raises(KeepOutFormatError) as e:
        geojson_keep_out(doc)
    assert says in str(e.value)
    assert isinstance(e.value, ValueError)


def test_geojson_repairs_a_bow_tie_and_simplifies_long_rings():
    bow = [[-8.70, 41.18], [-8.69, 41.19], [-8.69, 41.18], [-8.70, 41.19], [-8.70, 41.18]]
    got = geojson_keep_out({"type": "Polygon", "coordinates": [bow]}).keep_out
    assert len(got) == 1 and shape(got[0]["area"]).area == pytest.approx(0.5 * 0.01 * 0.01, rel=1e-6)
    t = np.linspace(0, 2 * np.pi, 5001)[:-1]
    circle = np.column_stack([-8.70 + 0.01 * np.cos(t), 41.18 + 0.01 * np.sin(t)]).tolist()
    got = geojson_keep_out({"type": "Polygon", "coordinates": [[*circle, circle[0]]]}).keep_out[0]
    assert len(got["area"]["coordinates"][0]) <= 2000
    KeepOutArea.model_validate(got)


# -- GDAL formats (pyogrio) --------------------------------------------------------------------
def _write(path: Path, layer: str, geoms: list, fields: dict[str, list], *, crs: str | None, driver: str) -> None:
    from pyogrio import raw

    raw.write(str(path), np.array(shapely.to_wkb(geoms), dtype=object),
              [np.array(v, dtype=object) for v in fields.values()], list(fields), layer=layer, driver=driver,
              crs=crs, geometry_type="Unknown", promote_to_multi=False, append=path.exists())


def test_geopackage_round_trip_reprojected_to_wgs84(tmp_path: Path):
    pytest.importorskip("pyogrio")
    # PT-TM06 / ETRS89 (Portugal's grid, metres): the source's CRS is reprojected
    to_pt = Transformer.from_crs("EPSG:4326", "EPSG:3763", always_xy=True)
    quay = shapely.Polygon([to_pt.transform(*p) for p in _ring(-8.705, 41.184)])
    pier = shapely.MultiPolygon([shapely.Polygon([to_pt.transform(*p) for p in _ring(lon, 41.180)])
                                 for lon in (-8.702, -8.699)])
    lane = shapely.LineString([to_pt.transform(-8.7, 41.18), to_pt.transform(-8.69, 41.18)])
    path = tmp_path / "harbour.gpkg"
    _write(path, "works", [quay, pier, lane], {"name": ["Cais Norte", "Pontão", "Canal"]}, crs="EPSG:3763",
           driver="GPKG")
    _write(path, "zones", [quay.buffer(20)], {"name": ["Cais Norte"]}, crs="EPSG:3763", driver="GPKG")
    got = file_keep_out(path)
    assert [a["id"] for a in got.keep_out] == ["cais-norte", "pontao", "cais-norte-2"]
    assert [a["reason"] for a in got.keep_out] == ["works (Cais Norte)", "works (Pontão)", "zones (Cais Norte)"]
    assert dict(got.skipped) == {"LineString": 1} and got.layers == ["works", "zones"]
    assert shape(got.keep_out[0]["area"]).bounds == pytest.approx((-8.705, 41.184, -8.704, 41.185), abs=2e-7)
    assert got.keep_out[1]["area"]["type"] == "MultiPolygon"
    for a in got.keep_out:
        KeepOutArea.model_validate(a)
    only = file_keep_out(path, layers=["zones"])
    assert [a["id"] for a in only.keep_out] == ["cais-norte"]
    with pytest.raises(KeepOutFormatError, match="no layer quays"):
        file_keep_out(path, layers=["quays"])


def test_shapefile_in_degrees_and_files_gdal_does_not_read(tmp_path: Path):
    pytest.importorskip("pyogrio")
    path = tmp_path / "piers.shp"
    _write(path, "piers", [shapely.Polygon(_ring(-8.705, 41.184))], {"NAME": ["Molhe"]}, crs="EPSG:4326",
           driver="ESRI Shapefile")
    got = file_keep_out(path)
    assert [(a["id"], a["reason"]) for a in got.keep_out] == [("molhe", "piers (Molhe)")]
    junk = tmp_path / "junk.gpkg"
    junk.write_text("not a geopackage")
    with pytest.raises(KeepOutFormatError, match="junk.gpkg"):
        file_keep_out(junk)
    with pytest.raises(KeepOutFormatError, match="no such file"):
        file_keep_out(tmp_path / "missing.shp")


def test_s57_reads_only_the_layers_that_keep_a_vehicle_out(tmp_path: Path):
    """An S-57 cell's object classes as layers: land, shoreline constructions, restricted areas
    with a restriction that keeps a vehicle out; depth areas and the rest are not read. (GDAL
    cannot write S-57 cells: this one is a GeoPackage with S-57's layers, named .000.)"""
    pytest.importorskip("pyogrio")
    gpkg = tmp_path / "cell.gpkg"
    _write(gpkg, "LNDARE", [shapely.box(-8.70, 41.188, -8.69, 41.19), shapely.Point(-8.7, 41.2)],
           {"OBJNAM": ["Leça da Palmeira", None]}, crs="EPSG:4326", driver="GPKG")
    _write(gpkg, "SLCONS", [shapely.box(-8.709, 41.178, -8.708, 41.19),
                            shapely.LineString([(-8.70, 41.178), (-8.695, 41.178)])],
           {"OBJNAM": ["Quebra-mar Norte", "Quebra-mar Sul"], "CATSLC": ["1", "1"]}, crs="EPSG:4326", driver="GPKG")
    _write(gpkg, "RESARE", [shapely.box(-8.71, 41.18, -8.705, 41.185), shapely.box(-8.72, 41.18, -8.715, 41.185)],
           {"OBJNAM": ["Fishing", "Naval base"], "RESTRN": ["3", "7,14"]}, crs="EPSG:4326", driver="GPKG")
    _write(gpkg, "DEPARE", [shapely.box(-8.72, 41.17, -8.715, 41.175)], {"DRVAL1": ["5"]}, crs="EPSG:4326",
           driver="GPKG")
    cell = gpkg.rename(tmp_path / "PT52LEIX.000")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # "GPKG application_id, but non conformant extension"
        got = file_keep_out(cell)
    assert got.layers == ["LNDARE", "SLCONS", "RESARE"]
    assert [(a["id"], a["reason"]) for a in got.keep_out] == [
        ("leca-da-palmeira", "land (Leça da Palmeira)"),
        ("quebra-mar-norte", "breakwater (Quebra-mar Norte)"),
        ("naval-base", "restricted area: entry prohibited, area to be avoided (Naval base)"),
    ]
    assert dict(got.skipped) == {"Point": 1, "LineString": 1,
                                 "RESARE without a restriction that keeps a vehicle out": 1}


# -- the `pierside chart` commands -------------------------------------------------------------
def test_cli_import_depth_and_keep_out(tmp_path: Path, capsys):
    ini = tmp_path / "bathymetry-test.ini"
    ini.write_text(SYNTHETIC_INI)
    assert cli.main(["chart", "import-depth", str(ini)]) == 0
    out, err = capsys.readouterr()
    doc = json.loads(out)
    assert doc == {"soundings": [list(p) for p in dune_bathymetry(SYNTHETIC_INI)],
                   "source": "DUNE bathymetry bathymetry-test.ini"}
    assert len(out.splitlines()) == 4  # the soundings on one line
    assert "4 soundings" in err
    xyz = tmp_path / "soundings.csv"
    xyz.write_text("lon,lat,elevation\n-8.704,41.186,-3.9\n-8.7035,41.1858,-10.7\n-8.703,41.187,-5\n")
    out_json = tmp_path / "depth.json"
    assert cli.main(["chart", "import-depth", str(xyz), "--values", "elevation", "--source", "survey 2026, CC-BY",
                     "-o", str(out_json)]) == 0
    assert json.loads(out_json.read_text()) == {"soundings": [[-8.704, 41.186, 3.9], [-8.7035, 41.1858, 10.7],
                                                              [-8.703, 41.187, 5.0]], "source": "survey 2026, CC-BY"}
    assert "3 soundings" in capsys.readouterr().out
    xyz.write_text("lon,lat,depth\n-8.704,north,3.9\n")
    with pytest.raises(SystemExit, match=r"soundings.csv: line 2"):
        cli.main(["chart", "import-depth", str(xyz)])
    with pytest.raises(SystemExit, match=r"no \[Bathymetry\] section"):
        cli.main(["chart", "import-depth", str(xyz), "--format", "dune"])

    fc = tmp_path / "harbour.geojson"
    fc.write_text(json.dumps(FC))
    assert cli.main(["chart", "import-keep-out", str(fc)]) == 0
    out, err = capsys.readouterr()
    assert [a["id"] for a in json.loads(out)["keep_out"]] == ["quay", "quay-2", "divers", "keep-out"]
    assert "4 keep-out area(s)" in err and "1 Point" in err and "1 LineString" in err
    bad = tmp_path / "bad.geojson"
    bad.write_text('{"type": "Topology"}')
    with pytest.raises(SystemExit, match="unknown type"):
        cli.main(["chart", "import-keep-out", str(bad)])


def test_cli_attach_writes_the_mission_with_its_chart(tmp_path: Path, capsys):
    ini = tmp_path / "bathymetry-test.ini"
    ini.write_text(SYNTHETIC_INI)
    mission = tmp_path / "mission.json"
    doc = load_example("paper-example.json")
    mission.write_text(json.dumps(doc))
    depot = doc["vehicles"][0]["depot"]
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"kind": "pier", "name": "Quay"},
         "geometry": {"type": "Polygon", "coordinates": [_ring(depot[0] - 0.0005, depot[1] - 0.0005)]}}]}
    ko = tmp_path / "quay.geojson"
    ko.write_text(json.dumps(fc))
    out = tmp_path / "out.json"
    assert cli.main(["chart", "attach", str(mission), "--depth", str(ini), "--keep-out", str(ko),
                     "--min-depth", "2.5", "--min-depth", f"{doc['vehicles'][0]['id']}=3", "-o", str(out)]) == 0
    stdout, stderr = capsys.readouterr()
    got = json.loads(out.read_text())
    m = Mission.model_validate(got)
    assert [z.id for z in m.keep_out] == ["quay"] and len(m.depth.soundings) == 4
    assert [v.min_depth_m for v in m.vehicles] == [3.0] + [2.5] * (len(m.vehicles) - 1)
    assert {k: v for k, v in got.items() if k not in ("keep_out", "depth", "vehicles")} == \
        {k: v for k, v in doc.items() if k != "vehicles"}
    assert f"vehicle {doc['vehicles'][0]['id']}'s depot is inside keep-out area quay (pier (Quay))" in stderr
    assert "4 soundings" in stdout and "1 keep-out area" in stdout
    # what import-depth and import-keep-out wrote is taken too
    depth_json, ko_json = tmp_path / "d.json", tmp_path / "k.json"
    cli.main(["chart", "import-depth", str(ini), "-o", str(depth_json)])
    cli.main(["chart", "import-keep-out", str(ko), "-o", str(ko_json)])
    out2 = tmp_path / "out2.json"
    assert cli.main(["chart", "attach", str(out), "--depth", str(depth_json), "--keep-out", str(ko_json),
                     "-o", str(out2)]) == 0
    assert json.loads(out2.read_text()) == got
    assert "note: no vehicle has a min_depth_m" not in capsys.readouterr().err
    # clipped to the quay's western half; depth without a min_depth_m forbids nothing, and it says so
    w, s = depot[0] - 0.0005, depot[1] - 0.0005
    assert cli.main(["chart", "attach", str(mission), "--depth", str(depth_json), "--keep-out", str(ko_json),
                     f"--clip={w - 0.01},{s - 0.01},{w + 0.0005},{s + 0.01}", "-o", str(out2)]) == 0
    half = shape(json.loads(out2.read_text())["keep_out"][0]["area"])
    assert half.bounds == pytest.approx((w, s, w + 0.0005, s + 0.001))
    assert "note: no vehicle has a min_depth_m" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="no vehicle 'nobody'"):
        cli.main(["chart", "attach", str(mission), "--min-depth", "nobody=2", "-o", str(out2)])


# -- the Leixões examples ----------------------------------------------------------------------
LEIXOES = ("leixoes-phase1.json", "leixoes-phase2.json")


@pytest.mark.parametrize("name", LEIXOES)
def test_leixoes_examples_carry_a_sensible_harbour_chart(name: str):
    doc = load_example(name)
    m = Mission.model_validate(doc)
    assert {z.id for z in m.keep_out} >= {"north-breakwater", "south-breakwater", "oil-terminal-berth-a",
                                          "oil-terminal-berth-b", "land-leca-da-palmeira", "land-matosinhos"}
    assert next(z for z in m.keep_out if z.id == "north-breakwater").reason == "breakwater (Quebra-mar Norte)"
    assert len(m.depth.soundings) == 13_137
    assert all(s in m.depth.source for s in ("bathymetry-apdl.ini", "DUNE", "APDL", "EUPL v1.1"))
    assert all(v.min_depth_m >= 3.0 for v in m.vehicles)  # DUNE's bottom tracking needs 3 m (docs/dune.md)
    # the land is clipped near the mission: small polygons
    for z in m.keep_out:
        minx, miny, maxx, maxy = z.area.to_shapely().bounds
        assert maxx - minx < 0.07 and maxy - miny < 0.05, z.id
    # in a local frame: keep-out areas shrunk by the contract's metre, the soundings' linear
    # interpolation over their Delaunay triangulation (scipy's, as the contract says)
    frame = LocalFrame.around(v.depot for v in m.vehicles)
    zones = {z.id: frame.geom_to_xy(z.area.to_shapely()) for z in m.keep_out}
    pts = np.asarray(m.depth.soundings)
    depth = LinearNDInterpolator(frame.to_xy_array(pts[:, :2].tolist()), pts[:, 2])
    deep = 0
    for v in m.vehicles:
        for p in (v.depot, v.position):
            if p is None:
                continue
            xy = frame.to_xy(p)
            assert not any(g.buffer(-1.0).contains(Point(xy)) for g in zones.values()), (v.id, p)
            d = float(depth(*xy))
            if math.isfinite(d):
                assert d >= v.min_depth_m, (v.id, d)
                deep += 1
    assert deep >= 2  # two depots are inside the soundings (the third is north of them)
    for t in m.tasks:
        able = [v.min_depth_m for v in m.vehicles if t.payload in v.payloads]
        if t.type == "sample":
            xy = frame.to_xy(t.point)
            assert not any(g.buffer(-1.0).contains(Point(xy)) for g in zones.values()), t.id
            assert float(depth(*xy)) >= min(able), t.id
        else:
            area = frame.geom_to_xy(t.area.to_shapely())
            assert all(area.intersection(g).area < 1.0 for g in zones.values()), t.id


def test_leixoes_examples_are_what_the_script_builds():
    """The examples' chart comes from the basemap and DUNE's ini by scripts/build_leixoes_chart.py."""
    soundings = dune_bathymetry(_apdl_text())
    for name in LEIXOES:
        assert load_example(name)["depth"]["soundings"] == [list(s) for s in soundings]
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "build_leixoes_chart.py"), "--check",
                        "--dune", str(DUNE_DIR)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.count("up to date") == 2
    assert "area-4" in r.stdout and "contact-7" in r.stdout  # the depths it measured
    assert (EXAMPLES / "leixoes-phase1.json").read_text().count("\n") < 250  # the soundings on one line
