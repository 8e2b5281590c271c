"""The chart in the console, in headless Chromium against the real server (contract v1.2): the
Leixões mission with its keep-out areas and soundings shows them (hatched areas, depth bands and
their legend, the depth under the pointer); a keep-out area drawn with geoman across a planned
route marks the plan stale; planning again gives routes that go around it (read from the REST API
and checked with shapely); a contact dropped inside it is warned about before planning.

Set PIERSIDE_GUIDE_SHOTS=docs/img to (re)take the operator guide's picture of the chart
(console-chart.png)."""

from __future__ import annotations

import json
import math
import os
import urllib.request
from pathlib import Path

import pytest
from shapely.geometry import LineString, Point, Polygon

from conftest import EXAMPLES

pytestmark = pytest.mark.e2e

SIDE_M = 70.0  # the keep-out square drawn across a route
CLEAR_M = 35.0  # how far it stays from the tasks, the depots and the other keep-out areas
M_PER_DEG_LAT = 111_132.0


def _shots(tmp_path: Path) -> Path:
    d = Path(os.environ.get("PIERSIDE_GUIDE_SHOTS") or tmp_path)
    d.mkdir(parents=True, exist_ok=True)
    return d


def charted_mission() -> dict:
    """Leixões phase 1 with its chart: the example's keep-out areas and soundings, or (an example
    without a chart) a breakwater rectangle and a few soundings made here."""
    m = json.loads((EXAMPLES / "leixoes-phase1.json").read_text())
    m["name"] = "leixoes-chart-e2e"
    if not m.get("keep_out"):
        ring = [[-8.7080, 41.1870], [-8.7068, 41.1870], [-8.7068, 41.1832], [-8.7080, 41.1832], [-8.7080, 41.1870]]
        m["keep_out"] = [{"id": "north-breakwater", "reason": "breakwater",
                          "area": {"type": "Polygon", "coordinates": [ring]}}]
    if not (m.get("depth") or {}).get("soundings"):
        pts = []
        for i in range(13):
            for j in range(11):
                lon, lat = -8.7100 + 0.0012 * i, 41.1780 + 0.0010 * j
                pts.append([round(lon, 6), round(lat, 6), round(4.0 + 8.0 * i / 12 + 2.0 * j / 10, 2)])
        m["depth"] = {"soundings": pts, "source": "synthetic soundings (the test's own)"}
    return m


def get_json(base: str, path: str) -> dict:
    with urllib.request.urlopen(base + path, timeout=30) as r:
        return json.loads(r.read())


def post_json(base: str, path: str, body: dict) -> dict:
    req = urllib.request.Request(base + path, data=json.dumps(body).encode(), method="POST",
                                 headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=60) as r:
        return json.loads(r.read())


class Metres:
    """A local metric frame (equirectangular at the harbour: good to centimetres over a kilometre)."""

    def __init__(self, lon0: float, lat0: float) -> None:
        self.lon0, self.lat0 = lon0, lat0
        self.kx = M_PER_DEG_LAT * math.cos(math.radians(lat0))

    def xy(self, p) -> tuple[float, float]:
        return ((p[0] - self.lon0) * self.kx, (p[1] - self.lat0) * M_PER_DEG_LAT)

    def lonlat(self, x: float, y: float) -> tuple[float, float]:
        return (self.lon0 + x / self.kx, self.lat0 + y / M_PER_DEG_LAT)

    def line(self, path) -> LineString:
        return LineString([self.xy(p) for p in path])

    def poly(self, ring) -> Polygon:
        return Polygon([self.xy(p) for p in ring])


class Screen:
    """Where a [lon, lat] is on the page, from the map's own pointer read-out at two points (the
    map is Web Mercator: linear enough over a few hundred pixels at harbour zoom)."""

    def __init__(self, console) -> None:
        self.c = console
        self.page = console.page
        self.read()

    def _at(self, dx: float, dy: float) -> tuple[float, float, float, float]:
        sel = "[data-testid=cursor-coords]"
        before = self.page.evaluate(f"() => {{ const d = document.querySelector('{sel}').dataset; return d.lon + ',' + d.lat; }}")
        x, y = self.c.map_point(dx, dy)
        self.page.mouse.move(x, y)
        self.page.wait_for_function("([sel, before]) => { const d = document.querySelector(sel).dataset;"
                                    " return d.lon !== undefined && d.lon + ',' + d.lat !== before; }",
                                    arg=[sel, before])
        el = self.page.locator(sel)
        return x, y, float(el.get_attribute("data-lon")), float(el.get_attribute("data-lat"))

    def read(self) -> None:
        for _ in range(10):  # until the map stands still (a zoom or pan may still be gliding)
            self._at(-40, -40)
            x1, y1, lon1, lat1 = self._at(-150, -100)
            x2, y2, lon2, lat2 = self._at(150, 100)
            pair = (lon1, lat1, lon2, lat2)
            if getattr(self, "_last", None) == pair:
                break
            self._last = pair
            self.page.wait_for_timeout(250)
        self.x1, self.y1, self.lon1, self.lat1 = x1, y1, lon1, lat1
        self.sx = (x2 - x1) / (lon2 - lon1)
        self.sy = (y2 - y1) / (lat2 - lat1)

    def px(self, p) -> tuple[float, float]:
        return self.x1 + (p[0] - self.lon1) * self.sx, self.y1 + (p[1] - self.lat1) * self.sy

    def metres_per_px(self) -> float:
        return M_PER_DEG_LAT / abs(self.sy)


def choose_square(plan: dict, mission: dict, frame: Metres) -> tuple[dict, Polygon]:
    """A move of the plan, in open water away from everything else, and a square across its middle."""
    zones = [frame.poly(r) for z in mission["keep_out"]
             for r in ([z["area"]["coordinates"][0]] if z["area"]["type"] == "Polygon"
                       else [p[0] for p in z["area"]["coordinates"]])]
    tasks = [frame.poly(t["area"]["coordinates"][0]) if t["type"] == "survey" else Point(frame.xy(t["point"]))
             for t in mission["tasks"]]
    places = [Point(frame.xy(v["depot"])) for v in mission["vehicles"]]
    others = zones + tasks + places
    best = None
    for s in plan["steps"]:
        if s["action"] != "move" or not s.get("path") or len(s["path"]) < 2:
            continue
        line = frame.line(s["path"])
        if line.length < 2.5 * SIDE_M:
            continue
        for k in range(4, 17):
            c = line.interpolate(k / 20, normalized=True)
            h = SIDE_M / 2
            sq = Polygon([(c.x - h, c.y - h), (c.x + h, c.y - h), (c.x + h, c.y + h), (c.x - h, c.y + h)])
            clear = min(sq.distance(g) for g in others)
            if clear >= CLEAR_M and (best is None or clear > best[2]):
                best = (s, sq, clear)
    assert best is not None, "no move of the plan crosses open water far enough from everything else"
    return best[0], best[1]


def test_the_chart_keep_out_drawn_across_a_route_and_the_replan_going_round(console, tmp_path, server):
    shots = _shots(tmp_path)
    page = console.open().login().page
    mission = charted_mission()
    console.import_mission(tmp_path, mission)
    n_zones = len(mission["keep_out"])

    # the chart: the keep-out areas hatched, the depth bands with their legend, listed in the Mission panel
    page.wait_for_function("() => window.pierside.chart && window.pierside.chart.known", timeout=60_000)
    chart = page.evaluate("window.pierside.chart")
    assert chart["bands"] and chart["soundings"] == len(mission["depth"]["soundings"])
    page.wait_for_selector("[data-testid=depth-legend]", state="visible")
    assert page.locator("[data-testid=depth-legend-row]").count() == len(chart["bands"])
    assert page.locator(".leaflet-depth-pane path.depth-band").count() == len(chart["bands"])
    page.wait_for_function("(n) => document.querySelectorAll('.leaflet-keepout-pane path.keepout-area').length === n",
                           arg=n_zones)
    for z in mission["keep_out"]:
        page.wait_for_selector(f"[data-testid=keepout-area-{z['id']}]", state="attached")
        assert page.input_value(f"[data-testid=keepout-reason-{z['id']}]") == z["reason"]
    # the hatch: the areas are filled with the page's pattern
    fill = page.evaluate("() => getComputedStyle(document.querySelector('path.keepout-area')).fill")
    assert "pierside-keepout-hatch" in fill, fill
    # the fleet's least depth is in the Fleet panel
    v0 = mission["vehicles"][0]
    assert float(page.input_value(f"[data-testid=vehicle-mindepth-{v0['id']}]")) == float(v0.get("min_depth_m", 0))
    assert page.evaluate("window.pierside.chart.warnings") == []

    first = console.plan(time_limit=5)
    assert first["status"] == "solved", first.get("message")
    depots = [v["depot"] for v in mission["vehicles"]]
    frame = Metres(sum(p[0] for p in depots) / len(depots), sum(p[1] for p in depots) / len(depots))
    step, square = choose_square(first, mission, frame)
    assert frame.line(step["path"]).intersects(square)

    # bring the square's middle to the map's centre, and zoom in until it is a good size to click
    page.click("[data-testid=fit-tasks]")
    page.wait_for_timeout(700)
    screen = Screen(console)
    centre_ll = frame.lonlat(square.centroid.x, square.centroid.y)
    for _ in range(4):
        cx, cy = screen.px(centre_ll)
        mx, my = console.map_point(0, 0)
        if abs(cx - mx) > 20 or abs(cy - my) > 20:
            page.mouse.move(mx + 180, my + 120)  # a drag of the map from beside the routes, by the same amount
            page.mouse.down()
            page.mouse.move(mx + 180 + (mx - cx) / 2, my + 120 + (my - cy) / 2, steps=6)
            page.mouse.move(mx + 180 + (mx - cx), my + 120 + (my - cy), steps=6)
            page.mouse.up()
            page.wait_for_timeout(400)
            screen = Screen(console)
            continue
        if SIDE_M / screen.metres_per_px() >= 70:
            break
        page.mouse.move(mx, my)
        page.mouse.wheel(0, -200)
        page.wait_for_timeout(800)
        screen = Screen(console)
    side_px = SIDE_M / screen.metres_per_px()
    assert side_px >= 40, f"the square is {side_px:.0f} px on the screen"

    # draw the keep-out area with geoman: its corners, the first again to close it, then the reason
    corners = [frame.lonlat(x, y) for x, y in list(square.exterior.coords)[:4]]
    page.click("[data-testid=draw-keepout]")
    assert page.get_attribute("[data-testid=map]", "data-draw-mode") == "keepout"
    for p in [*corners, corners[0]]:
        x, y = screen.px(p)
        page.mouse.click(x, y)
        page.wait_for_timeout(150)
    page.wait_for_selector("[data-testid=prompt-dialog]")
    page.fill("[data-testid=prompt-input]", "divers in the water")
    page.click("[data-testid=prompt-ok]")
    page.wait_for_function("(n) => (window.pierside.mission.keep_out || []).length === n", arg=n_zones + 1)
    drawn = [z for z in page.evaluate("window.pierside.mission.keep_out") if z["id"] not in
             {q["id"] for q in mission["keep_out"]}][0]
    assert drawn["reason"] == "divers in the water" and drawn["area"]["type"] == "Polygon"
    area = frame.poly(drawn["area"]["coordinates"][0])
    assert area.area == pytest.approx(SIDE_M * SIDE_M, rel=0.25), area.area
    assert frame.line(step["path"]).intersects(area)  # across the planned route
    page.wait_for_selector(f"[data-testid=keepout-area-{drawn['id']}]", state="attached")
    page.wait_for_selector(f"[data-testid=keepout-row-{drawn['id']}]")

    # the plan is stale: said in the Plan panel, its routes faded
    page.wait_for_selector("[data-testid=plan-stale]", state="visible")
    assert page.evaluate("window.pierside.planStale") is True
    assert f"keep-out area {drawn['id']} added" in page.inner_text("[data-testid=plan-stale-text]")
    assert page.get_attribute("[data-testid=map]", "data-plan-stale") == "true"
    # undo takes the area away and the plan fits again; redo brings both back
    page.keyboard.press("Control+z")
    page.wait_for_function("(n) => (window.pierside.mission.keep_out || []).length === n", arg=n_zones)
    page.wait_for_selector("[data-testid=plan-stale]", state="hidden")
    page.keyboard.press("Control+Shift+z")
    page.wait_for_function("(n) => (window.pierside.mission.keep_out || []).length === n", arg=n_zones + 1)
    page.wait_for_selector("[data-testid=plan-stale]", state="visible")

    # the reason in a tooltip, over the area (a quarter of the way along a diagonal: beside the route)
    a, c = corners[0], corners[2]
    for f in (0.22, 0.78):
        x, y = screen.px((a[0] + f * (c[0] - a[0]), a[1] + f * (c[1] - a[1])))
        page.mouse.move(x, y)
        page.wait_for_timeout(300)
        if page.locator(".keepout-tooltip").count():
            break
    assert "divers in the water" in page.inner_text(".keepout-tooltip")

    # the depth under the pointer, as the server reads it (once the read-out has caught up with it)
    x, y = screen.px(centre_ll)
    page.mouse.move(x + 3, y + 3)
    page.wait_for_function(
        "() => { const c = document.querySelector('[data-testid=cursor-coords]').dataset;"
        " const d = document.querySelector('[data-testid=cursor-depth]').dataset;"
        " return d.lon !== undefined && Math.abs(d.lon - c.lon) < 2e-6 && Math.abs(d.lat - c.lat) < 2e-6; }")
    shown, at = page.evaluate(
        "() => { const el = document.querySelector('[data-testid=cursor-depth]');"
        " return [el.textContent, [Number(el.dataset.lon), Number(el.dataset.lat)]]; }")
    want = post_json(server, "api/tools/depth", {"mission": page.evaluate("window.pierside.mission"), "points": [at]})
    if want["depths"][0] is None:
        assert shown == "depth unknown"
    else:
        assert shown == f"depth {want['depths'][0]:.1f} m", (shown, want)

    # plan again: the new routes go around the drawn area (the plan as the REST API has it)
    before = page.evaluate("window.pierside.planId")
    page.click("[data-testid=plan-stale-replan]")
    page.wait_for_function("(b) => !window.pierside.planning && window.pierside.planId && window.pierside.planId !== b",
                           arg=before, timeout=120_000)
    page.wait_for_selector("[data-testid=plan-stale]", state="hidden")
    second = get_json(server, f"api/plans/{page.evaluate('window.pierside.planId')}")
    assert second["status"] == "solved", second.get("message") or second.get("diagnosis")
    stored = get_json(server, f"api/missions/{second['mission_id']}")["mission"]
    assert drawn["id"] in {z["id"] for z in stored["keep_out"]}
    inner = area.buffer(-1.0)  # the contract's reading: the part inside the area shrunk by 1 m
    crossing = []
    for s in second["steps"]:
        if s["action"] in ("move", "survey") and s.get("path") and len(s["path"]) > 1:
            inside = frame.line(s["path"]).intersection(inner).length
            if inside > 1e-6:
                crossing.append((s["vehicle"], s["action"], s["from"], s["to"], round(inside, 2)))
    assert not crossing, f"paths enter the drawn keep-out area: {crossing}"
    # the route that crossed it is drawn as it is now, every point of its path (it bends)
    page.wait_for_function("(id) => document.querySelector('[data-testid=map]').dataset.routesPlan === id",
                           arg=second["id"])
    assert any(len(s["path"]) > 2 for s in second["steps"] if s["action"] == "move"), "no move bends"

    # the guide's picture: the harbour with the depth layer, the keep-out areas and the routes round them
    page.click("[data-testid=fit-tasks]")
    page.wait_for_timeout(700)
    page.click(".leaflet-control-zoom-out")
    page.wait_for_timeout(700)
    page.locator("[data-testid=chart-details]").scroll_into_view_if_needed()
    page.evaluate("() => document.querySelectorAll('.toast').forEach((t) => t.remove())")
    screen = Screen(console)
    page.mouse.move(*screen.px(centre_ll))
    page.wait_for_function("() => /^depth (\\d+\\.\\d m|unknown)$/.test(document.querySelector('[data-testid=cursor-depth]').textContent)")
    page.wait_for_timeout(400)
    page.screenshot(path=str(shots / "console-chart.png"))

    # a contact dropped inside the drawn area is warned about before planning
    x, y = screen.px(frame.lonlat(area.centroid.x, area.centroid.y))
    page.click("[data-testid=draw-point]")
    page.mouse.click(x, y)
    page.wait_for_function("(n) => window.pierside.mission.tasks.length === n", arg=len(mission["tasks"]) + 1)
    contact = page.evaluate("window.pierside.mission.tasks").pop()["id"]
    badge = f"[data-testid=task-chart-warning-{contact}]"
    page.wait_for_selector(badge, state="visible", timeout=30_000)
    assert drawn["id"] in page.inner_text(badge)
    page.wait_for_selector(f"[data-testid=chart-warning-{contact}]", state="attached")
    page.wait_for_selector("[data-testid=plan-stale]", state="visible")
    page.wait_for_selector(f"[data-testid=chart-warning-row-{contact}]")


def test_keep_out_areas_and_depth_are_imported_from_files(console, tmp_path):
    page = console.open().login().page
    m = charted_mission()
    m.pop("keep_out")
    m.pop("depth")
    m["name"] = "leixoes-chart-import"
    console.import_mission(tmp_path, m)
    page.wait_for_selector("[data-testid=depth-legend]", state="hidden")
    # keep-out areas from a GeoJSON file (a Point in it is skipped and said so)
    gj = tmp_path / "harbour.geojson"
    gj.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": "Fuel pier", "reason": "fuel pier"},
         "geometry": {"type": "Polygon", "coordinates": [[[-8.7010, 41.1852], [-8.7000, 41.1852], [-8.7000, 41.1858],
                                                          [-8.7010, 41.1858], [-8.7010, 41.1852]]]}},
        {"type": "Feature", "properties": {"name": "buoy"}, "geometry": {"type": "Point", "coordinates": [-8.70, 41.18]}},
    ]}))
    with page.expect_file_chooser() as fc:
        page.click("[data-testid=import-keepout]")
    fc.value.set_files(str(gj))
    page.wait_for_function("() => (window.pierside.mission.keep_out || []).length === 1")
    (z,) = page.evaluate("window.pierside.mission.keep_out")
    assert z["reason"] == "fuel pier"
    page.wait_for_selector(f"[data-testid=keepout-area-{z['id']}]", state="attached")
    page.wait_for_selector("[data-testid=toast-warn]:has-text('Point')")
    # depth from a DUNE bathymetry ini (north / east offsets from its reference point)
    rows = [f"{n} {e} {4 + (n + e) / 200:.2f}" for n in range(-400, 401, 100) for e in range(-600, 601, 100)]
    ini = tmp_path / "bathymetry-test.ini"
    ini.write_text("[Bathymetry]\nLatitude (degrees) = 41.1845\nLongitude (degrees) = -8.7030\nData = "
                   + ",\n       ".join(rows) + "\n")
    with page.expect_file_chooser() as fc:
        page.click("[data-testid=import-depth]")
    fc.value.set_files(str(ini))
    page.wait_for_function("(n) => (window.pierside.mission.depth?.soundings || []).length === n", arg=len(rows))
    assert "DUNE bathymetry" in page.evaluate("window.pierside.mission.depth.source")
    page.wait_for_function("() => window.pierside.chart && window.pierside.chart.known", timeout=60_000)
    page.wait_for_selector("[data-testid=depth-legend]", state="visible")
    assert page.get_attribute("[data-testid=depth-summary]", "data-soundings") == str(len(rows))
    # the layer control hides and shows it
    page.uncheck("[data-testid=toggle-depth]")
    page.wait_for_selector("[data-testid=depth-legend]", state="hidden")
    assert page.locator(".leaflet-depth-pane path.depth-band").count() == 0
    page.check("[data-testid=toggle-depth]")
    page.wait_for_selector("[data-testid=depth-legend]", state="visible")
    # a file that is not depth is refused in words
    bad = tmp_path / "nothing.xyz"
    bad.write_text("this is not a sounding\n")
    with page.expect_file_chooser() as fc:
        page.click("[data-testid=import-depth]")
    fc.value.set_files(str(bad))
    page.wait_for_selector("[data-testid=toast-error]:has-text('Importing depth')")
    # deleting the keep-out area from the Mission panel, and removing the depth
    page.click(f"[data-testid=keepout-delete-{z['id']}]")
    page.wait_for_function("() => !(window.pierside.mission.keep_out || []).length")
    page.wait_for_selector(f"[data-testid=keepout-area-{z['id']}]", state="detached")
    page.click("[data-testid=depth-clear]")
    page.wait_for_function("() => !window.pierside.mission.depth")
    page.wait_for_selector("[data-testid=depth-legend]", state="hidden")
