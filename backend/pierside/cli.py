"""`pierside`: plan, check and export missions from scripts; serve the console.

    pierside plan MISSION.json [--engine lpg] [--time-limit S] [-o PLAN.json] [--pddl DIR]
    pierside check MISSION.json PLAN.json
    pierside engines
    pierside imc PLAN.json MISSION.json VEHICLE -o OUT.imc [--timed --padding S --dispatch-at T]
    pierside split MISSION.json --max-survey-s 1800 -o SPLIT.json
    pierside chart import-depth FILE [--format dune|xyz|grid] [-o DEPTH.json]
    pierside chart import-keep-out FILE [--layer NAME] [--clip W,S,E,N] [-o KEEP_OUT.json]
    pierside chart attach MISSION.json [--depth FILE] [--keep-out FILE] [--min-depth [VEHICLE=]M] -o OUT.json
    pierside serve
    pierside systems [--server URL]
    pierside preflight PLAN_ID --bind noptilus-1=lauv-noptilus-1 ... [--server URL]
    pierside dispatch PLAN_ID --bind noptilus-1=lauv-noptilus-1 ... [--confirm-warnings --confirmed-by NAME] [--server URL] [--token T]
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


def mission_json(doc: dict) -> str:
    """A mission (or a part of one) as JSON text: indented, with the chart's bulk on single lines
    (the soundings, compact; each keep-out area's geometry)."""
    doc = dict(doc)
    bulk: dict[str, str] = {}

    def hold(value: object, compact: bool) -> str:
        key = f"@@bulk-{len(bulk)}@@"
        bulk[f'"{key}"'] = json.dumps(value, separators=(",", ":") if compact else None, ensure_ascii=False)
        return key

    if isinstance(doc.get("depth"), dict) and isinstance(doc["depth"].get("soundings"), list):
        doc["depth"] = {**doc["depth"], "soundings": hold(doc["depth"]["soundings"], True)}
    if isinstance(doc.get("soundings"), list):  # a depth on its own
        doc["soundings"] = hold(doc["soundings"], True)
    if isinstance(doc.get("keep_out"), list):
        doc["keep_out"] = [{**z, "area": hold(z["area"], False)} if isinstance(z, dict) and "area" in z else z
                           for z in doc["keep_out"]]
    text = json.dumps(doc, indent=1, ensure_ascii=False)
    for key, value in bulk.items():
        text = text.replace(key, value, 1)
    return text + "\n"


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
    Path(a.output).write_text(mission_json(mission.model_dump(mode="json", exclude_none=True)), encoding="utf-8")
    for orig, ids in parts.items():
        print(f"{orig} -> {', '.join(ids)}")
    print(f"wrote {a.output}: {len(mission.tasks)} tasks")
    return 0


DEPTH_FORMATS = ("dune", "xyz", "grid")
_GRID_SUFFIXES = (".tif", ".tiff", ".nc", ".nc4", ".netcdf")


def _read_depth(path: str, fmt: str | None = None, values: str | None = None, source: str | None = None) -> dict:
    """{"soundings", "source"} of a depth file: DUNE bathymetry, XYZ / CSV, a grid, or what
    `pierside chart import-depth` wrote."""
    from .core.depth_import import DepthFormatError, dune_bathymetry, grid_soundings, xyz_soundings
    from .models.mission import Depth

    p = Path(path)
    if not p.is_file():
        raise SystemExit(f"pierside: no such file: {path}")
    name = p.name
    try:
        if fmt is None and p.suffix.lower() == ".json":
            try:
                doc = json.loads(p.read_bytes())
                if isinstance(doc, dict) and isinstance(doc.get("depth"), dict):
                    doc = doc["depth"]  # a mission's depth
                out = Depth.model_validate(doc).model_dump(mode="json", exclude_none=True)
            except (ValueError, ValidationError) as e:
                raise SystemExit(f"pierside: {path} is not depth (soundings) JSON: {e}") from None
            if source:
                out["source"] = source
            return out
        if fmt is None:
            suffix = p.suffix.lower()
            fmt = "grid" if suffix in _GRID_SUFFIXES else "dune" if suffix == ".ini" else None
        if fmt == "grid":
            pts = grid_soundings(str(p), negative_down=(values or "elevation") == "elevation")
            default = f"grid {name}"
        else:
            text = p.read_text(encoding="utf-8", errors="replace")
            if fmt is None:
                fmt = "dune" if "[Bathymetry]" in text else "xyz"
            if fmt == "dune":
                pts = dune_bathymetry(text)
                default = f"DUNE bathymetry {name}"
            else:
                pts = xyz_soundings(text, negative_down=values == "elevation")
                default = f"soundings of {name}"
    except DepthFormatError as e:
        raise SystemExit(f"pierside: {path}: {e}") from None
    return {"soundings": [list(x) for x in pts], "source": (source or default)[:500]}


def _read_keep_out(path: str, layers: list[str] | None = None, clip: str | None = None) -> tuple[list[dict], str]:
    """The keep-out areas of a file (GeoJSON, Shapefile, GeoPackage, S-57, or what `pierside chart
    import-keep-out` wrote), and a line saying what was read."""
    from .core.keepout_import import KeepOutFormatError, file_keep_out, geojson_keep_out

    p = Path(path)
    if not p.is_file():
        raise SystemExit(f"pierside: no such file: {path}")
    box = None
    if clip:
        try:
            box = tuple(float(x) for x in clip.split(","))
        except ValueError:
            raise SystemExit(f"pierside: --clip {clip!r}: expected W,S,E,N in degrees") from None
    try:
        if p.suffix.lower() in (".json", ".geojson") and not layers:
            try:
                doc = json.loads(p.read_bytes())
            except ValueError as e:
                raise SystemExit(f"pierside: {path} is not JSON: {e}") from None
            if isinstance(doc, dict) and isinstance(doc.get("keep_out"), list):  # import-keep-out's, a mission's
                if box is None:
                    return doc["keep_out"], f"{len(doc['keep_out'])} keep-out area(s)"
                doc = {"type": "FeatureCollection", "features": [
                    {"type": "Feature", "id": z.get("id"), "properties": {"reason": z.get("reason", "")},
                     "geometry": z.get("area")} for z in doc["keep_out"] if isinstance(z, dict)]}
            got = geojson_keep_out(doc, clip=box)  # type: ignore[arg-type]
        else:
            got = file_keep_out(p, layers=layers, clip=box)  # type: ignore[arg-type]
    except KeepOutFormatError as e:
        raise SystemExit(f"pierside: {path}: {e}") from None
    return got.keep_out, got.summary() + (f" from layers {', '.join(got.layers)}" if got.layers else "")


def _depth_line(depth: dict) -> str:
    pts = depth["soundings"]
    if not pts:
        return "0 soundings"
    d = [x[2] for x in pts]
    lon, lat = [x[0] for x in pts], [x[1] for x in pts]
    return (f"{len(pts)} soundings, {min(d):.1f}-{max(d):.1f} m, lon {min(lon):.5f}..{max(lon):.5f}, "
            f"lat {min(lat):.5f}..{max(lat):.5f}")


def _write_or_print(text: str, output: str | None, line: str) -> None:
    if output:
        Path(output).write_text(text, encoding="utf-8")
        print(f"wrote {output}: {line}")
    else:
        sys.stdout.write(text)
        print(line, file=sys.stderr)


def cmd_chart_import_depth(a: argparse.Namespace) -> int:
    depth = _read_depth(a.file, a.format, a.values, a.source)
    _write_or_print(mission_json(depth), a.output, _depth_line(depth))
    return 0


def cmd_chart_import_keep_out(a: argparse.Namespace) -> int:
    areas, line = _read_keep_out(a.file, a.layer or None, a.clip)
    _write_or_print(mission_json({"keep_out": areas}), a.output, line)
    return 0


def _min_depths(specs: list[str], vehicles: list[str]) -> dict[str, float]:
    out: dict[str, float] = {}
    for spec in specs:
        vid, sep, value = spec.rpartition("=")
        try:
            m = float(value)
        except ValueError:
            raise SystemExit(f"pierside: --min-depth {spec!r}: expected [VEHICLE=]METRES") from None
        if sep and vid not in vehicles:
            raise SystemExit(f"pierside: --min-depth {spec!r}: no vehicle {vid!r} in the mission")
        out.update({vid: m} if sep else dict.fromkeys(vehicles, m))
    return out


def cmd_chart_attach(a: argparse.Namespace) -> int:
    import numpy as np

    from .core.chart import Chart
    from .core.geo import LocalFrame

    if not (a.depth or a.keep_out or a.min_depth):
        raise SystemExit("pierside: chart attach: give --depth, --keep-out or --min-depth")
    base = _load_mission(a.mission)  # a valid mission to start from
    doc = json.loads(Path(a.mission).read_bytes())
    lines = []
    if a.depth:
        doc["depth"] = _read_depth(a.depth)
        lines.append(_depth_line(doc["depth"]))
    if a.keep_out:
        doc["keep_out"], line = _read_keep_out(a.keep_out, a.layer or None, a.clip)
        lines.append(line)
    for vid, m in _min_depths(a.min_depth, [v.id for v in base.vehicles]).items():
        next(v for v in doc["vehicles"] if v["id"] == vid)["min_depth_m"] = m
    try:
        mission = Mission.model_validate(doc)
    except ValidationError as e:
        errs = [f"  {'.'.join(str(x) for x in err['loc'])}: {err['msg']}" for err in e.errors()[:10]]
        raise SystemExit("pierside: the mission with this chart is not valid:\n" + "\n".join(errs)) from None
    # what would make the mission unsolvable, said before anyone plans it
    frame = LocalFrame.around(v.depot for v in mission.vehicles)
    chart = Chart.of(mission, frame)
    places = [(f"vehicle {v.id}'s depot", v.depot, v.min_depth_m) for v in mission.vehicles]
    places += [(f"vehicle {v.id}'s position", v.position, v.min_depth_m) for v in mission.vehicles
               if v.position is not None]
    places += [(f"task {t.id}'s point", t.point,
                min((v.min_depth_m for v in mission.vehicles if t.payload in v.payloads), default=0.0))
               for t in mission.tasks if t.type == "sample"]
    for what, lonlat, need in places:
        xy = frame.to_xy(lonlat)
        zone = chart.zone_at(xy)
        if zone is not None:
            print(f"warning: {what} is inside keep-out area {zone.id} ({zone.reason})", file=sys.stderr)
        d = float(chart.depth_at(np.array([xy]))[0])
        if need > 0 and np.isfinite(d) and d < need:
            print(f"warning: {what} is in {d:.1f} m of water, less than {need:g} m", file=sys.stderr)
    if chart.knows_depth and not any(v.min_depth_m > 0 for v in mission.vehicles):
        print("note: no vehicle has a min_depth_m: the soundings forbid nothing (--min-depth M)", file=sys.stderr)
    Path(a.output).write_text(mission_json(doc), encoding="utf-8")
    print(f"wrote {a.output}: " + "; ".join(lines or ["min_depth_m set"]))
    return 0


def cmd_serve(_: argparse.Namespace) -> int:
    from .api.__main__ import main

    main()
    return 0


DEFAULT_SERVER = "http://127.0.0.1:8000"


def cmd_worker(a: argparse.Namespace) -> int:
    from .worker import main as worker_main

    return worker_main(a.slots)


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


def _bindings(binds: list[str]) -> dict[str, str] | None:
    vehicles: dict[str, str] = {}
    for b in binds:
        vid, sep, system = b.partition("=")
        if not sep or not vid or not system:
            print(f"pierside: --bind {b!r}: expected PLAN_VEHICLE=SYSTEM", file=sys.stderr)
            return None
        vehicles[vid] = system
    return vehicles


def preflight_table(report: dict) -> str:
    """The pre-flight checklist as an operator reads it: a line per vehicle and item."""
    mark = {"pass": "ok", "warn": "WARN", "fail": "FAIL", "not_reported": "--"}
    out = [f"pre-flight of plan {report['plan_id']} at {report['checked_at']}: {report['status'].upper()}"]
    for v in report["vehicles"]:
        out.append(f"{v['vehicle']} -> {v['system']}: {v['status']}")
        for i in v["items"]:
            out.append(f"  {mark.get(i['status'], i['status']):<5}{i['item']:<10}{i['message']}")
    if report["failures"]:
        out.append("refused: a failed item blocks the dispatch")
    elif report["warnings"]:
        out.append("warnings: dispatch with --confirm-warnings --confirmed-by NAME")
    return "\n".join(out)


def cmd_preflight(a: argparse.Namespace) -> int:
    vehicles = _bindings(a.bind)
    if vehicles is None:
        return 2
    code, answer = _request("POST", f"{a.server.rstrip('/')}/api/plans/{a.plan_id}/preflight", a.token,
                            {"fleet": "imc", "vehicles": vehicles})
    if code != 200 or not isinstance(answer, dict) or "vehicles" not in answer:
        print(json.dumps(answer, indent=1) if not isinstance(answer, str) else answer)
        return 1
    print(json.dumps(answer, indent=1) if a.json else preflight_table(answer))
    return {"pass": 0, "warn": 3}.get(answer["status"], 1)


def cmd_dispatch(a: argparse.Namespace) -> int:
    vehicles = _bindings(a.bind)
    if vehicles is None:
        return 2
    body: dict = {"fleet": "imc", "vehicles": vehicles}
    if a.time_scale is not None:
        print("pierside: --time-scale is ignored for real vehicles: their own clocks time the execution",
              file=sys.stderr)
    if a.confirm_warnings:
        if not a.confirmed_by:
            print("pierside: --confirm-warnings needs --confirmed-by NAME", file=sys.stderr)
            return 2
        body.update(confirm_warnings=True, confirmed_by=a.confirmed_by)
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
    ch = sub.add_parser("chart", help="import depth and keep-out areas, attach them to a mission")
    chs = ch.add_subparsers(dest="chart_cmd", required=True)
    cd = chs.add_parser("import-depth", help="soundings of a DUNE bathymetry ini, an XYZ / CSV file or a grid")
    cd.add_argument("file")
    cd.add_argument("--format", choices=DEPTH_FORMATS, help="default: by the file's name and content")
    cd.add_argument("--values", choices=("depth", "elevation"),
                    help="the file's numbers: depth (positive down; XYZ's default) or elevation (a grid's default)")
    cd.add_argument("--source", help="where the soundings come from, and their licence")
    cd.add_argument("-o", "--output")
    cd.set_defaults(fn=cmd_chart_import_depth)
    ck = chs.add_parser("import-keep-out", help="keep-out areas of GeoJSON, Shapefile, GeoPackage or S-57")
    ck.add_argument("file")
    ck.add_argument("--layer", action="append", help="read this layer only (repeat for several)")
    ck.add_argument("--clip", metavar="W,S,E,N", help="keep only what lies in this box (degrees; --clip=-8.73,...)")
    ck.add_argument("-o", "--output")
    ck.set_defaults(fn=cmd_chart_import_keep_out)
    ca = chs.add_parser("attach", help="write a mission with depth and keep-out areas (replacing its own)")
    ca.add_argument("mission")
    ca.add_argument("--depth", help="a depth file (as import-depth reads, or its output)")
    ca.add_argument("--keep-out", help="a keep-out file (as import-keep-out reads, or its output)")
    ca.add_argument("--layer", action="append", help="with --keep-out: read this layer only")
    ca.add_argument("--clip", metavar="W,S,E,N", help="with --keep-out: keep only what lies in this box")
    ca.add_argument("--min-depth", action="append", default=[], metavar="[VEHICLE=]M",
                    help="set vehicles' min_depth_m (all of them, or VEHICLE's; repeat)")
    ca.add_argument("-o", "--output", required=True)
    ca.set_defaults(fn=cmd_chart_attach)
    sub.add_parser("serve", help="serve the console and the API").set_defaults(fn=cmd_serve)
    w = sub.add_parser("worker", help="solve the plan requests of the servers on PIERSIDE_DATABASE_URL (PostgreSQL)")
    w.add_argument("--slots", type=int, default=None, help="solves at once (default PIERSIDE_WORKER_SLOTS or 2)")
    w.set_defaults(fn=cmd_worker)
    sy = sub.add_parser("systems", help="the IMC systems (real vehicles) a running server hears")
    sy.add_argument("--server", default=DEFAULT_SERVER)
    sy.set_defaults(fn=cmd_systems)
    pf = sub.add_parser("preflight", help="the pre-flight checklist of a stored plan on real vehicles "
                                          "(exit 0 pass, 3 warnings, 1 a fail)")
    pf.add_argument("plan_id")
    pf.add_argument("--bind", action="append", default=[], metavar="VEHICLE=SYSTEM",
                    help="bind a plan vehicle to an IMC system (repeat for each vehicle)")
    pf.add_argument("--json", action="store_true", help="print the report as JSON")
    pf.add_argument("--server", default=DEFAULT_SERVER)
    pf.add_argument("--token", default=os.environ.get("PIERSIDE_OPERATOR_TOKEN"),
                    help="operator token (default: PIERSIDE_OPERATOR_TOKEN): the check asks the vehicles")
    pf.set_defaults(fn=cmd_preflight)
    d = sub.add_parser("dispatch", help="run a stored plan on real vehicles over IMC (after its pre-flight check)")
    d.add_argument("plan_id")
    d.add_argument("--bind", action="append", default=[], metavar="VEHICLE=SYSTEM",
                   help="bind a plan vehicle to an IMC system (repeat for each vehicle)")
    d.add_argument("--confirm-warnings", action="store_true",
                   help="confirm the pre-flight warnings (pierside preflight lists them)")
    d.add_argument("--confirmed-by", default=None, metavar="NAME", help="who confirms them (recorded)")
    d.add_argument("--time-scale", type=float, default=None,
                   help="ignored: real vehicles are timed by their own clocks (kept for old scripts)")
    d.add_argument("--server", default=DEFAULT_SERVER)
    d.add_argument("--token", default=os.environ.get("PIERSIDE_OPERATOR_TOKEN"),
                   help="operator token (default: PIERSIDE_OPERATOR_TOKEN)")
    d.set_defaults(fn=cmd_dispatch)
    a = ap.parse_args(argv)
    return int(a.fn(a))


if __name__ == "__main__":
    sys.exit(main())
