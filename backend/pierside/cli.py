"""`pierside`: plan, check and export missions from scripts; serve the console.

    pierside plan MISSION.json [--engine lpg] [--time-limit S] [-o PLAN.json] [--pddl DIR]
    pierside check MISSION.json PLAN.json
    pierside engines
    pierside imc PLAN.json MISSION.json VEHICLE -o OUT.imc
    pierside split MISSION.json --max-survey-s 1800 -o SPLIT.json
    pierside serve
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

from pydantic import ValidationError

from .models.mission import Mission
from .models.plan import PlanDocument


def _load_mission(path: str) -> Mission:
    try:
        return Mission.model_validate_json(Path(path).read_bytes())
    except FileNotFoundError:
        raise SystemExit(f"pierside: no such file: {path}") from None
    except ValidationError as e:
        lines = [f"  {'.'.join(str(x) for x in err['loc'])}: {err['msg']}" for err in e.errors()]
        raise SystemExit(f"pierside: {path} is not a valid mission:\n" + "\n".join(lines)) from None


def summary(plan: PlanDocument, mission: Mission) -> str:
    out = [f"plan {plan.id}: {plan.status} by {plan.engine} in {plan.solve_time_s:.2f} s"]
    if plan.message:
        out.append(f"  {plan.message}")
    if plan.status == "solved":
        ms = plan.makespan_s or 0.0
        bound = f", lower bound {plan.lower_bound_s:.0f} s" if plan.lower_bound_s else ""
        out.append(f"  makespan {ms:.0f} s ({ms / 3600:.2f} h){bound}")
        per: dict[str, list] = defaultdict(list)
        for s in plan.steps:
            per[s.vehicle].append(s)
        out.append(f"  {'vehicle':<16}{'tasks':>6}{'end s':>10}{'dist km':>9}{'energy Wh':>11}{'left Wh':>9}")
        for v in mission.vehicles:
            steps = per.get(v.id, [])
            tasks = sorted({s.task for s in steps if s.action in ("survey", "sample") and s.task})
            end = max((s.end_s for s in steps), default=0.0)
            dist = sum(s.duration_s * v.speed_mps for s in steps if s.action in ("move", "survey")) / 1000
            wh = sum(s.energy_wh for s in steps)
            out.append(f"  {v.id:<16}{len(tasks):>6}{end:>10.0f}{dist:>9.2f}{wh:>11.1f}{v.battery_wh - wh:>9.1f}")
            if tasks:
                out.append(f"    {' '.join(tasks)}")
    if plan.diagnosis:
        out.append(f"  diagnosis: {plan.diagnosis.summary}")
        for r in plan.diagnosis.relaxations:
            out.append(f"    - {r.message}{' (checked)' if r.verified else ''}")
    return "\n".join(out)


# kept back from the time limit for writing the plan file and the summary after planning
CLI_OUTPUT_RESERVE_S = 0.2


def cmd_plan(a: argparse.Namespace) -> int:
    from .core.deadline import Deadline, process_age_s
    from .core.planner import plan_mission, progress_printer

    # the operator's limit counts from when they pressed enter: the interpreter's start-up and
    # the imports (0.3-1 s on a loaded machine) come out of it
    age = process_age_s()
    started = time.monotonic() - age
    due = Deadline.after(a.time_limit - CLI_OUTPUT_RESERVE_S, started)
    mission = _load_mission(a.mission)
    out = plan_mission(mission, engine=a.engine, time_limit_s=a.time_limit, mission_id=Path(a.mission).stem,
                       on_progress=progress_printer("  improved: ") if a.verbose else None, deadline=due)
    # the process's start-up (interpreter, imports) before planning began: part of the limit too
    out.plan.timings_s["cli_startup_s"] = round(age, 3)
    doc = out.plan.model_dump(mode="json", by_alias=True)
    if a.output:
        Path(a.output).write_text(json.dumps(doc, indent=1) + "\n")
    if a.pddl:
        from .core.pddl_plan import pddl_texts

        d = Path(a.pddl)
        d.mkdir(parents=True, exist_ok=True)
        for k, v in {**pddl_texts(mission, out.plan), **out.pddl}.items():
            (d / f"{k}.pddl").write_text(v)
    print(summary(out.plan, mission), flush=True)
    # the answer is out: leave without tearing the interpreter down (a CP-SAT bound thread told to
    # stop may still be unwinding, and finalising numpy/OR-Tools costs time the operator waits for)
    sys.stderr.flush()
    os._exit(0 if out.plan.status == "solved" else 2)


def cmd_check(a: argparse.Namespace) -> int:
    from .core.checker import check_plan

    mission = _load_mission(a.mission)
    plan = PlanDocument.model_validate_json(Path(a.plan).read_bytes())
    report = check_plan(mission, plan)
    for p in report.problems:
        print(p)
    print("valid" if report.valid else f"INVALID: {len(report.problems)} problem(s)")
    return 0 if report.valid else 1


def cmd_engines(_: argparse.Namespace) -> int:
    from .core.engines import registry

    for e in registry.available():
        print(f"{e.name:<10} {'yes' if e.available else 'no ':<4} {e.detail}")
    print(f"auto -> {registry.auto_engine()}")
    return 0


def cmd_imc(a: argparse.Namespace) -> int:
    from .execution.imc_export import export_vehicle_plan

    plan = PlanDocument.model_validate_json(Path(a.plan).read_bytes())
    data = export_vehicle_plan(plan, _load_mission(a.mission), a.vehicle, timed=a.timed, padding_s=a.padding)
    Path(a.output).write_bytes(data)
    print(f"wrote {len(data)} bytes to {a.output}")
    return 0


def cmd_split(a: argparse.Namespace) -> int:
    from .core.split import split_long_surveys

    mission, parts = split_long_surveys(_load_mission(a.mission), a.max_survey_s)
    Path(a.output).write_text(json.dumps(mission.model_dump(mode="json", exclude_none=True), indent=1) + "\n")
    for orig, ids in parts.items():
        print(f"{orig} -> {', '.join(ids)}")
    print(f"wrote {a.output}: {len(mission.tasks)} tasks")
    return 0


def cmd_serve(_: argparse.Namespace) -> int:
    from .api.__main__ import main

    main()
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="pierside", description="Plan and run AUV fleet missions.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("plan", help="plan a mission document")
    p.add_argument("mission")
    p.add_argument("--engine", default="auto")
    p.add_argument("--time-limit", type=float, default=10.0)
    p.add_argument("-o", "--output")
    p.add_argument("--pddl", help="write domain, problem and plan texts into this folder")
    p.add_argument("-v", "--verbose", action="store_true", help="print each improvement")
    p.set_defaults(fn=cmd_plan)
    c = sub.add_parser("check", help="check a plan against its mission by the contract's rules")
    c.add_argument("mission")
    c.add_argument("plan")
    c.set_defaults(fn=cmd_check)
    sub.add_parser("engines", help="list the planning engines this machine can run").set_defaults(fn=cmd_engines)
    i = sub.add_parser("imc", help="export one vehicle's part of a plan as an IMC PlanSpecification")
    i.add_argument("plan")
    i.add_argument("mission")
    i.add_argument("vehicle")
    i.add_argument("-o", "--output", required=True)
    i.add_argument("--timed", action="store_true")
    i.add_argument("--padding", type=float, default=0.0)
    i.set_defaults(fn=cmd_imc)
    sp = sub.add_parser("split", help="split surveys longer than a limit into parts for several vehicles")
    sp.add_argument("mission")
    sp.add_argument("--max-survey-s", type=float, default=1800.0)
    sp.add_argument("-o", "--output", required=True)
    sp.set_defaults(fn=cmd_split)
    sub.add_parser("serve", help="serve the console and the API").set_defaults(fn=cmd_serve)
    a = ap.parse_args(argv)
    return int(a.fn(a))


if __name__ == "__main__":
    sys.exit(main())
