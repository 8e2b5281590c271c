"""The console against real vehicles: three DUNE (../shared/dune, lauv-noptilus-1..3, instances 7..9:
udp 127.0.0.1:6009..6011, at x10) talking to a Pierside server whose IMC link is bound to
127.0.0.1:6301. In Chromium the operator sees the three systems in the Real vehicles panel, binds
the plan's vehicles to them, confirms a dispatch that names every vehicle and the plan, follows the
live tracks and the execution to "plan completed" with the discrepancy table filled from DUNE's
telemetry; in a second run replans mid-way ("Replan from here",
confirmed: the vehicles switch to the new plan); in a third stops one vehicle while the others
go on, then all. A second test (issue 20) stops a vehicle holding data and replans behind the
confirmation (the stopped vehicle gets nothing, its data is not collected again, the execution does
not end `done` with it left on board), brings it home; then fails a vehicle's part (IMC Abort from
another console: DUNE fails the plan), replans the others and brings the failed one home. The
mission is the Leixões phase-1 fleet with the short survey boxes of tests/test_dune_fleet.py (its
areas lie too shallow in DUNE's bathymetry: docs/imc.md).
DUNE's early refusal ("Daemon: CPU usage is too high") is met as an operator would: Send again.
Every DUNE and the server are stopped by their PID in the fixture. Loopback only."""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from dune_harness import (
    OVERLOAD,
    TRANSIENT,
    Overloaded,
    Watch,
    overload_retried,
    start_vehicles,
    stop_vehicles,
)
from requirements import require
from test_dune_fleet import PHASE1, short_mission

from e2e.conftest import Console, console_page, start_server

LINK = "127.0.0.1:6301"
MULT = 10
FIRST = 7  # DUNE instances 7..9 (udp 6009..6011): none of the other DUNE tests use them
VEHICLES = {FIRST + i: (f"lauv-noptilus-{i + 1}", f"noptilus-{i + 1}") for i in range(3)}


@pytest.fixture(scope="module")
def dune_server(tmp_path_factory) -> Iterator[str]:
    require("dune")
    require("console")
    work = tmp_path_factory.mktemp("dune-console")
    depots = {v["id"]: v["depot"] for v in PHASE1["vehicles"]}
    env = {"PIERSIDE_IMC_BIND": LINK, "PIERSIDE_IMC_PEERS": ",".join(f"127.0.0.1:{6002 + k}" for k in VEHICLES)}
    # the server first (its start is slow on a loaded machine), then the vehicles
    with start_server(work, env, timeout_s=180) as base:
        procs: list[subprocess.Popen] = []
        try:
            procs += start_vehicles([(k, name, *depots[vid]) for k, (name, vid) in VEHICLES.items()], LINK, MULT,
                                    work)
            yield base
        finally:
            stop_vehicles(procs[::-1])


@pytest.fixture
def page_on(dune_server, browser) -> Iterator[Console]:
    # three DUNE load the machine: long waits
    with console_page(browser, dune_server, timeout_ms=60_000, navigation_timeout_ms=180_000) as c:
        yield c


def _dispatch(c: Console, plan_id: str) -> list[str]:
    """Dispatch as the operator does: confirm, and Send again while DUNE says it is too busy."""
    page = c.page
    page.click("[data-testid=fleet-dispatch-button]")
    refusals: list[str] = []
    for _attempt in range(8):
        confirm = page.wait_for_selector("[data-testid=confirm-dialog]")
        text = confirm.inner_text()
        assert plan_id in text, text
        busy = {st["vehicle"] for st in page.evaluate("window.pierside.plan.steps")}
        for name, vid in VEHICLES.values():
            if vid in busy:  # every vehicle of the plan, with the system it goes to
                assert page.inner_text(f"[data-testid=fleet-confirm-{vid}]") == f"{vid} → {name}"
        before = page.evaluate("window.pierside.executionId")
        page.click("[data-testid=confirm-ok]")
        page.wait_for_function(
            "(before) => (window.pierside.executionId && window.pierside.executionId !== before)"
            " || !document.querySelector('[data-testid=fleet-dispatch-error]').hidden",
            arg=before, timeout=90_000)
        if page.locator("[data-testid=fleet-dispatch-error]").is_hidden():
            return refusals
        said = page.inner_text("[data-testid=fleet-dispatch-error-text]")
        assert any(w in said for w in TRANSIENT), said  # the vehicle's own words, shown as they are
        refusals.append(said)
        time.sleep(3)
        page.click("[data-testid=fleet-dispatch-retry]")
    raise AssertionError(f"DUNE kept refusing: {refusals}")


def _systems_ready(c: Console) -> None:
    for name, _vid in VEHICLES.values():
        c.page.wait_for_selector(f"[data-testid=system-{name}]", timeout=120_000)
        c.page.wait_for_selector(f"[data-testid=system-mode-{name}]:has-text('SERVICE')", timeout=120_000)
        c.page.wait_for_selector(f"[data-testid=system-plan-{name}]:not(:has-text('EXECUTING'))", timeout=60_000)


def _wait_end(c: Console) -> None:
    """Until the execution ends; it must be `done`. Overloaded when DUNE failed it for want of CPU
    (its words are the execution's message): the test runs again, as the operator would."""
    c.page.wait_for_function("() => ['done', 'failed', 'aborted'].includes(window.pierside.executionStatus)",
                             polling=1000, timeout=400_000)
    eid = c.page.evaluate("window.pierside.executionId")
    ex = c.page.evaluate("(id) => fetch(`api/executions/${id}`).then((r) => r.json())", eid)
    if ex["status"] == "failed" and any(w in (ex.get("message") or "") for w in OVERLOAD):
        raise Overloaded(ex["message"])
    assert ex["status"] == "done", (ex["status"], ex.get("message"))


# Opt-in (PIERSIDE_DUNE_CONSOLE=1): it passed in its runs here (287 s alone), but in the fresh-clone
# CI run, with three DUNE, the server and Chromium on two cores, DUNE failed the first plan with
# "Path Control: along-track divergence error" (a starved control loop); the three-DUNE REST runs
# (tests/test_dune_fleet.py) stay in the suite. docs/imc.md.
@pytest.mark.skipif(os.environ.get("PIERSIDE_DUNE_CONSOLE") != "1",
                    reason="opt-in: PIERSIDE_DUNE_CONSOLE=1 runs the console on three DUNE (docs/imc.md)")
@overload_retried
def test_the_console_runs_phase1_on_three_dune_replans_and_stops_them(page_on: Console, tmp_path: Path):
    require("dune")
    require("chromium")
    c = page_on
    page = c.open().page
    if page.is_visible("[data-testid=login-token]"):  # a run again (overload_retried) is logged in already
        c.login()
    c.import_mission(tmp_path, short_mission())
    plan = c.plan(time_limit=20)
    assert plan["status"] == "solved" and {s["vehicle"] for s in plan["steps"]} == {v for _, v in VEHICLES.values()}

    # the panel lists the three vehicles as DUNE announces them, placed on the map
    _systems_ready(c)
    for name, _vid in VEHICLES.values():
        page.wait_for_selector(f"[data-testid=system-marker-{name}]")
    for name, vid in VEHICLES.values():
        page.select_option(f"[data-testid=bind-{vid}]", name)
    assert page.evaluate("window.pierside.bindings") == {vid: name for name, vid in VEHICLES.values()}

    print("DUNE refusals before the dispatch was taken:", _dispatch(c, plan["id"]))
    page.wait_for_function("() => window.pierside.executionStatus === 'running'", polling=1000)
    for name, _vid in VEHICLES.values():
        page.wait_for_selector(f"[data-testid=system-plan-{name}]:has-text('EXECUTING')", timeout=60_000)
    # live tracks from DUNE's telemetry: each vehicle's marker, and trails that grow
    for _name, vid in VEHICLES.values():
        page.wait_for_selector(f"[data-testid=vehicle-marker-{vid}]", timeout=60_000)
    page.wait_for_function(
        "() => [...document.querySelectorAll('path.vehicle-trail')].filter((p) => (p.getAttribute('d') || '')"
        ".split('L').length > 3).length >= 3", timeout=120_000)
    shots = os.environ.get("PIERSIDE_GUIDE_SHOTS")
    if shots:  # the operator guide's pictures (docs/img/07-*.png): three DUNE running the plan
        page.wait_for_timeout(1500)
        page.screenshot(path=str(Path(shots) / "07-dune-running.png"))
        panel = page.locator("[data-testid=panel-vehicles]")
        panel.scroll_into_view_if_needed()
        panel.screenshot(path=str(Path(shots) / "07-vehicles-dune.png"))
    _wait_end(c)
    # what each vehicle said, kept in the panel: its plan completed
    for _name, vid in VEHICLES.values():
        page.wait_for_selector(f"[data-testid=vehicle-notice-plan_completed-{vid}]:has-text('plan completed')")
    # the discrepancy table, from DUNE's own timing: a row per vehicle and action of the plan
    for vid, action in {(s["vehicle"], s["action"]) for s in plan["steps"]}:
        page.wait_for_selector(f"[data-testid=discrepancy-{vid}-{action}]")

    # a second run: replan mid-way from the fleet's state; the vehicles run the new plan
    first = page.evaluate("window.pierside.executionId")
    _systems_ready(c)
    _dispatch(c, plan["id"])
    second = page.evaluate("window.pierside.executionId")
    assert second != first
    page.wait_for_function("() => window.pierside.executionStatus === 'running'", polling=1000)
    view = "(id) => fetch(`api/executions/${id}`).then((r) => r.json())"
    page.wait_for_function(f"async (id) => Object.values((await ({view})(id)).vehicles)"
                           ".some((v) => v.action === 'survey')", arg=second, polling=1000, timeout=180_000)
    page.fill("[data-testid=replan-time-limit]", "15")
    page.click("[data-testid=replan-button]")
    _confirm_replan(c)
    new = page.evaluate(f"async (id) => (await ({view})(id)).plan_id", second)
    assert new != plan["id"] and page.evaluate("window.pierside.executionId") == second
    assert page.evaluate("window.pierside.plan.status") == "solved"
    new_steps = page.evaluate("window.pierside.plan.steps")
    busy = {s["vehicle"] for s in new_steps}
    for name, vid in VEHICLES.values():
        if vid in busy:
            page.wait_for_selector(f"[data-testid=system-plan-{name}]:has-text('{new}')", timeout=60_000)

    # the new plan runs to its end (or is stopped, if the vehicles are still out after 5 minutes)
    try:
        page.wait_for_function("() => window.pierside.executionStatus !== 'running'", polling=1000, timeout=300_000)
    except Exception:  # noqa: BLE001 - still running: stop all, as the operator would
        page.click("[data-testid=fleet-stop-all]")
        page.click("[data-testid=confirm-ok]")

    # a third run: stop the vehicle with the longest part while it runs; the others go on; then all
    _systems_ready(c)
    shown = page.evaluate("window.pierside.plan")  # the console now shows the replanned plan: it is sent
    _dispatch(c, shown["id"])
    third = page.evaluate("window.pierside.executionId")
    assert third != second
    page.wait_for_function("() => window.pierside.executionStatus === 'running'", polling=1000)
    ends = {v: max(st["start_s"] + st["duration_s"] for st in shown["steps"] if st["vehicle"] == v)
            for v in {st["vehicle"] for st in shown["steps"]}}
    one = max(ends, key=ends.get)
    one_name = next(n for n, v in VEHICLES.values() if v == one)
    page.wait_for_selector(f"[data-testid=system-plan-{one_name}]:has-text('EXECUTING')", timeout=60_000)
    page.wait_for_selector(f"[data-testid=fleet-stop-{one}]")
    page.click(f"[data-testid=fleet-stop-{one}]")
    assert one in page.inner_text("[data-testid=confirm-dialog]")
    page.click("[data-testid=confirm-ok]")
    page.wait_for_function(f"async (id) => ((await ({view})(id)).vehicles[{one!r}] || {{}}).status === 'aborted'",
                           arg=third, polling=1000, timeout=60_000)
    page.wait_for_selector(f"[data-testid=system-plan-{one_name}]:not(:has-text('EXECUTING'))", timeout=60_000)
    assert page.evaluate("window.pierside.executionStatus") == "running"  # the others go on
    page.click("[data-testid=fleet-stop-all]")
    page.click("[data-testid=confirm-ok]")
    page.wait_for_function("() => window.pierside.executionStatus === 'aborted'", polling=1000, timeout=60_000)
    for name, _vid in VEHICLES.values():
        page.wait_for_selector(f"[data-testid=system-plan-{name}]:not(:has-text('EXECUTING'))", timeout=60_000)


WATCH_PORT = 6149  # a console of the test's own that aborts a vehicle (nothing is sent to it)


def _view(page, eid: str) -> dict:
    return page.evaluate("(id) => fetch(`api/executions/${id}`).then((r) => r.json())", eid)


def _until(cond, timeout_s: float, every_s: float = 1.0):
    end = time.monotonic() + timeout_s
    while True:
        got = cond()
        if got or time.monotonic() > end:
            return got
        time.sleep(every_s)


def _confirm_replan(c: Console) -> str:
    """Switch in the replan's confirmation; plan again when the server says the fleet moved on since
    (real vehicles go on while the operator looks). The plan switched to."""
    page = c.page
    page.wait_for_selector("[data-testid=replan-dialog]", timeout=180_000)
    for _ in range(4):
        page.wait_for_selector("[data-testid=replan-switch]:not([disabled])", timeout=180_000)
        chosen = page.get_attribute("[data-testid=replan-dialog]", "data-plan-id")
        page.click("[data-testid=replan-switch]")
        page.wait_for_function("() => !document.querySelector('[data-testid=replan-dialog]')"
                               " || !document.querySelector('[data-testid=replan-error]').hidden", timeout=120_000)
        if page.locator("[data-testid=replan-dialog]").count() == 0:
            page.wait_for_selector(f"[data-testid=replan-plan][data-plan-id={chosen}]", timeout=60_000)
            return chosen
        said = page.inner_text("[data-testid=replan-error]")
        print("the switch was refused, planning again:", said)
        assert "moved on" in said or any(w in said for w in TRANSIENT), said
        page.click("[data-testid=replan-again]")
    raise AssertionError("the replan was refused every time")


def _over(c: Console, eid: str, timeout_s: float = 400.0) -> dict:
    c.page.wait_for_function("() => window.pierside.executionStatus !== 'running'", polling=1000,
                             timeout=timeout_s * 1000)
    ex = _view(c.page, eid)
    if ex["status"] == "failed" and any(w in (ex.get("message") or "") for w in OVERLOAD):
        raise Overloaded(ex["message"])
    return ex


def _home(c: Console, vehicle: str) -> None:
    """Bring it home from the console, sending again while DUNE says it is too busy."""
    page = c.page
    for _ in range(6):
        page.click(f"[data-testid=vehicle-home-{vehicle}]")
        page.click("[data-testid=confirm-ok]")
        try:
            page.wait_for_function(f"() => window.pierside.executionStatus === 'running' && document.querySelector("
                                   f"'[data-testid=attention-{vehicle}]') === null", timeout=30_000)
            return
        except Exception:  # noqa: BLE001 - refused (a toast says why): again, as an operator would
            time.sleep(3)
    raise AssertionError(f"{vehicle} could not be brought home")


@pytest.mark.skipif(os.environ.get("PIERSIDE_DUNE_CONSOLE") != "1",
                    reason="opt-in: PIERSIDE_DUNE_CONSOLE=1 runs the console on three DUNE (docs/imc.md)")
@overload_retried
def test_the_console_on_three_dune_replans_without_a_stopped_or_failed_vehicle_and_brings_it_home(
        page_on: Console, tmp_path: Path):
    require("dune")
    require("chromium")
    c = page_on
    page = c.open().page
    if page.is_visible("[data-testid=login-token]"):
        c.login()
    names = {vid: name for name, vid in VEHICLES.values()}
    c.import_mission(tmp_path, short_mission())
    plan = c.plan(time_limit=20)
    assert plan["status"] == "solved"
    _systems_ready(c)
    for name, vid in VEHICLES.values():
        page.select_option(f"[data-testid=bind-{vid}]", name)

    # 1. a vehicle holding data is stopped; the replan gives it nothing and redoes nothing it holds
    t0 = time.monotonic()
    _dispatch(c, plan["id"])
    page.wait_for_function("() => window.pierside.executionStatus === 'running'", polling=1000)
    eid = page.evaluate("window.pierside.executionId")

    def holding() -> str | None:
        v = _view(page, eid)
        if v["status"] != "running":  # over before any vehicle held data: why, at once
            if v["status"] == "failed" and any(w in (v.get("message") or "") for w in OVERLOAD):
                raise Overloaded(v["message"])
            raise AssertionError(f"the execution ended {v['status']} before a vehicle held data: {v['message']}")
        return next((k for k, t in v["held_tasks"].items() if t and v["vehicles"][k]["status"] == "active"
                     and v["vehicles"][k]["action"] != "communicate"), None)

    one = _until(holding, 300.0)
    assert one, _view(page, eid)
    page.click(f"[data-testid=vehicle-stop-{one}]")
    page.click("[data-testid=confirm-ok]")
    page.wait_for_selector(f"[data-testid=attention-{one}]", timeout=60_000)
    page.wait_for_selector(f"[data-testid=system-plan-{names[one]}]:not(:has-text('EXECUTING'))", timeout=60_000)
    held = sorted(_view(page, eid)["held_tasks"][one])
    print(f"{one} stopped holding {held} at {time.monotonic() - t0:.0f} s")
    page.fill("[data-testid=replan-time-limit]", "15")
    page.click("[data-testid=attention-replan]")
    page.wait_for_selector("[data-testid=replan-dialog]", timeout=180_000)
    assert not page.is_checked(f"[data-testid=replan-take-{one}]")
    assert page.inner_text(f"[data-testid=replan-gets-{one}]") == "nothing (takes no work)"
    for t in held:
        assert "bring it home" in page.inner_text(f"[data-testid=replan-left-{t}]")
    new = _confirm_replan(c)
    steps = page.evaluate("window.pierside.plan.steps")
    assert one not in {s["vehicle"] for s in steps}
    assert not [s for s in steps if s["action"] in ("survey", "sample") and s["task"] in held]
    for vid in {s["vehicle"] for s in steps}:
        page.wait_for_selector(f"[data-testid=system-plan-{names[vid]}]:has-text('{new}')", timeout=60_000)
    ex = _over(c, eid)
    assert ex["status"] == "aborted" and ex["progress"]["tasks_left"] == held, (ex["status"], ex["message"])
    assert page.inner_text("[data-testid=execution-tasks-left]") == f"Tasks not delivered: {', '.join(held)}"
    print(f"ended {ex['status']} ({ex['message']}) at {time.monotonic() - t0:.0f} s")
    # brought home afterwards: the execution goes on for it, and its data is delivered at its depot
    _home(c, one)
    ex = _over(c, eid)
    assert ex["status"] == "done" and ex["progress"]["tasks_left"] == [], (ex["status"], ex["message"])
    assert set(held) <= set(ex["delivered_tasks"])
    print(f"{one} home, execution {ex['status']} at {time.monotonic() - t0:.0f} s")

    # 2. a part fails mid-plan (IMC Abort from another console): replan the others, bring it home
    c.import_mission(tmp_path, short_mission())
    again = c.plan(time_limit=20)
    _systems_ready(c)
    _dispatch(c, again["id"])
    page.wait_for_function("() => window.pierside.executionStatus === 'running'", polling=1000)
    eid = page.evaluate("window.pierside.executionId")
    two = next(v for v in ("noptilus-3", "noptilus-1") if v in {s["vehicle"] for s in again["steps"]})
    assert _until(lambda: _view(page, eid)["vehicles"][two]["action"] is not None, 120.0)
    imc = next(s["imc_id"] for s in page.evaluate("window.pierside.systems") if s["name"] == names[two])
    w = Watch(WATCH_PORT)
    try:
        w.abort(next(k for k, (_n, vid) in VEHICLES.items() if vid == two), imc)
    finally:
        w.close()
    page.wait_for_selector(f"[data-testid=attention-{two}]:has-text('failed its part')", timeout=60_000)
    print("the console says:", page.inner_text(f"[data-testid=attention-{two}]"))
    assert page.is_visible("[data-testid=attention-replan]") and page.is_visible("[data-testid=attention-stop-all]")
    page.click("[data-testid=attention-replan]")
    page.wait_for_selector("[data-testid=replan-dialog]", timeout=180_000)
    assert not page.is_checked(f"[data-testid=replan-take-{two}]")
    assert page.inner_text(f"[data-testid=replan-status-{two}]") == "its part failed"
    others = _confirm_replan(c)
    assert two not in {s["vehicle"] for s in page.evaluate("window.pierside.plan.steps")}
    _home(c, two)
    home_plan = _view(page, eid)["plans"][-1]
    assert home_plan["home"] and home_plan["vehicles"] == [two] and home_plan["plan_id"] != others
    page.wait_for_selector(f"[data-testid=system-plan-{names[two]}]:has-text('{home_plan['plan_id']}')",
                           timeout=60_000)
    ex = _over(c, eid)
    assert ex["status"] == "failed" and ex["message"].startswith(f"{two} ({names[two]}): "), ex["message"]
    assert ex["vehicles"][two]["status"] == "done", "followed home to the end of its way"
    print(f"part 2: {ex['status']} ({ex['message']}); the whole test {time.monotonic() - t0:.0f} s")
