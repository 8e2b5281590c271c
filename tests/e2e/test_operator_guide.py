"""The operator guide's walk-through, as a test: the Leixões trial from import to replanning.

Set PIERSIDE_GUIDE_SHOTS=docs/img to (re)take the guide's screenshots of the real page.
"""

from __future__ import annotations

import copy
import json
import os
from pathlib import Path

import pytest

from conftest import EXAMPLES

pytestmark = pytest.mark.e2e


def _shots(tmp_path: Path) -> Path:
    d = Path(os.environ.get("PIERSIDE_GUIDE_SHOTS") or tmp_path)
    d.mkdir(parents=True, exist_ok=True)
    return d


def test_walk_through_the_leixoes_trial(console, tmp_path):
    shots = _shots(tmp_path)
    page = console.open().login().page
    phase1 = json.loads((EXAMPLES / "leixoes-phase1.json").read_text())
    console.import_mission(tmp_path, phase1)
    page.wait_for_selector("path.coverage-line", state="attached")
    page.wait_for_timeout(800)
    page.screenshot(path=str(shots / "01-mission.png"))

    plan = console.plan(time_limit=3)
    assert plan["status"] == "solved"
    used = {s["vehicle"] for s in plan["steps"]}
    for v in used:
        page.wait_for_selector(f"[data-testid=timeline-group-{v}]", state="attached")
    page.wait_for_timeout(500)
    page.screenshot(path=str(shots / "02-plan.png"))

    # an impossible task: a multibeam area for the fleet with batteries too small
    low = copy.deepcopy(phase1)
    low["name"] = "leixoes-low-battery"
    for v in low["vehicles"]:
        v["battery_wh"] = 9
    console.import_mission(tmp_path, low)
    bad = console.plan(time_limit=2)
    assert bad["status"] != "solved"
    page.wait_for_selector("[data-testid=diagnosis]")
    page.wait_for_selector("[data-testid=relaxation-0]")
    page.wait_for_timeout(400)
    page.screenshot(path=str(shots / "03-diagnosis.png"))

    # dispatch the phase-1 plan and watch it
    console.import_mission(tmp_path, phase1)
    first = console.plan(time_limit=3)
    assert first["status"] == "solved"
    page.fill("[data-testid=dispatch-time-scale]", "150")
    page.select_option("[data-testid=dispatch-sea]", "realistic")
    page.click("[data-testid=dispatch-button]")
    page.wait_for_selector("[data-testid=execution-status][data-status=running]")
    page.wait_for_function("() => window.pierside.simTime > 900", timeout=60_000)
    page.wait_for_selector("[data-testid=discrepancy-table] table", timeout=60_000)
    page.screenshot(path=str(shots / "04-execution.png"))

    # phase 2: contacts spotted in the sidescan data, added while the fleet is out
    page.click("[data-testid=replan-add-contact]")
    console.click_map(60, 40)
    page.click("[data-testid=replan-add-contact]")
    console.click_map(-80, 60)
    page.fill("[data-testid=replan-time-limit]", "3")
    page.click("[data-testid=replan-button]")
    # the confirmation names what each vehicle gets; nothing is switched to before it
    page.click("[data-testid=replan-switch]", timeout=120_000)
    page.wait_for_selector("[data-testid=replan-plan]", timeout=120_000)
    page.wait_for_timeout(1500)
    page.screenshot(path=str(shots / "05-replan.png"))
    assert page.evaluate("window.pierside.plan.status") == "solved"
    if page.get_attribute("[data-testid=execution-status]", "data-status") == "running":
        page.click("[data-testid=abort-button]")
        page.wait_for_selector("[data-testid=execution-status][data-status=aborted]")

    # real vehicles: this server has no IMC link, and the panel says how to configure one;
    # each vehicle of the plan has its select, to bind it to a system once one is heard
    page.click("[data-testid=detach-button]")
    panel = page.locator("[data-testid=panel-vehicles]")
    panel.scroll_into_view_if_needed()
    page.wait_for_selector("[data-testid=systems-empty]")
    for v in {s["vehicle"] for s in page.evaluate("window.pierside.plan.steps")}:
        page.wait_for_selector(f"[data-testid=bind-{v}]")
    page.wait_for_timeout(300)
    panel.screenshot(path=str(shots / "06-vehicles-no-link.png"))
