"""The chart's cost: the sea graph's time and memory, and plans with 20 keep-out areas and the
13,137 APDL soundings (bench/chart_missions.py), each row in a fresh process.

    .venv/bin/python bench/chart_bench.py --into docs/benchmarks.md   # (re)writes its section there

Per mission: the chart (Delaunay triangulation, shallow region at the vehicles' depth), the sea
graph (corners and their shortest paths) and the ways between every two of the mission's places,
timed inside `compile_mission`'s parts; the process's peak memory (VmHWM) after compiling; then
the fleet engine's plan at the row's time limit, the answer's wall time, and the contract's
checker on it; and the same tasks without the chart, for the price of going round.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "backend"))

SECTION = "## The chart: keep-out areas and soundings"
# name -> (tasks, vehicles, seed, time limit)
ROWS = {"t200v10-chart": (200, 10, 1, 10.0), "t1000v30-chart": (1000, 30, 1, 30.0)}


def one(n: int, v: int, seed: int, limit: float) -> dict[str, Any]:
    """In this (fresh) process: the chart's parts timed, then the plan."""
    import chart_missions
    from run import contract_checker, peak_rss_mb

    from pierside.core.chart import Chart
    from pierside.core.geo import LocalFrame
    from pierside.core.instance import compile_mission
    from pierside.core.planner import plan_mission
    from pierside.models.mission import Mission

    doc = chart_missions.charted(n, v, seed)
    mission = Mission.model_validate(doc)
    frame = LocalFrame.around(x.depot for x in mission.vehicles)
    t = time.perf_counter()
    chart = Chart.of(mission, frame)
    chart.shallow(chart_missions.MIN_DEPTH_M)
    t_chart = time.perf_counter() - t
    t = time.perf_counter()
    chart.graph(chart_missions.MIN_DEPTH_M, mission.settings.keep_out_margin_m).in_margin([[0.0, 0.0]])
    t_graph = time.perf_counter() - t
    rss0 = peak_rss_mb()
    t = time.perf_counter()
    inst = compile_mission(mission)
    t_compile = time.perf_counter() - t
    rss = peak_rss_mb()
    corners = [len(r.graph.corners) for r in inst.sea.routes] if inst.sea else []
    t = time.perf_counter()
    out = plan_mission(mission, engine="fleet", time_limit_s=limit, diagnose=False).plan
    wall = time.perf_counter() - t
    plan = out.model_dump(by_alias=True, mode="json")
    check = contract_checker()
    valid = "-" if plan["status"] != "solved" else ("yes" if check is None or not check(doc, plan)[0] else "NO")
    plain = {**doc, "keep_out": None, "depth": None}
    straight = plan_mission(Mission.model_validate(plain), engine="fleet", time_limit_s=limit, diagnose=False).plan
    return {"tasks": len(doc["tasks"]), "zones": len(doc["keep_out"]), "soundings": len(doc["depth"]["soundings"]),
            "places": len(inst.locations), "corners": corners, "t_chart": t_chart, "t_graph": t_graph,
            "t_compile": t_compile, "rss_before": rss0, "rss": rss, "status": plan["status"],
            "makespan": plan.get("makespan_s"), "wall": wall, "valid": valid, "limit": limit,
            "timings": plan.get("timings_s"), "straight": straight.makespan_s,
            "bent": sum(1 for s in plan["steps"] if s["action"] == "move" and len(s["path"] or []) > 2),
            "moves": sum(1 for s in plan["steps"] if s["action"] == "move")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--into", help=f"(re)write the section '{SECTION}' of this markdown file")
    args = ap.parse_args(argv)
    from local import write_section

    lines = ["| mission | keep-out areas / soundings | places | corners | chart (s) | sea graph (s) | compile with "
             "the ways (s) | peak memory (MB) | limit (s) | status | answered after (s) | makespan (s) | without "
             "the chart (s) | moves that bend | valid |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---|"]
    for name, (n, v, seed, limit) in ROWS.items():
        code = (f"import json, sys; sys.path.insert(0, {str(HERE)!r}); import chart_bench; "
                f"print(json.dumps(chart_bench.one({n}, {v}, {seed}, {limit})))")
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=900)
        try:
            r = json.loads(res.stdout.strip().splitlines()[-1])
        except (IndexError, json.JSONDecodeError):
            lines.append(f"| {name} | crashed: {res.stderr.strip()[-160:]} |" + " |" * 13)
            print(lines[-1], flush=True)
            continue
        lines.append(
            f"| {name} | {r['zones']} / {r['soundings']:,} | {r['places']} | {'/'.join(map(str, r['corners']))} | "
            f"{r['t_chart']:.2f} | {r['t_graph']:.2f} | {r['t_compile']:.2f} | {r['rss']:.0f} | {r['limit']:g} | "
            f"{r['status']} | {r['wall']:.2f} | {r['makespan'] or 0:.1f} | {r['straight'] or 0:.1f} | "
            f"{r['bent']} of {r['moves']} | {r['valid']} |")
        print(lines[-1], flush=True)
    body = [
        f"Measured {time.strftime('%Y-%m-%d %H:%M')} on this 2-core machine by `bench/chart_bench.py` (part of "
        "`make bench`), each row in a fresh process: the generated Leixões missions of bench/missions.py with 20 "
        "keep-out areas placed between the tasks and DUNE's 13,137 APDL soundings, every vehicle needing 2 m of water "
        "(bench/chart_missions.py). *chart*: the Delaunay triangulation and the shallow region; *sea graph*: its "
        "corners and their shortest paths; *compile with the ways*: the whole `compile_mission` (coverage paths cut "
        "to the workable water, the ways between every two places); *peak memory*: the process's VmHWM after "
        "compiling; *answered after*: the fleet engine's whole planning call (limit + 0.5 s is the promise); "
        "*without the chart*: the same tasks planned straight, for the price of going round; *valid*: the contract's "
        "check_plan.py.", "", *lines]
    if args.into:
        write_section(Path(args.into), SECTION, body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
