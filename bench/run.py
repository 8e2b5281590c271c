"""Benchmark: LPG-TD vs the fleet engine vs the OR-Tools and PyVRP routing peers, on the same missions.

Every engine plans the same generated missions (bench/missions.py) with the same time limit,
one after another in this one process, through `pierside.core.planner.plan_mission`, so every
number is of a decoded, re-timed plan that passed the product's rule checker; each plan is
then checked again by the contract's independent `check_plan.py`.

    .venv/bin/python bench/run.py --quick                  # 3 missions, 10 s, no exact optima, no scale
    .venv/bin/python bench/run.py --out docs/benchmarks.md   # the whole suite
    .venv/bin/python bench/run.py --missions t20v3-s1 --engines fleet,ortools --time-limit 5

Columns: time to the first valid plan (as the engine reports it), the final makespan, the lower
bound (the fleet engine's bound module, given `--bound-s` seconds per mission), the gap to it,
the ratio to LPG-TD's makespan on the same mission, whether the contract's checker passes the
plan, and the wall time of the whole planning call. LPG-TD cannot take missions with 255 or more
PDDL objects (its build crashes); that shows as "error/crash".
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "backend"))

import missions as bench_missions  # noqa: E402
from exact import exact_makespan  # noqa: E402

from pierside.core.engines.fleet.bound import lower_bound  # noqa: E402
from pierside.core.engines.fleet.model import FleetModel  # noqa: E402
from pierside.core.instance import compile_mission  # noqa: E402
from pierside.core.pddl_problem import encode  # noqa: E402
from pierside.core.planner import plan_mission  # noqa: E402
from pierside.models.mission import Mission  # noqa: E402

ENGINES = ("lpg", "fleet", "ortools", "pyvrp")
# scale: (tasks, vehicles, seed) -> time limits to run the fleet engine with, each in a fresh process
SCALE = {"t500v20": ((500, 20, 1), (1.0, 10.0)), "t1000v30": ((1000, 30, 1), (10.0, 30.0))}


def contract_checker() -> Any:
    """The contract's `check(mission, plan)`, loaded from the shared contract directory."""
    candidates = [os.environ.get("PIERSIDE_CONTRACT_DIR", ""), str(ROOT.parent / "shared" / "contract"),
                  str(ROOT / "contract"), str(ROOT / "docs" / "contract")]
    for d in candidates:
        path = Path(d) / "check_plan.py"
        if d and path.is_file():
            spec = importlib.util.spec_from_file_location("contract_check_plan", path)
            assert spec is not None and spec.loader is not None
            mod = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(mod)
            return mod.check
    return None


def run_one(name: str, mission: dict[str, Any], engine: str, limit: float, check: Any) -> dict[str, Any]:
    t = time.perf_counter()
    out = plan_mission(Mission.model_validate(mission), engine=engine, time_limit_s=limit, diagnose=False)
    wall = time.perf_counter() - t
    doc = out.plan.model_dump(by_alias=True, mode="json")
    row: dict[str, Any] = {
        "mission": name, "engine": engine, "status": doc["status"], "makespan": doc.get("makespan_s"),
        "first": doc.get("first_plan_s"), "wall": wall, "message": doc.get("message"),
        "improvements": doc.get("improvements") or [],
    }
    if doc["status"] == "solved":
        if check is not None:
            errs, _ = check(mission, doc)
            row["valid"] = "yes" if not errs else f"NO ({len(errs)}: {errs[0]})"
        else:
            row["valid"] = "yes (product checker)" if (doc.get("check") or {}).get("valid") else "NO"
    else:
        row["valid"] = "-"
    return row


def fmt(x: float | None, spec: str = ".1f") -> str:
    return "-" if x is None else format(x, spec)


def table(rows: list[dict[str, Any]], bounds: dict[str, float], sizes: dict[str, str],
          optima: dict[str, dict[str, Any]] | None = None) -> str:
    optima = optima or {}
    lpg = {r["mission"]: r["makespan"] for r in rows if r["engine"] == "lpg" and r["status"] == "solved"}
    lines = [
        "| mission | size | engine | status | first plan (s) | makespan (s) | lower bound (s) | makespan / bound "
        "| optimum (s) | makespan / optimum | ratio to LPG-TD | valid (check_plan.py) | wall (s) |",
        "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---|---:|",
    ]
    for r in rows:
        lb = bounds.get(r["mission"])
        ms = r["makespan"] if r["status"] == "solved" else None
        gap = None if ms is None or not lb else ms / lb
        ex = optima.get(r["mission"]) or {}
        opt = ex.get("makespan_s") if ex.get("status") == "OPTIMAL" else None
        ratio = None if ms is None or r["mission"] not in lpg else ms / lpg[r["mission"]]
        status = r["status"]
        if r["engine"] == "lpg" and status == "error":
            status = "error/crash"
        lines.append(
            f"| {r['mission']} | {sizes[r['mission']]} | {r['engine']} | {status} | {fmt(r['first'], '.3f')} | "
            f"{fmt(ms)} | {fmt(lb)} | {fmt(gap, '.3f')} | {fmt(opt)} | "
            f"{fmt(None if ms is None or opt is None else ms / opt, '.3f')} | "
            f"{fmt(ratio, '.3f')} | {r['valid']} | {r['wall']:.1f} |"
        )
    return "\n".join(lines)


def targets(rows: list[dict[str, Any]], limit: float, bounds: dict[str, float]) -> list[str]:
    by = {(r["mission"], r["engine"]): r for r in rows}
    ms = list(dict.fromkeys(r["mission"] for r in rows))
    out = []

    def solved(m: str, e: str) -> dict[str, Any] | None:
        r = by.get((m, e))
        return r if r and r["status"] == "solved" and str(r["valid"]).startswith("yes") else None

    small = [m for m in ms if m.startswith("t20v3")]
    for m in small:
        f = solved(m, "fleet")
        if f:
            out.append(f"- {m}: fleet's first valid plan after {f['first']:.3f} s (target < 0.2 s): "
                       f"{'met' if f['first'] is not None and f['first'] < 0.2 else 'MISSED'}")
        lp = solved(m, "lpg")
        if f and lp:
            ratio = f["makespan"] / lp["makespan"]
            out.append(f"- {m}: fleet / LPG-TD makespan = {ratio:.3f} with {limit:g} s each (target <= 0.35): "
                       f"{'met' if ratio <= 0.35 else 'MISSED'}")
    for m in ms:
        for peer, label in (("ortools", "OR-Tools"), ("pyvrp", "PyVRP")):
            f, o = solved(m, "fleet"), solved(m, peer)
            if f and o:
                ok = f["makespan"] <= o["makespan"] + 1e-6
                out.append(f"- {m}: fleet {f['makespan']:.1f} s vs {label} {o['makespan']:.1f} s: "
                           f"{'fleet equal or better' if ok else label.upper() + ' BETTER'}")
            elif f and not o and (m, peer) in by:
                out.append(f"- {m}: fleet {f['makespan']:.1f} s, {label}: {by[(m, peer)]['status']}")
    for m in ms:
        f, lb = solved(m, "fleet"), bounds.get(m)
        if f and lb:
            r = f["makespan"] / lb
            out.append(f"- {m}: fleet makespan / lower bound = {r:.3f} (target <= 1.25): {'met' if r <= 1.25 else 'MISSED'}")
    for m in ms:
        if m.startswith("t200"):
            f = solved(m, "fleet")
            out.append(f"- {m}: fleet valid plan within {limit:g} s: {'met' if f else 'MISSED'}")
    return out


def scale_one(n_tasks: int, n_vehicles: int, seed: int, limit: float) -> dict[str, Any]:
    """Plan one large generated mission with the fleet engine in this (fresh) process: JSON-able figures."""
    mission = bench_missions.generate(n_tasks, n_vehicles, seed)
    t = time.perf_counter()
    out = plan_mission(Mission.model_validate(mission), engine="fleet", time_limit_s=limit, diagnose=False)
    wall = time.perf_counter() - t
    doc = out.plan.model_dump(by_alias=True, mode="json")
    check = contract_checker()
    valid = "-"
    if doc["status"] == "solved":
        valid = "yes" if check is None or not check(mission, doc)[0] else "NO"
    return {"status": doc["status"], "makespan": doc.get("makespan_s"), "first": doc.get("first_plan_s"),
            "bound": doc.get("lower_bound_s"), "bound_status": doc.get("bound_status"), "wall": wall, "valid": valid,
            "timings": doc.get("timings_s"), "max_rss_mb": peak_rss_mb()}


def peak_rss_mb() -> float:
    """This process's peak resident memory. VmHWM (of this process's own memory map), not
    getrusage's ru_maxrss: on Linux that survives exec, so a scale row's fresh process spawned by a
    bench that had grown to 676 MB reported 676 MB whatever it used itself."""
    import resource

    status = Path("/proc/self/status")
    if status.exists():
        for line in status.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def scale_rows() -> list[str]:
    import subprocess as sp

    # "first plan" is the engine's own clock (first_plan_s); "after the request" adds what came
    # before the engine started (compile, pre-diagnosis, starting the bound: the fleet model)
    lines = ["| mission | time limit (s) | status | first plan (s) | first plan after the request (s) | makespan (s) "
             "| lower bound (s) | bound | valid | wall (s) | peak memory (MB) | compile / engine / check (s) |",
             "|---|---:|---|---:|---:|---:|---:|---|---|---:|---:|---|"]
    for name, ((n, v, seed), limits) in SCALE.items():
        for limit in limits:
            code = (f"import json, sys; sys.path.insert(0, {str(HERE)!r}); import run; "
                    f"print(json.dumps(run.scale_one({n}, {v}, {seed}, {limit})))")
            res = sp.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=limit + 600)
            try:
                r = json.loads(res.stdout.strip().splitlines()[-1])
            except (IndexError, json.JSONDecodeError):
                lines.append(f"| {name} | {limit:g} | crashed: {res.stderr.strip()[-120:]} | | | | | | | | | |")
                continue
            tm = r.get("timings") or {}
            before = tm.get("compile_s", 0.0) + tm.get("bound_start_s", 0.0)
            lines.append(f"| {name} | {limit:g} | {r['status']} | {fmt(r['first'], '.2f')} | "
                         f"{fmt(None if r['first'] is None else before + r['first'], '.2f')} | {fmt(r['makespan'])} | "
                         f"{fmt(r['bound'])} | {r['bound_status']} | {r['valid']} | {r['wall']:.1f} | "
                         f"{r['max_rss_mb']:.0f} | {tm.get('compile_s', 0):.1f} / {tm.get('engine_s', 0):.1f} / "
                         f"{tm.get('check_s', 0):.1f} |")
            print(lines[-1], flush=True)
    return lines


def preface(args: argparse.Namespace) -> list[str]:
    import platform
    import subprocess as sp

    cpu = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")), platform.processor()) if Path("/proc/cpuinfo").exists() else ""
    try:
        rev = sp.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()
    except OSError:
        rev = "?"
    return [
        f"Measured {time.strftime('%Y-%m-%d')} at commit {rev} on {os.cpu_count()} cores ({cpu}), Python "
        f"{platform.python_version()}, by `make bench` (`bench/run.py`). The engines run one after another in "
        "one process, on the same generated missions (`bench/missions.py`: a 2 km square off Leixões, "
        "heterogeneous LAUVs at a pier, survey rectangles and contacts; `-tight` variants have batteries "
        "just large enough), each with the same time limit, each through `plan_mission`, so every number is "
        "of a decoded, re-timed plan that passed the product's rule checker, then checked again by the "
        "contract's `check_plan.py`. The lower bound is the fleet engine's (`fleet/bound.py`: the best of "
        "the single-task round trip, exact routes of the tasks only one vehicle can do, and a CP-SAT "
        "assignment relaxation with per-vehicle travel (out-and-back to each task, edge forms, pairs of "
        "far-apart tasks) and the fleet's shared travel (a Held-Karp style Lagrangian bound on exactly k "
        "routes), solved by CP-SAT (optimisation, then probes on the makespan), with DUNE's forced PopUps, "
        "and between the two a covering LP by column generation, `fleet/cover.py`), "
        f"given {args.bound_s:g} s per mission. Optima are CP-SAT's on the fleet "
        f"engine's routing model (`bench/exact.py`, {args.exact_s:g} s, shown only when proven). LPG-TD's "
        "build crashes on 255 or more PDDL objects: `error/crash` rows. "
        f"Load average (1 min) when the run started: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores "
        "(the machine is shared with other work: times are indicative, makespans are what the engines returned).",
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help=f"only {', '.join(bench_missions.QUICK)}")
    ap.add_argument("--missions", help="comma-separated mission names from bench/missions.py SUITE")
    ap.add_argument("--engines", default=",".join(ENGINES))
    ap.add_argument("--time-limit", type=float, default=10.0)
    ap.add_argument("--bound-s", type=float, default=30.0,
                    help="seconds for the lower bound, per mission")
    ap.add_argument("--exact-s", type=float, default=30.0,
                    help="seconds for CP-SAT's exact optimum on the calibration missions and 20-task ones (0: none)")
    ap.add_argument("--no-scale", action="store_true", help="skip the 500- and 1,000-task runs")
    ap.add_argument("--out", help="write the results as markdown here")
    ap.add_argument("--json", help="write the raw rows as JSON here")
    args = ap.parse_args(argv)

    if args.quick:
        args.exact_s, args.no_scale = 0.0, True
    names = (args.missions.split(",") if args.missions else
             list(bench_missions.QUICK) if args.quick else
             [*bench_missions.CALIBRATION, *bench_missions.SUITE])
    engines = [e.strip() for e in args.engines.split(",") if e.strip()]
    check = contract_checker()
    if check is None:
        print("warning: the contract's check_plan.py was not found; using the product's checker", file=sys.stderr)
    suite = bench_missions.suite(names)
    head = preface(args)  # now: the commit and the load average when the run starts
    # warm up imports and caches so the first engine is not charged for them
    plan_mission(Mission.model_validate(bench_missions.generate(3, 2, 99)), engine="fleet", time_limit_s=0.2,
                 diagnose=False)
    rows, bounds, sizes, optima = [], {}, {}, {}
    for name in names:
        mission = suite[name]
        inst = compile_mission(Mission.model_validate(mission))
        n_obj = encode(inst).object_count
        sizes[name] = f"{len(inst.tasks)}t/{len(inst.active_vehicles)}v/{n_obj}obj"
        model = FleetModel.from_instance(inst)
        bounds[name] = lower_bound(model, args.bound_s, dune=True)  # of decoded plans: with DUNE's forced PopUps
        if args.exact_s > 0 and len(inst.tasks) <= 20:
            optima[name] = exact_makespan(model, args.exact_s)
        print(f"{name}: {sizes[name]}, lower bound {bounds[name]:.1f} s"
              + (f", exact {optima[name]}" if name in optima else ""), flush=True)
        for eng in engines:
            row = run_one(name, mission, eng, args.time_limit, check)
            rows.append(row)
            print(f"  {eng:8s} {row['status']:10s} makespan {fmt(row['makespan']):>9s}  first {fmt(row['first'], '.3f'):>7s} s"
                  f"  valid {row['valid']}  wall {row['wall']:.1f} s"
                  + (f"  ({row['message'][:90]})" if row["message"] and row["status"] != "solved" else ""),
                  flush=True)
    scale = [] if args.no_scale else ["## Scale (fleet engine, each run in a fresh process)", "", *scale_rows(), ""]
    md = [f"# Pierside planning benchmark ({args.time_limit:g} s per engine and mission)", "",
          *head, "", table(rows, bounds, sizes, optima), "", *scale,
          "## Targets", "", *targets(rows, args.time_limit, bounds), ""]
    notes = HERE / "NOTES.md"  # how it was measured, what lost and why: kept by hand, appended as it is
    if notes.exists() and not args.quick:
        md += ["", notes.read_text()]
    text = "\n".join(md)
    print()
    print(text)
    if args.out:
        Path(args.out).write_text(text)
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "bounds": bounds, "sizes": sizes}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
