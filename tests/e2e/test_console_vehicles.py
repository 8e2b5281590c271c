"""The console's execution stream and its Vehicles panel in headless Chromium against the real
server: a replan that gives no plan (asked by another operator through the API) is shown from
the server's own `replan_failed` event; the Vehicles panel on a server with no IMC link says so
and how to configure one, binds each plan vehicle to a system, asks before dispatching (naming
every vehicle and the plan), and shows the server's refusal in its own words, to send again."""

from __future__ import annotations

import json
import urllib.request

import pytest

from e2e.conftest import TOKEN

pytestmark = pytest.mark.e2e

# one vehicle without an edgetech, one contact: a short plan, and a replan asking for an
# edgetech contact that no vehicle can sample (unsolvable at once, whatever the engine)
MISSION = {
    "name": "replan gives no plan",
    "vehicles": [{"id": "auv-1", "depot": [-8.704, 41.186], "speed_mps": 1.0, "battery_wh": 700, "move_w": 14,
                  "payloads": ["sidescan", "ctd"], "available": True}],
    "tasks": [{"id": "c-1", "type": "sample", "payload": "ctd", "point": [-8.7, 41.1842]}],
}
IMPOSSIBLE = [{"id": "c-edgetech", "type": "sample", "payload": "edgetech", "point": [-8.701, 41.185]}]


def _post(base: str, path: str, body: dict) -> tuple[int, dict]:
    req = urllib.request.Request(base + path, data=json.dumps(body).encode(), method="POST",
                                 headers={"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=120) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


def test_a_replan_that_gives_no_plan_shows_the_servers_replan_failed(console, tmp_path):
    page = console.open().login().page
    console.import_mission(tmp_path, MISSION)
    first = console.plan(time_limit=3)
    assert first["status"] == "solved"
    page.fill("[data-testid=dispatch-time-scale]", "2")
    page.click("[data-testid=dispatch-button]")
    page.wait_for_selector("[data-testid=execution-status][data-status=running]")
    execution = page.evaluate("window.pierside.executionId")
    page.wait_for_function("() => window.pierside.simTime > 0")
    assert page.locator("[data-testid=toast-warn]").count() == 0

    # another operator replans through the API: this console hears it only from the stream
    status, plan = _post(console.base, f"api/executions/{execution}/replan",
                         {"engine": "auto", "time_limit_s": 3, "tasks": IMPOSSIBLE})
    assert status == 201 and plan["status"] != "solved", plan
    toast = page.wait_for_selector("[data-testid=toast-warn]:has-text('Replan gave no new plan')")
    assert f"({plan['status']})" in toast.inner_text()
    # the old plan goes on
    assert page.evaluate("window.pierside.planId") == first["id"]
    assert page.get_attribute("[data-testid=execution-status]", "data-status") == "running"
    page.click("[data-testid=abort-button]")
    page.wait_for_selector("[data-testid=execution-status][data-status=aborted]")


SYSTEM = {"name": "lauv-noptilus-1", "imc_id": 0x2801, "address": "127.0.0.1:6002", "last_heard_s": 0.4,
          "position": [-8.7021, 41.1851], "depth_m": 0.0, "altitude_m": None, "heading_deg": 90.0,
          "speed_mps": 0.0, "op_mode": "SERVICE", "last_error": None, "entities": ["Sidescan"], "fuel_pct": 92.0,
          "plan": {"state": "READY", "plan_id": None, "man_id": None, "progress": None, "eta_s": None}}


def test_the_vehicles_panel_on_a_server_with_no_imc_link(console, tmp_path):
    page = console.open().login().page
    empty = page.wait_for_selector("[data-testid=systems-empty]")
    answer = page.evaluate("() => fetch('api/systems').then(async (r) => [r.status, await r.text()])")
    # this server has no IMC link configured: the list is there and empty, and the panel says how
    assert answer[0] == 200 and json.loads(answer[1]) == []
    assert "PIERSIDE_IMC_PEERS" in empty.inner_text()

    console.import_mission(tmp_path, MISSION)
    console.plan(time_limit=3)
    # each plan vehicle gets a select, with nothing heard to bind it to
    assert page.locator("[data-testid=bind-auv-1] option").all_inner_texts() == ["— not bound —"]
    page.click("[data-testid=fleet-dispatch-button]")
    page.wait_for_selector("[data-testid=toast-warn]:has-text('auv-1 is not bound')")
    assert page.evaluate("window.pierside.executionId") is None

    # a vehicle heard (the server's list, given here: no IMC vehicle in this test)
    page.route("**/api/systems", lambda route: route.fulfill(status=200, content_type="application/json",
                                                           body=json.dumps([SYSTEM])))
    page.wait_for_selector("[data-testid=system-lauv-noptilus-1]")
    assert "SERVICE" in page.inner_text("[data-testid=system-mode-lauv-noptilus-1]")
    assert "READY" in page.inner_text("[data-testid=system-plan-lauv-noptilus-1]")
    page.wait_for_selector("[data-testid=system-marker-lauv-noptilus-1]")
    page.select_option("[data-testid=bind-auv-1]", "lauv-noptilus-1")
    assert page.evaluate("window.pierside.bindings") == {"auv-1": "lauv-noptilus-1"}

    # the confirmation names every vehicle and the plan; Cancel sends nothing
    plan_id = page.evaluate("window.pierside.planId")
    page.click("[data-testid=fleet-dispatch-button]")
    confirm = page.wait_for_selector("[data-testid=confirm-dialog]")
    assert plan_id in confirm.inner_text()
    assert page.inner_text("[data-testid=fleet-confirm-auv-1]") == "auv-1 → lauv-noptilus-1"
    page.click("[data-testid=confirm-cancel]")
    assert page.evaluate("window.pierside.executionId") is None

    # OK sends it; this server has no such vehicle and refuses: its words, as they are
    for _attempt in range(2):
        with page.expect_response(lambda r: r.request.method == "POST" and "/executions" in r.url) as resp:
            page.click("[data-testid=fleet-dispatch-button]" if _attempt == 0 else "[data-testid=fleet-dispatch-retry]")
            page.click("[data-testid=confirm-ok]")
        sent = json.loads(resp.value.request.post_data)
        assert sent["fleet"] == "imc" and sent["vehicles"] == {"auv-1": "lauv-noptilus-1"}
        # no IMC link on this server: 422 naming the fleet, shown in the server's words
        assert resp.value.status == 422
        detail = resp.value.json()["detail"]
        assert [d["loc"] for d in detail] == [["body", "fleet"]] and "no IMC link" in detail[0]["msg"], detail
        page.wait_for_selector("[data-testid=fleet-dispatch-error]", state="visible")
        shown = page.inner_text("[data-testid=fleet-dispatch-error-text]")
        assert detail[0]["msg"] in shown, shown
    assert page.evaluate("window.pierside.executionId") is None
