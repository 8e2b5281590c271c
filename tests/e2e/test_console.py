"""The operator console in headless Chromium against the real server: offline, read-only
without a token, drawing with mouse clicks on the map (geoman), live coverage figures, undo,
planning with the timeline, diagnosis and one-click relaxations, dispatch, replanning with a
phase-2 contact, abort, and file import/export."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

AREA = [(-120, -40), (-60, -55), (-45, 10), (-115, 25)]
REAL_S = 150  # real seconds the dispatch test's fleet stays out at least


def test_console_is_offline_and_read_only_without_a_token(console):
    page = console.open().page
    assert page.is_visible("[data-testid=readonly-badge]")
    assert page.is_disabled("[data-testid=plan-button]")
    assert page.is_disabled("[data-testid=draw-area]")
    assert page.is_disabled("[data-testid=dispatch-button]")
    # the basemap is bundled: land and the hand-made harbour outline render with no tile layer
    page.wait_for_function("() => document.querySelector('[data-testid=map]').dataset.land === 'ok'")
    assert page.locator(".leaflet-tile").count() == 0
    assert page.locator(".leaflet-pane.leaflet-detail-pane path").count() >= 5
    assert page.is_visible("[data-testid=cursor-coords]")
    assert page.is_visible(".leaflet-control-scale")
    assert page.evaluate("window.pierside.role") == "anonymous"


def test_wrong_token_is_refused(console):
    page = console.open().page
    page.fill("[data-testid=login-token]", "not-the-token")
    page.click("[data-testid=login-button]")
    page.wait_for_selector("[data-testid=toast-error]")
    assert page.is_visible("[data-testid=readonly-badge]")


def test_draw_edit_undo_and_plan(console):
    page = console.open().login().page
    console.draw_polygon(AREA)
    console.draw_rect((20, 50), (110, 120))
    console.draw_point((60, -40))
    tasks = console.mission()["tasks"]
    assert [t["type"] for t in tasks] == ["survey", "survey", "sample"]
    area, rect, contact = (t["id"] for t in tasks)
    assert len(tasks[0]["area"]["coordinates"][0]) == 5  # closed ring of 4 corners
    assert len(tasks[1]["area"]["coordinates"][0]) == 5

    # live figures from POST /api/coverage, and the coverage lines on the map
    page.wait_for_function(f"() => /m/.test(document.querySelector('[data-testid=task-path-length-{area}]').textContent)")
    assert "ha" in page.inner_text(f"[data-testid=task-area-m2-{area}]") or "m²" in page.inner_text(
        f"[data-testid=task-area-m2-{area}]")
    page.wait_for_selector("path.coverage-line", state="attached")

    # payload choice from what the fleet carries
    page.select_option(f"[data-testid=task-payload-{rect}]", "multibeam")
    assert [t for t in console.mission()["tasks"] if t["id"] == rect][0]["payload"] == "multibeam"

    # delete with the keyboard, then undo and redo
    page.click(f"[data-testid=task-marker-{contact}]")
    assert page.evaluate("window.pierside.selected") == contact
    page.keyboard.press("Delete")
    assert len(console.mission()["tasks"]) == 2
    page.keyboard.press("Control+z")
    assert len(console.mission()["tasks"]) == 3
    page.keyboard.press("Control+Shift+z")
    assert len(console.mission()["tasks"]) == 2
    page.keyboard.press("Control+z")
    assert len(console.mission()["tasks"]) == 3

    plan = console.plan()
    assert plan["status"] == "solved"
    assert page.get_attribute("[data-testid=plan-status]", "data-status") == "solved"
    vehicles = sorted({s["vehicle"] for s in plan["steps"]})
    for v in vehicles:
        page.wait_for_selector(f"[data-testid=timeline-group-{v}]")
    assert page.locator(".vis-item.act-survey").count() >= 2
    assert page.locator("path.route-move").count() >= 1
    assert page.locator("path.route-survey").count() >= 2
    assert page.get_attribute("[data-testid=plan-check]", "data-valid") == "true"
    assert page.is_visible(f"[data-testid=imc-link-{vehicles[0]}]")
    # the mission was saved on the way
    assert page.evaluate("window.pierside.missionId")
    assert page.evaluate("window.pierside.dirty") is False


def test_unsolvable_mission_shows_diagnosis_and_relaxes_in_one_click(console):
    page = console.open().login().page
    console.draw_point((40, -30))
    contact = console.mission()["tasks"][0]["id"]
    # edgetech: no vehicle of the default fleet carries it, flagged before planning
    page.select_option(f"[data-testid=task-payload-{contact}]", "edgetech")
    page.wait_for_selector(f"[data-testid=task-flag-{contact}]")
    plan = console.plan()
    assert plan["status"] == "unsolvable"
    page.wait_for_selector("[data-testid=diagnosis]")
    assert contact in page.inner_text("[data-testid=diagnosis]")
    page.wait_for_selector(f"[data-testid=infeasible-task-{contact}]")
    page.wait_for_selector(f"[data-testid=task-infeasible-{contact}]")
    page.click("[data-testid=relaxation-0]")
    page.wait_for_function("() => !window.pierside.planning && window.pierside.plan.status === 'solved'",
                           timeout=120_000)
    assert page.is_hidden("[data-testid=diagnosis]")


def test_dispatch_watch_replan_with_a_phase2_contact_and_abort(console):
    page = console.open().login().page
    console.draw_polygon(AREA)
    console.draw_point((60, -40))
    first = console.plan()
    assert first["status"] == "solved"
    # a time scale that leaves the fleet out for at least REAL_S real seconds: everything below (the
    # replan, the first actions ending) is over long before, so the abort meets a running execution
    scale = max(1, min(100, int(first["makespan_s"] // REAL_S)))
    page.fill("[data-testid=dispatch-time-scale]", str(scale))
    page.select_option("[data-testid=dispatch-sea]", "realistic")
    page.click("[data-testid=dispatch-button]")
    page.wait_for_function("() => window.pierside.executionId")
    page.wait_for_selector("[data-testid=execution-status][data-status=running]")
    vehicle = first["steps"][0]["vehicle"]
    page.wait_for_selector(f"[data-testid=vehicle-marker-{vehicle}]")
    page.wait_for_selector(".vis-custom-time", state="attached")
    page.wait_for_function("() => window.pierside.simTime > 60")
    # phase-2: a new contact drawn while the fleet is out, then replan from here
    page.click("[data-testid=replan-add-contact]")
    console.click_map(100, 30)
    assert "1 new" in page.inner_text("[data-testid=replan-summary]")
    old_mission = page.evaluate("window.pierside.missionId")
    page.fill("[data-testid=replan-time-limit]", "3")
    page.click("[data-testid=replan-button]")
    # the confirmation names what each vehicle gets; nothing is switched to before it
    page.click("[data-testid=replan-switch]", timeout=120_000)
    page.wait_for_selector("[data-testid=replan-plan]", timeout=120_000)
    new_mission = page.get_attribute("[data-testid=replan-plan]", "data-mission-id")
    assert new_mission and new_mission != old_mission
    page.wait_for_function(f"() => window.pierside.missionId === {json.dumps(new_mission)}")
    assert page.evaluate("window.pierside.executionId")
    # the same execution goes on; the discrepancy table fills as actions end
    page.wait_for_selector("[data-testid=discrepancy-table] table", timeout=REAL_S * 1000)
    eid = page.evaluate("window.pierside.executionId")
    assert page.get_attribute("[data-testid=execution-status]", "data-status") == "running"
    page.click("[data-testid=abort-button]")
    page.wait_for_selector("[data-testid=execution-status][data-status=aborted]")
    # the server agrees: the execution stopped before its end
    doc = page.evaluate("(id) => fetch(`api/executions/${id}`).then((r) => r.json())", eid)
    assert doc["status"] == "aborted", doc["status"]
    assert doc["sim_time_s"] < first["makespan_s"]


def test_export_and_import(console, tmp_path):
    page = console.open().login().page
    console.draw_polygon(AREA)
    with page.expect_download() as dl:
        page.click("[data-testid=export-tasks]")
    fc = json.loads(Path(dl.value.path()).read_text())
    assert fc["type"] == "FeatureCollection" and fc["features"][0]["geometry"]["type"] == "Polygon"
    with page.expect_download() as dl:
        page.click("[data-testid=export-mission]")
    mission = json.loads(Path(dl.value.path()).read_text())
    assert mission["tasks"][0]["type"] == "survey"

    # import the tasks back: the ids are made unique
    path = tmp_path / "tasks.geojson"
    path.write_text(json.dumps(fc))
    with page.expect_file_chooser() as fcw:
        page.click("[data-testid=import-tasks]")
    fcw.value.set_files(str(path))
    page.wait_for_function("() => window.pierside.mission.tasks.length === 2")
    ids = [t["id"] for t in console.mission()["tasks"]]
    assert len(set(ids)) == 2


def test_edit_a_corner_and_move_a_contact_with_the_mouse(console):
    page = console.open().login().page
    console.draw_polygon(AREA)
    console.draw_point((60, -40))
    before = console.mission()["tasks"]
    # edit mode: drag the first corner of the area
    page.click("[data-testid=edit-mode]")
    x, y = console.map_point(*AREA[0])
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x - 30, y - 20, steps=5)
    page.mouse.up()
    page.wait_for_function(
        "(ring) => JSON.stringify(window.pierside.mission.tasks[0].area.coordinates[0]) !== ring",
        arg=json.dumps(before[0]["area"]["coordinates"][0]))
    page.keyboard.press("Escape")
    # move mode: drag the contact
    page.click("[data-testid=drag-mode]")
    x, y = console.map_point(60, -40)
    page.mouse.move(x, y)
    page.mouse.down()
    page.mouse.move(x + 40, y + 25, steps=5)
    page.mouse.up()
    page.wait_for_function(
        "(p) => JSON.stringify(window.pierside.mission.tasks[1].point) !== p",
        arg=json.dumps(before[1]["point"]))
    page.keyboard.press("Escape")
    # both edits are undoable, the contact's first. A drag may leave a late second edit of the same
    # point on a loaded machine (known: docs/operator-guide.md), so undo until the point is back,
    # a few presses at most, with the corner edit untouched meanwhile; then the corner's.
    page.wait_for_timeout(300)
    for _ in range(3):
        page.keyboard.press("Control+z")
        if console.mission()["tasks"][1]["point"] == before[1]["point"]:
            break
    assert console.mission()["tasks"][1]["point"] == before[1]["point"]
    assert console.mission()["tasks"][0]["area"] != before[0]["area"]
    for _ in range(3):
        page.keyboard.press("Control+z")
        if console.mission()["tasks"][0]["area"] == before[0]["area"]:
            break
    assert console.mission()["tasks"][0]["area"] == before[0]["area"]
