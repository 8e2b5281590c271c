"""`pierside`: plan, check and export missions from scripts; serve the console.

    pierside plan MISSION.json [--engine lpg] [--time-limit S] [-o PLAN.json] [--pddl DIR]
    pierside check MISSION.json PLAN.json
    pierside engines
    pierside imc PLAN.json MISSION.json VEHICLE -o OUT.imc [--timed --padding S --dispatch-at T]
    pierside split MISSION.json --max-survey-s 1800 -o SPLIT.json
    pierside serve
    pierside systems [--server URL]
    pierside dispatch PLAN_ID --bind noptilus-1=lauv-noptilus-1 ... [--time-scale 5] [--server URL] [--token T]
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
    from .execution.imc_export import export_vehicle_plan, parse_instant

    mission = _load_mission(a.mission)
    try:
        plan = PlanDocument.model_validate_json(Path(a.plan).read_bytes())
    except FileNotFoundError:
        raise SystemExit(f"pierside: no such file: {a.plan}") from None
    except ValidationError as e:
        raise SystemExit(f"pierside: {a.plan} is not a valid plan document: {e.error_count()} error(s)") from None
    if a.padding < 0:
        raise SystemExit("pierside: --padding must be >= 0")
    try:
        at = parse_instant(a.dispatch_at) if a.dispatch_at is not None else None
        data = export_vehicle_plan(plan, mission, a.vehicle, timed=a.timed, padding_s=a.padding, dispatch_at=at)
    except KeyError:
        raise SystemExit(f"pierside: no vehicle {a.vehicle!r} in the mission") from None
    except ValueError as e:
        raise SystemExit(f"pierside: {e}") from None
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


DEFAULT_SERVER = "http://127.0.0.1:8000"


def _request(method: str, url: str, token: str | None = None, body: dict | None = None) -> tuple[int, object]:
    import httpx

    headers = {"Authorization": f"Bearer {token}"} if token else {}
    try:
        r = httpx.request(method, url, json=body, headers=headers, timeout=60.0)
    except httpx.HTTPError as e:
        raise SystemExit(f"pierside: cannot reach {url}: {e}") from None
    try:
        return r.status_code, r.json()
    except ValueError:
        return r.status_code, r.text


def cmd_systems(a: argparse.Namespace) -> int:
    code, body = _request("GET", a.server.rstrip("/") + "/api/systems")
    if code != 200 or not isinstance(body, list):
        print(f"pierside: {code}: {body}", file=sys.stderr)
        return 1
    if not body:
        print("no IMC systems heard (is PIERSIDE_IMC_PEERS set on the server?)")
        return 0
    print(f"{'name':<20}{'imc id':>8}  {'address':<16}{'heard s':>8}  {'mode':<9}{'plan state':<13}{'plan':<28}maneuver")
    for s in body:
        p = s.get("plan") or {}
        print(f"{s['name']:<20}{s['imc_id']:>#8x}  {s['address']:<16}{s['last_heard_s']:>8.1f}  "
              f"{s.get('op_mode') or '-':<9}{p.get('state', '-'):<13}{p.get('plan_id') or '-':<28}{p.get('man_id') or '-'}")
    return 0


def cmd_dispatch(a: argparse.Namespace) -> int:
    vehicles: dict[str, str] = {}
    for b in a.bind:
        vid, sep, system = b.partition("=")
        if not sep or not vid or not system:
            print(f"pierside: --bind {b!r}: expected PLAN_VEHICLE=SYSTEM", file=sys.stderr)
            return 2
        vehicles[vid] = system
    body: dict = {"fleet": "imc", "vehicles": vehicles}
    if a.time_scale is not None:
        body["time_scale"] = a.time_scale
    code, answer = _request("POST", f"{a.server.rstrip('/')}/api/plans/{a.plan_id}/executions", a.token, body)
    print(json.dumps(answer, indent=1) if not isinstance(answer, str) else answer)
    return 0 if code in (200, 201) else 1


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
    i.add_argument("--timed", action="store_true", help="hold before each step until its padded start")
    i.add_argument("--padding", "--padding-s", type=float, default=0.0, help="slack per step for --timed, s")
    i.add_argument("--dispatch-at", help="plan time 0 for --timed: Unix seconds or ISO 8601, in the vehicle's "
                   "clock (default: now)")
    i.set_defaults(fn=cmd_imc)
    sp = sub.add_parser("split", help="split surveys longer than a limit into parts for several vehicles")
    sp.add_argument("mission")
    sp.add_argument("--max-survey-s", type=float, default=1800.0)
    sp.add_argument("-o", "--output", required=True)
    sp.set_defaults(fn=cmd_split)
    sub.add_parser("serve", help="serve the console and the API").set_defaults(fn=cmd_serve)
    sy = sub.add_parser("systems", help="the IMC systems (real vehicles) a running server hears")
    sy.add_argument("--server", default=DEFAULT_SERVER)
    sy.set_defaults(fn=cmd_systems)
    d = sub.add_parser("dispatch", help="run a stored plan on real vehicles over IMC")
    d.add_argument("plan_id")
    d.add_argument("--bind", action="append", default=[], metavar="VEHICLE=SYSTEM",
                   help="bind a plan vehicle to an IMC system (repeat for each vehicle)")
    d.add_argument("--time-scale", type=float, default=None, help="the vehicles' time multiplier (DUNE --mult)")
    d.add_argument("--server", default=DEFAULT_SERVER)
    d.add_argument("--token", default=os.environ.get("PIERSIDE_OPERATOR_TOKEN"),
                   help="operator token (default: PIERSIDE_OPERATOR_TOKEN)")
    d.set_defaults(fn=cmd_dispatch)
    a = ap.parse_args(argv)
    return int(a.fn(a))


if __name__ == "__main__":
    sys.exit(main())
