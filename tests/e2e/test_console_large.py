"""A large mission in the console (issue 12, "Scale"), in headless Chromium against the real
server: above 200 tasks the areas and contacts are drawn on a canvas (no element per task) and a
task row's controls are built only when the row comes near the view; a contact on the canvas is
still selected by a click on the map. (How fast it draws is measured by bench/console_draw.py.)"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

EXAMPLES = Path(__file__).resolve().parents[2] / "domains" / "examples"


def large_mission(n_contacts: int = 230, n_areas: int = 20) -> dict:
    """The harbour example's fleet with a grid of contacts and small survey squares off the pier."""
    doc = json.loads((EXAMPLES / "leixoes-phase1.json").read_text())
    tasks = []
    for i in range(n_contacts):
        lon, lat = -8.712 + (i % 23) * 0.0004, 41.170 + (i // 23) * 0.0004
        tasks.append({"id": f"contact-{i}", "type": "sample", "payload": "camera", "point": [round(lon, 6), round(lat, 6)]})
    for i in range(n_areas):
        lon, lat = -8.712 + i * 0.0005, 41.166
        ring = [[lon, lat], [lon + 0.0003, lat], [lon + 0.0003, lat + 0.0003], [lon, lat + 0.0003], [lon, lat]]
        tasks.append({"id": f"area-{i}", "type": "survey", "payload": "sidescan",
                      "area": {"type": "Polygon", "coordinates": [[[round(x, 6), round(y, 6)] for x, y in ring]]}})
    return {**doc, "name": "large-harbour", "tasks": tasks}


def test_a_large_mission_is_drawn_on_a_canvas_with_rows_built_in_view(console, tmp_path):
    page = console.open().login().page
    doc = large_mission()
    console.import_mission(tmp_path, doc)
    n = len(doc["tasks"])
    page.wait_for_function("(n) => +document.querySelector('[data-testid=map]').dataset.tasksDrawn === n", arg=n)
    assert page.get_attribute("[data-testid=map]", "data-task-renderer") == "canvas"
    # no element per task on the map: one canvas holds them
    assert page.locator("[data-testid^=task-marker-]").count() == 0
    assert page.locator("path[data-testid^=task-area-]").count() == 0

    # every task has its row; the last one's controls only once it is scrolled to
    assert page.locator("[data-testid=task-list] > li").count() == n
    last = doc["tasks"][-1]["id"]
    assert page.locator(f"[data-testid=task-payload-{last}]").count() == 0
    page.locator(f"[data-testid=task-{last}]").scroll_into_view_if_needed()
    page.wait_for_selector(f"[data-testid=task-payload-{last}]")
    assert page.input_value(f"[data-testid=task-payload-{last}]") == "sidescan"

    # a contact on the canvas: its row's zoom button centres the map on it (and selects it); another
    # task is selected from its row; a click on the map's centre selects the contact again
    target = "contact-100"
    page.locator(f"[data-testid=task-{target}]").scroll_into_view_if_needed()
    page.click(f"[data-testid=task-zoom-{target}]")
    page.wait_for_function("(id) => window.pierside.selected === id", arg=target)
    page.click("[data-testid=task-contact-101]", position={"x": 4, "y": 4})
    page.wait_for_function("() => window.pierside.selected === 'contact-101'")
    # where the contact is on the screen, from the map's own pointer read-out at two points; the
    # read-out follows Chromium's mousemove, which may come a frame after the move returns (a CI
    # run read the same point twice), and the map may still be gliding to the contact: so each
    # read waits for the read-out to change, and the pair is read until the map stands still
    readout = "[data-testid=cursor-coords]"

    def at(dx: float, dy: float) -> tuple[float, float]:
        before = page.evaluate(f"() => document.querySelector('{readout}').dataset.lon + ','"
                               f" + document.querySelector('{readout}').dataset.lat")
        page.mouse.move(*console.map_point(dx, dy))
        page.wait_for_function("([sel, before]) => { const d = document.querySelector(sel).dataset;"
                               " return d.lon !== undefined && d.lon + ',' + d.lat !== before; }",
                               arg=[readout, before])
        el = page.locator(readout)
        return float(el.get_attribute("data-lon")), float(el.get_attribute("data-lat"))

    seen: list[tuple[float, float, float, float]] = []
    for _ in range(20):
        at(-50, -50)  # away, so that each read below is a change
        pair = (*at(0, 0), *at(100, 100))
        if seen and pair == seen[-1]:
            break
        seen.append(pair)
        page.wait_for_timeout(300)
    lon0, lat0, lon1, lat1 = seen[-1]
    lon, lat = next(t["point"] for t in doc["tasks"] if t["id"] == target)
    console.click_map((lon - lon0) / (lon1 - lon0) * 100, (lat - lat0) / (lat1 - lat0) * 100)
    page.wait_for_function("(id) => window.pierside.selected === id", arg=target)
    assert "selected" in page.get_attribute(f"[data-testid=task-{target}]", "class")

    # the editing modes work on the canvas's shapes: Erase removes the contact clicked
    for mode in ("edit-mode", "drag-mode"):
        page.click(f"[data-testid={mode}]")
        page.click(f"[data-testid={mode}]")
    page.click("[data-testid=delete-mode]")
    console.click_map((lon - lon0) / (lon1 - lon0) * 100, (lat - lat0) / (lat1 - lat0) * 100)
    page.wait_for_function("(n) => window.pierside.mission.tasks.length === n - 1", arg=n)
    assert target not in {t["id"] for t in console.mission()["tasks"]}
