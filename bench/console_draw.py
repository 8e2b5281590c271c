"""How fast the console draws large plans in Chromium (issue 12, "Scale": map and timeline in under 1 s).

Starts the real server (`python -m pierside.api` serving the built console from frontend/dist, on
127.0.0.1, a free port, a temporary data dir), stores the generated missions t500v20 and t1000v30
(bench/missions.py), plans each through the REST API with the fleet engine, then opens the
console in headless Debian Chromium (Playwright), logs in with the operator token and, as an
operator does, per round on a freshly loaded page:
  - "open mission": clicks the mission's Load button in Stored missions, until every task is on
    the map (its survey polygons and contact markers) and a frame has been painted;
  - "show plan": clicks the plan's "show" radio in the plan list, until the map's routes show that
    plan (the route layer's `data-route-plan` mark) and the timeline has its bars (`.vis-item`),
    and a frame has been painted;
  - "pan" and "zoom": drags the map and turns the mouse wheel over it with the plan shown, and
    records the longest frame (rAF to rAF) while doing so: the console's responsiveness;
  - "select": clicks a task's bar on the timeline, until the task is selected in the page.
Times are the page's own `performance.now()`, from just before the click (dispatched in the
page, so Playwright's round trips are not counted) to the second animation frame after the
drawing is complete (the first frame after it has then been painted).

    .venv/bin/python bench/console_draw.py                       # both missions, 3 rounds
    .venv/bin/python bench/console_draw.py --missions t500v20 --rounds 1 --out /tmp/console.md
    .venv/bin/python bench/console_draw.py --into docs/benchmarks.md   # (re)writes its section there

Needs frontend/dist (`make frontend`) and /usr/bin/chromium. Nothing but 127.0.0.1 is contacted;
the server is stopped by its id.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import missions as bench_missions  # noqa: E402
from local import LocalServer, write_section  # noqa: E402

DIST = ROOT / "frontend" / "dist"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
TOKEN = "console-bench-operator-token"
# name -> ((tasks, vehicles, seed), fleet time limit s): the scale rows of bench/run.py
MISSIONS: dict[str, tuple[tuple[int, int, int], float]] = {
    "t500v20": ((500, 20, 1), 10.0),
    "t1000v30": ((1000, 30, 1), 30.0),
}
TARGET_MS = 1000.0
SECTION = "## Console with large plans"

# In the page: click an element, then wait (one check per animation frame) until `done()` holds,
# then two more frames (the first has been painted when the second's callback runs).
MEASURE_JS = """async ([selector, doneSrc, arg]) => {
  const done = new Function('arg', doneSrc);
  const frame = () => new Promise((r) => requestAnimationFrame(() => r()));
  const el = document.querySelector(selector);
  if (!el) throw new Error('no ' + selector);
  const t0 = performance.now();
  el.click();
  const deadline = t0 + 60000;
  while (!done(arg)) {
    if (performance.now() > deadline) throw new Error('not drawn within 60 s: ' + doneSrc);
    await frame();
  }
  const drawn = performance.now();
  await frame();
  await frame();
  return { ms: performance.now() - t0, drawnMs: drawn - t0 };
}"""

TASKS_DRAWN = """
  if (window.pierside.missionId !== arg.mission) return false;
  const map = document.querySelector('[data-testid=map]').dataset;
  // a large mission's tasks are on a canvas (CANVAS_TASKS in frontend/src/map/drawing.ts): its mark
  if (map.taskRenderer === 'canvas') return map.tasksMission === arg.mission && +map.tasksDrawn === arg.tasks;
  const markers = document.querySelectorAll('[data-testid^=task-marker-]').length;
  const areas = document.querySelectorAll('path[data-testid^=task-area-]').length;
  return markers === arg.samples && areas === arg.tasks - arg.samples;
"""

PLAN_DRAWN = """
  if (window.pierside.planId !== arg.plan) return false;
  if (document.querySelector('[data-testid=map]').dataset.routesPlan !== arg.plan) return false;
  const tl = document.querySelector('#timeline');
  return tl.dataset.planId === arg.plan && tl.querySelectorAll('.vis-item').length > 0;
"""

FRAMES_JS = """() => {
  window.__frames = [];
  window.__framesOn = true;
  let last = performance.now();
  const tick = () => {
    const t = performance.now();
    window.__frames.push(t - last);
    last = t;
    if (window.__framesOn) requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
}"""


class Server(LocalServer):
    """The real server with the built console (bench/local.py), and the REST calls this bench makes."""

    def __init__(self, data: Path, dist: Path) -> None:
        super().__init__(data / "data", TOKEN, data / "server.log", {"PIERSIDE_FRONTEND_DIST": str(dist)},
                         timeout_s=180)
        self.base += "/"  # the page's URL; paths below are relative to it

    def call(self, method: str, path: str, body: Any = None, timeout: float = 300) -> Any:
        data = json.dumps(body).encode() if body is not None else None
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers={"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return json.loads(r.read())


def prepare(server: Server, name: str) -> dict[str, Any]:
    """Stores the mission and plans it with the fleet engine: ids and sizes for the page."""
    (n, v, seed), limit = MISSIONS[name]
    mission = bench_missions.generate(n, v, seed, name=f"bench-{name}")
    mid = server.call("POST", "api/missions", mission)["id"]
    for _ in range(3):
        # on a loaded machine the engine may find no plan in the limit: then it gets more time (the
        # plan is only the input here; bench/run.py measures the planning)
        t = time.perf_counter()
        plan = server.call("POST", f"api/missions/{mid}/plans", {"engine": "fleet", "time_limit_s": limit})
        wall = time.perf_counter() - t
        if plan.get("status") == "solved":
            break
        print(f"{name}: the fleet engine answered {plan.get('status')} in {limit:g} s: {plan.get('message')}",
              file=sys.stderr)
        limit *= 2
    else:
        raise SystemExit(f"{name}: no plan")
    samples = sum(1 for t in mission["tasks"] if t["type"] == "sample")
    return {"name": name, "mission": mid, "plan": plan["id"], "tasks": n, "vehicles": v, "samples": samples,
            "steps": len(plan["steps"]), "limit": limit, "plan_wall_s": wall, "makespan": plan["makespan_s"]}


def longest_frame(page, action) -> float:
    """The longest frame (ms) in the page while `action()` runs (and 300 ms after it)."""
    page.evaluate(FRAMES_JS)
    action()
    page.wait_for_timeout(300)
    frames = page.evaluate("() => { window.__framesOn = false; return window.__frames; }")
    return max(frames) if frames else float("nan")


def one_round(sync_api: Any, page: Any, base: str, m: dict[str, Any]) -> dict[str, float]:
    page.goto(base)
    page.wait_for_selector("[data-testid=cursor-coords]")
    page.wait_for_selector("[data-testid=readonly-badge]", state="hidden")
    page.wait_for_selector(f"[data-testid=mission-load-{m['mission']}]")
    arg = {"mission": m["mission"], "tasks": m["tasks"], "samples": m["samples"], "plan": m["plan"]}
    opened = page.evaluate(MEASURE_JS, [f"[data-testid=mission-load-{m['mission']}]", TASKS_DRAWN, arg])
    page.wait_for_selector(f"[data-testid=plan-show-{m['plan']}]")
    page.wait_for_timeout(300)  # let the plan list and the tasks panel settle
    shown = page.evaluate(MEASURE_JS, [f"[data-testid=plan-show-{m['plan']}]", PLAN_DRAWN, arg])
    page.wait_for_timeout(300)
    box = page.locator("[data-testid=map]").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2

    def pan() -> None:
        page.mouse.move(cx, cy)
        page.mouse.down()
        for i in range(1, 21):
            page.mouse.move(cx + 10 * i, cy + 5 * i)
        page.mouse.up()

    def zoom() -> None:
        page.mouse.move(cx, cy)
        for _ in range(3):
            page.mouse.wheel(0, -120)
            page.wait_for_timeout(80)
        for _ in range(3):
            page.mouse.wheel(0, 120)
            page.wait_for_timeout(80)

    pan_ms = longest_frame(page, pan)
    zoom_ms = longest_frame(page, zoom)
    # select a task from its bar on the timeline: the widest task bar in view
    found = page.evaluate(
        """() => {
          const tl = document.querySelector('#timeline').getBoundingClientRect();
          const bars = [...document.querySelectorAll('#timeline .vis-item.act-sample, #timeline .vis-item.act-survey')]
            .map((e) => [e, e.getBoundingClientRect()])
            .filter(([, r]) => r.top >= tl.top + 30 && r.bottom <= Math.min(tl.bottom, innerHeight) && r.left >= tl.left && r.right <= tl.right);
          bars.sort((a, b) => b[1].width - a[1].width);
          if (!bars.length) return null;
          const [el, r] = bars[0];
          // the click's time starts at the pointer going down, not at Playwright's steps before it
          document.addEventListener('pointerdown', () => { window.__t0 = performance.now(); }, { capture: true, once: true });
          return { task: el.textContent.trim(), x: r.left + r.width / 2, y: r.top + r.height / 2 };
        }""")
    select_ms = float("nan")
    if found:
        page.mouse.click(found["x"], found["y"])
        with contextlib.suppress(sync_api.TimeoutError):
            page.wait_for_function("(id) => window.pierside.selected === id", arg=found["task"], timeout=10_000)
            select_ms = page.evaluate("""async () => {
              await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
              return performance.now() - window.__t0;
            }""")
    return {"open": opened["ms"], "show": shown["ms"], "show_drawn": shown["drawnMs"], "pan": pan_ms,
            "zoom": zoom_ms, "select": select_ms,
            "route_shapes": float(page.evaluate("() => +document.querySelector('[data-testid=map]').dataset.routeShapes")),
            "bars": float(page.evaluate("() => document.querySelectorAll('#timeline .vis-item').length"))}


def fmt_ms(xs: list[float]) -> str:
    xs = [x for x in xs if x == x]  # no NaN
    if not xs:
        return "-"
    return f"{statistics.median(xs):.0f} / {max(xs):.0f}"


def table(results: list[tuple[dict[str, Any], list[dict[str, float]]]]) -> list[str]:
    lines = ["| mission | plan steps | route shapes | timeline bars | open mission (ms) | show plan (ms) | "
             "longest frame, pan (ms) | longest frame, zoom (ms) | select from timeline (ms) | target < 1 s |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for m, rounds in results:
        show = [r["show"] for r in rounds]
        opened = [r["open"] for r in rounds]
        met = max(show + opened) < TARGET_MS
        lines.append(f"| {m['name']} ({m['tasks']} tasks, {m['vehicles']} vehicles) | {m['steps']} | "
                     f"{rounds[-1]['route_shapes']:.0f} | {rounds[-1]['bars']:.0f} | {fmt_ms(opened)} | "
                     f"{fmt_ms(show)} | {fmt_ms([r['pan'] for r in rounds])} | "
                     f"{fmt_ms([r['zoom'] for r in rounds])} | {fmt_ms([r['select'] for r in rounds])} | "
                     f"{'met' if met else 'MISSED'} |")
    return lines


def preface(rounds: int, load: str) -> list[str]:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             cwd=ROOT).stdout.strip()
    except OSError:
        rev = "?"
    return [
        f"Measured {time.strftime('%Y-%m-%d %H:%M')} at commit {rev} by `make bench-console` "
        f"(`bench/console_draw.py`), {rounds} rounds per mission, headless Debian Chromium (software "
        "rendering, `--disable-gpu`), a 1440 x 900 window. Figures are median / max over the rounds, in "
        "the page's own `performance.now()`: from the operator's click (Load in Stored missions; the "
        "plan's \"show\" radio) to the second animation frame after the map and the timeline have it "
        "(every task on the map; the routes of that plan and the timeline's bars), so the frame that shows "
        "it has been painted. \"Longest frame\" is the longest rAF-to-rAF interval while dragging the map "
        "20 steps / turning the wheel 3 notches in and out with the plan shown; \"select\" is a click on a "
        "task's bar in the timeline until the task is selected and painted. Plans are the fleet engine's, "
        f"through the REST API (10 s for 500 tasks, 30 s for 1,000). Load (`uptime`) at the start: {load}. "
        "The machine is shared (2 cores): figures are indicative.",
    ]


# kept by hand: what the figures meant when the console was first measured (issue 12)
FINDINGS = [
    "What made it slow, found with Chromium CPU profiles and traces over CDP (issue 12). Before the changes "
    "(commit 36471c8, the same benchmark, 2 rounds, load average 4-17), t500v20 took 1.25-1.32 s to open "
    "and 3.9-7.8 s to show its plan. Most of that was not drawing: loading a mission asked the server for "
    "every survey area's coverage estimate at once (207 requests on t500v20, ~400 on t1000v30), and the "
    "plan's own GET waited behind them in the browser's six connections. Estimates now go two at a time. "
    "Then the drawing: vis-timeline draws a bar added inside its window at once, with a forced layout per "
    "bar, so the timeline now adds the bars with its window parked before the plan and then fits it (one "
    "batched draw); the task list re-rendered all its rows on every new plan and looked rows up by selector "
    "for each coverage answer (now only when the plan's diagnosis changes a flag, and by id); a selection "
    "restyled every task area (now only those whose look changes); rows out of view skip layout "
    "(`content-visibility`); a plan of more than 400 steps draws its routes on a canvas instead of one SVG "
    "path per step (`CANVAS_STEPS` in frontend/src/map/routes.ts; smaller plans keep their SVG classes).",
    "Then, for t1000v30 (from commit 3934710, a second round of profiling: Chromium CPU profiles and the "
    "renderer main thread's CPU time from a trace, as wall times on the shared machine moved 2x with its "
    "load): showing the plan was mostly vis-timeline measuring its bars, each vehicle row a forced layout "
    "of the whole page, and the page held 1,000 task rows (some 40 elements each, with the payload menu) "
    "and 600 four-element contact markers that every such layout paid for. The changes: a plan of more "
    "than 400 steps gets a compact timeline (`COMPACT_STEPS`, frontend/src/lib/timelinebars.ts: a move is "
    "the grey lead-in of the task bar after it, a vehicle's back-to-back communicate steps one bar), 3,030 "
    "steps are 1,060 bars and 208 in view instead of 594; a mission of more than 200 tasks builds a task "
    "row's controls when it comes near the view (`LAZY_ROWS`, frontend/src/panels/tasks.ts) and draws its "
    "areas and contacts on a canvas (`CANVAS_TASKS`, frontend/src/map/drawing.ts; the map marks "
    "`data-tasks-drawn`, which this benchmark waits for); a large plan's routes draw one ring where a vehicle "
    "communicates at the same spot again (3,030 route shapes are 2,060); showing a plan holds the coverage "
    "estimates still coming in for the mission (two at a time, hundreds of them) until the plan is painted "
    "(`whileHeld` in frontend/src/coverage.ts: show plan median 1,021 ms with, 1,218 ms without, 3 rounds "
    "each twice interleaved, load average 4.7-6.3). Renderer main-thread CPU on t1000v30, before / "
    "after (1-2 rounds each, load average 5-9): open mission 670-720 / 180-185 ms, show plan 1,030-1,090 / "
    "545-550 ms (before the ring folding). Wall times, the same harness, before and after runs interleaved "
    "(2 rounds each, twice, with tracing on, load average 5-7): open mission 837-1,440 / 394-520 ms, show "
    "plan 1,372-2,249 / 926-1,413 ms. Smaller missions and plans keep their SVG elements, test ids and one "
    "bar a step. The table's last column counts any round of 1 s or more. The same code measured a few "
    "minutes before the table's run (10:47, load average 5.4-6.8, 3 rounds) gave t1000v30 open 765 / 1,407 "
    "ms and show 2,314 / 2,532 ms, t500v20 show 1,854 / 2,227 ms: on this shared machine the load of the "
    "moment decides whether a run meets the 1 s.",
    "What is left: showing a large plan is still about half vis-timeline (its bars in view and the time "
    "axis, each a forced layout) and a tenth building the 2,060 route shapes for the canvas; grouping a "
    "vehicle's consecutive steps further when zoomed out, or one canvas for the Gantt, would be next.",
]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", default=",".join(MISSIONS), help="comma-separated: " + ", ".join(MISSIONS))
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", help="write the markdown table here")
    ap.add_argument("--into", help="(re)write the section '" + SECTION + "' of this markdown file")
    ap.add_argument("--dist", type=Path, default=DIST, help="the built console to serve (default frontend/dist)")
    ap.add_argument("--strict", action="store_true", help="exit 1 when a draw takes 1 s or more")
    args = ap.parse_args(argv)
    if not (args.dist / "index.html").exists():
        raise SystemExit("frontend/dist is missing: make frontend")
    names = [n.strip() for n in args.missions.split(",") if n.strip()]
    load = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    from playwright import sync_api

    results: list[tuple[dict[str, Any], list[dict[str, float]]]] = []
    with tempfile.TemporaryDirectory(prefix="pierside-console-bench-") as tmp:
        server = Server(Path(tmp), args.dist)
        try:
            prepared = []
            for name in names:
                m = prepare(server, name)
                print(f"{name}: planned in {m['plan_wall_s']:.1f} s, {m['steps']} steps, makespan "
                      f"{m['makespan']:.0f} s", flush=True)
                prepared.append(m)
            with sync_api.sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
                try:
                    ctx = browser.new_context(viewport={"width": 1440, "height": 900})
                    page = ctx.new_page()
                    page.set_default_timeout(60_000)
                    errors: list[str] = []
                    page.on("pageerror", lambda e: errors.append(str(e)))
                    page.goto(server.base)
                    page.fill("[data-testid=login-token]", TOKEN)
                    page.click("[data-testid=login-button]")
                    page.wait_for_selector("[data-testid=readonly-badge]", state="hidden")
                    for m in prepared:
                        rounds = []
                        for i in range(args.rounds):
                            r = one_round(sync_api, page, server.base, m)
                            print(f"  {m['name']} round {i + 1}: open {r['open']:.0f} ms, show {r['show']:.0f} ms "
                                  f"(drawn {r['show_drawn']:.0f}), pan frame {r['pan']:.0f} ms, zoom frame "
                                  f"{r['zoom']:.0f} ms, select {r['select']:.0f} ms", flush=True)
                            rounds.append(r)
                        results.append((m, rounds))
                    if errors:
                        print("the page raised: " + "; ".join(errors[:5]), file=sys.stderr)
                    ctx.close()
                finally:
                    browser.close()
        finally:
            server.stop()
    body = [*preface(args.rounds, load), "", *table(results), *[x for f in FINDINGS for x in ("", f)]]
    text = "\n".join(body) + "\n"
    print()
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    if args.into:
        write_section(Path(args.into), SECTION, body)
    missed = any(max(r["show"], r["open"]) >= TARGET_MS for _, rs in results for r in rs)
    return 1 if args.strict and missed else 0


if __name__ == "__main__":
    raise SystemExit(main())
