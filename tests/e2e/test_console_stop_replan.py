"""Issue 20, item 6, in headless Chromium on the simulated fleet: stop one vehicle, replan behind a
confirmation that names what each vehicle gets (the stopped one nothing unless ticked, the data it
holds left on board and said so, nothing held collected again), an execution with a stopped part
and tasks left that does not end `done`; and the badge that says at once when the server does not
answer, with the controls that cannot work turned off until it is back. The same on three DUNE:
test_console_dune.py (opt-in)."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from conftest import mixed_mission
from e2e.conftest import console_page, start_server

pytestmark = pytest.mark.e2e

VIEW = "(id) => fetch(`api/executions/${id}`).then((r) => r.json())"
STOPPED = "noptilus-3"  # its tasks (sidescan, multibeam, camera) another vehicle can take


def _until(cond, timeout_s: float) -> None:
    end = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.1)


def _view(page) -> dict:
    return page.evaluate(VIEW, page.evaluate("window.pierside.executionId"))


def test_stop_one_then_replan_confirms_what_each_gets_and_redoes_nothing_held(console, tmp_path):
    page = console.open().login().page
    console.import_mission(tmp_path, mixed_mission())
    first = console.plan(time_limit=5)
    assert first["status"] == "solved" and STOPPED in {s["vehicle"] for s in first["steps"]}
    page.fill("[data-testid=dispatch-time-scale]", "150")
    page.click("[data-testid=dispatch-button]")
    page.wait_for_selector("[data-testid=execution-status][data-status=running]")
    eid = page.evaluate("window.pierside.executionId")
    # noptilus-3 once it holds data, on its way to its next task (its data far from delivered): stopped
    def working_holding() -> bool:
        v = page.evaluate(VIEW, eid)
        x = v["vehicles"][STOPPED]
        return bool(v["held_tasks"].get(STOPPED)) and x["status"] == "active" and x["action"] != "communicate"

    _until(working_holding, 90.0)
    page.click(f"[data-testid=vehicle-stop-{STOPPED}]")
    assert STOPPED in page.inner_text("[data-testid=confirm-dialog]")
    page.click("[data-testid=confirm-ok]")
    page.wait_for_selector(f"[data-testid=attention-{STOPPED}]")
    held = sorted(_view(page)["held_tasks"][STOPPED])
    assert "stopped by the operator" in page.inner_text(f"[data-testid=attention-{STOPPED}]")
    assert all(t in page.inner_text(f"[data-testid=attention-{STOPPED}]") for t in held)
    assert page.evaluate("window.pierside.executionStatus") == "running"

    # "replan the others": the confirmation says what each gets; nothing is switched to yet
    page.fill("[data-testid=replan-time-limit]", "3")
    page.click("[data-testid=attention-replan]")
    page.wait_for_selector("[data-testid=replan-dialog]", timeout=120_000)
    assert not page.is_checked(f"[data-testid=replan-take-{STOPPED}]")
    assert page.inner_text(f"[data-testid=replan-gets-{STOPPED}]") == "nothing (takes no work)"
    proposal = page.evaluate("window.pierside.proposal") or _view(page)["proposal"]
    assert proposal["preview"] and STOPPED not in proposal["vehicles"]
    for a in proposal["assignments"]:  # the dialog says what the server planned, vehicle by vehicle
        shown = page.inner_text(f"[data-testid=replan-gets-{a['vehicle']}]")
        assert all(t in shown for t in a["tasks"] + a["delivers"]), (a, shown)
    for t in held:
        assert "bring it home" in page.inner_text(f"[data-testid=replan-left-{t}]")
    assert page.evaluate("window.pierside.planId") == first["id"], "a preview is not switched to"
    # ticked, the stopped vehicle gets work again: its own data to deliver; unticked, nothing
    page.check(f"[data-testid=replan-take-{STOPPED}]")
    assert page.is_disabled("[data-testid=replan-switch]")
    page.click("[data-testid=replan-again]")
    page.wait_for_function(f"() => (window.pierside.proposal || {{vehicles: []}}).vehicles.includes({STOPPED!r})",
                           timeout=120_000)
    assert all(t in page.inner_text(f"[data-testid=replan-gets-{STOPPED}]") for t in held)
    page.uncheck(f"[data-testid=replan-take-{STOPPED}]")
    page.click("[data-testid=replan-again]")
    page.wait_for_function(f"() => !(window.pierside.proposal || {{vehicles: [{STOPPED!r}]}}).vehicles"
                           f".includes({STOPPED!r})", timeout=120_000)
    shots = os.environ.get("PIERSIDE_GUIDE_SHOTS")
    if shots:  # the operator guide's picture of the confirmation (docs/img/08-replan-confirm.png)
        page.locator("[data-testid=replan-dialog]").screenshot(path=str(Path(shots) / "08-replan-confirm.png"))
    chosen = page.get_attribute("[data-testid=replan-dialog]", "data-plan-id")
    assert chosen == page.evaluate("window.pierside.proposal")["plan_id"]
    page.click("[data-testid=replan-switch]")
    page.wait_for_selector(f"[data-testid=replan-plan][data-plan-id={chosen}]", timeout=60_000)
    assert page.locator("[data-testid=replan-dialog]").count() == 0
    new = page.evaluate("window.pierside.plan")
    assert new["id"] == chosen and STOPPED not in {s["vehicle"] for s in new["steps"]}
    assert not [s for s in new["steps"] if s["action"] in ("survey", "sample") and s["task"] in held]
    if shots:  # the stopped part in the execution panel: bring it home, replan the others, stop all
        panel = page.locator("[data-testid=panel-execution]")
        panel.scroll_into_view_if_needed()
        box = panel.bounding_box()
        page.screenshot(path=str(Path(shots) / "08-stopped-part.png"),
                        clip={"x": box["x"], "y": box["y"], "width": box["width"], "height": min(box["height"], 620)})

    # its data stays on board: the execution ends `aborted`, the tasks left named; never `done`
    page.wait_for_function("() => window.pierside.executionStatus !== 'running'", polling=500, timeout=120_000)
    assert page.evaluate("window.pierside.executionStatus") == "aborted"
    page.wait_for_selector("[data-testid=execution-tasks-left]", state="visible")
    assert page.inner_text("[data-testid=execution-tasks-left]") == f"Tasks not delivered: {', '.join(held)}"
    doc = _view(page)
    assert doc["status"] == "aborted" and doc["progress"]["tasks_left"] == held
    assert doc["progress"]["tasks_total"] == len(mixed_mission()["tasks"])


def test_the_badge_says_at_once_when_the_server_does_not_answer(browser, tmp_path):
    """The server hangs (SIGSTOP), then is back (SIGCONT), then dies (SIGKILL): the badge says 'server
    unreachable' within about 2 s of its death (a refused connection), within 5 s of a hang (a question
    unanswered for 3 s), and the stop, dispatch and replan buttons are off meanwhile, on again when it
    is back. (Broken once, with the health asked every 15 s: 'server ok' 4 s after the server died.)"""
    procs: list[subprocess.Popen] = []
    with start_server(tmp_path, procs=procs) as base, console_page(browser, base) as c:
        page = c.open().login().page
        doc = mixed_mission()
        doc["tasks"] = doc["tasks"][:2]
        c.import_mission(tmp_path, doc)
        assert c.plan(time_limit=3)["status"] == "solved"
        page.fill("[data-testid=dispatch-time-scale]", "5")
        page.click("[data-testid=dispatch-button]")
        page.wait_for_selector("[data-testid=execution-status][data-status=running]")
        page.wait_for_selector("[data-testid=server-status][data-status=ok]")
        stop = page.locator("[data-testid^=vehicle-stop-]").first
        stop.wait_for()
        assert stop.is_enabled() and page.is_enabled("[data-testid=abort-button]")
        server = procs[0]
        try:
            for sig, within_s in ((signal.SIGSTOP, 6.0), (signal.SIGKILL, 3.0)):
                os.kill(server.pid, sig)
                t0 = time.monotonic()
                page.wait_for_selector("[data-testid=server-status][data-status=down]", timeout=8_000)
                took = time.monotonic() - t0
                print(f"{sig.name}: the badge said it {took:.1f} s later")
                assert took < within_s and page.inner_text("[data-testid=server-status]") == "server unreachable"
                for sel in ("[data-testid=abort-button]", "[data-testid=replan-button]",
                            "[data-testid=dispatch-button]", "[data-testid^=vehicle-stop-]"):
                    assert page.locator(sel).first.is_disabled(), sel
                if sig == signal.SIGSTOP:
                    os.kill(server.pid, signal.SIGCONT)
                    page.wait_for_selector("[data-testid=server-status][data-status=ok]", timeout=6_000)
                    page.wait_for_function("() => !document.querySelector('[data-testid=abort-button]').disabled")
                    assert page.locator("[data-testid^=vehicle-stop-]").first.is_enabled()
        finally:
            if server.poll() is None:
                os.kill(server.pid, signal.SIGCONT)
