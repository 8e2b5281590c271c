"""Wall time of plan requests, CLI and HTTP, under a parallel load of the benchmark itself.

The operator's time limit is the whole answer's (see backend/pierside/core/deadline.py): this
measures it from the outside. While `--load` background processes run the planning benchmark
(`bench/run.py --quick`, fleet and OR-Tools engines, in a loop), it times:
  - CLI: `pierside plan MISSION --time-limit T` as a subprocess, from spawn to exit (the
    interpreter's start-up and imports included);
  - HTTP: POST /api/missions/{id}/plans to a real server (`python -m pierside.api`, uvicorn on
    127.0.0.1, a free port, a temporary data dir), from request to response.
and reports each request's wall time, its overshoot over T, and the maximum overshoot (target:
<= 0.5 s). Nothing but 127.0.0.1 is contacted; every process started is stopped by its id.

    .venv/bin/python bench/walltime.py --quick             # t20v3-s1 and t200v10, 5 s, 2 rounds
    .venv/bin/python bench/walltime.py --limit 10 --rounds 3 --out /tmp/wall.md
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import missions as bench_missions  # noqa: E402
from load import AUTH, TOKEN  # noqa: E402
from local import LocalServer  # noqa: E402

TARGET_OVERSHOOT_S = 0.5


def cli_command() -> list[str]:
    exe = Path(sys.executable).parent / "pierside"
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "pierside.cli"]


def start_load(n: int, limit: float) -> list[subprocess.Popen]:
    """n background benchmark loops (the benchmark itself as the machine's load)."""
    script = (f"while true; do {sys.executable} {HERE / 'run.py'} --quick --engines fleet,ortools "
              f"--time-limit {limit:g} --bound-s 2 > /dev/null 2>&1; done")
    return [subprocess.Popen(["bash", "-c", script], start_new_session=True) for _ in range(n)]


def stop_all(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)


def time_cli(path: Path, limit: float, engine: str, out: Path) -> tuple[float, dict]:
    t = time.monotonic()
    subprocess.run([*cli_command(), "plan", str(path), "--engine", engine, "--time-limit", f"{limit:g}",
                    "-o", str(out)], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=False)
    wall = time.monotonic() - t
    doc = json.loads(out.read_text()) if out.exists() else {}
    return wall, doc


def time_http(client: httpx.Client, mission_id: str, limit: float, engine: str) -> tuple[float, dict]:
    t = time.monotonic()
    r = client.post(f"/api/missions/{mission_id}/plans", headers=AUTH,
                    json={"engine": engine, "time_limit_s": limit}, timeout=limit + 120)
    wall = time.monotonic() - t
    return wall, (r.json() if r.headers.get("content-type", "").startswith("application/json") else {})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="t20v3-s1 and t200v10, 5 s, 2 rounds")
    ap.add_argument("--missions", default="t20v3-s1,t200v10")
    ap.add_argument("--engines", default="fleet,ortools,pyvrp,lpg")
    ap.add_argument("--limit", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--load", type=int, default=2, help="background benchmark processes")
    ap.add_argument("--out", help="write the table as markdown here")
    args = ap.parse_args(argv)
    if args.quick:
        args.limit, args.rounds = 5.0, 2
    names = args.missions.split(",")
    engines = args.engines.split(",")
    suite = bench_missions.suite(names)
    rows: list[dict] = []
    load: list[subprocess.Popen] = []
    server: LocalServer | None = None
    with tempfile.TemporaryDirectory(prefix="pierside-wall-") as tmp:
        tmpd = Path(tmp)
        try:
            data = tmpd / "data"
            data.mkdir()
            server = LocalServer(data, TOKEN, tmpd / "server.log",
                                 {"PIERSIDE_MAX_SOLVES": "2", "PIERSIDE_MAX_QUEUE": "4"})
            client = httpx.Client(base_url=server.base)
            ids = {}
            for name in names:
                path = tmpd / f"{name}.json"
                path.write_text(json.dumps(suite[name]))
                r = client.post("/api/missions", json={**suite[name], "name": name}, headers=AUTH, timeout=60)
                r.raise_for_status()
                ids[name] = r.json()["id"]
            load = start_load(args.load, args.limit)
            time.sleep(3.0)  # let the load get going
            for rnd in range(args.rounds):
                for name in names:
                    for eng in engines:
                        for how in ("cli", "http"):
                            if how == "cli":
                                wall, doc = time_cli(tmpd / f"{name}.json", args.limit, eng, tmpd / "plan.json")
                            else:
                                wall, doc = time_http(client, ids[name], args.limit, eng)
                            load_avg = os.getloadavg()[0]
                            row = {"round": rnd + 1, "mission": name, "engine": eng, "via": how, "wall": wall,
                                   "over": wall - args.limit, "status": doc.get("status", "?"),
                                   "bound": doc.get("bound_status"), "load": load_avg,
                                   "timings": doc.get("timings_s") or {}}
                            rows.append(row)
                            print(f"{name:10s} {eng:8s} {how:4s} wall {wall:6.2f} s  over {wall - args.limit:+.2f} s  "
                                  f"{row['status']:8s} bound {row['bound']}  load {load_avg:.1f}", flush=True)
        finally:
            stop_all(load)
            if server is not None:
                server.stop()
    worst = max(rows, key=lambda r: r["over"]) if rows else None
    lines = [f"Plan requests with time_limit_s = {args.limit:g} s, {args.rounds} round(s), under {args.load} "
             f"background `bench/run.py --quick` loops; load average (1 min) {min(r['load'] for r in rows):.1f}-"
             f"{max(r['load'] for r in rows):.1f} on {os.cpu_count()} cores.", "",
             "| mission | engine | via | requests | wall max (s) | overshoot max (s) | status | bound |",
             "|---|---|---|---:|---:|---:|---|---|"]
    for name in names:
        for eng in engines:
            for how in ("cli", "http"):
                rs = [r for r in rows if (r["mission"], r["engine"], r["via"]) == (name, eng, how)]
                if rs:
                    lines.append(f"| {name} | {eng} | {how} | {len(rs)} | {max(r['wall'] for r in rs):.2f} | "
                                 f"{max(r['over'] for r in rs):+.2f} | {', '.join(sorted({r['status'] for r in rs}))} | "
                                 f"{', '.join(sorted({str(r['bound']) for r in rs}))} |")
    if worst is not None:
        ok = worst["over"] <= TARGET_OVERSHOOT_S
        lines += ["", f"Max overshoot {worst['over']:+.2f} s ({worst['mission']}, {worst['engine']}, {worst['via']}): "
                  f"{'met' if ok else 'MISSED'} (target <= {TARGET_OVERSHOOT_S} s)."]
    text = "\n".join(lines)
    print()
    print(text)
    if args.out:
        Path(args.out).write_text(HEADER.format(date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                                                commit=_commit()) + text + "\n")
    return 0


HEADER = """# Pierside plan requests: the time limit kept? (bench/walltime.py)

Measured {date} at commit {commit} by `make bench` (`bench/walltime.py`), after `bench/run.py` and
while background `bench/run.py --quick` loops load the machine (2 cores). Wall time is from spawning
`pierside plan` to its exit (CLI: the interpreter's start-up and imports included) or from the POST
to its response (HTTP: a real `python -m pierside.api` on 127.0.0.1). The target: no request takes
more than its limit + 0.5 s.

"""


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=ROOT, timeout=10).stdout.strip() or "?"
    except (OSError, subprocess.SubprocessError):
        return "?"


if __name__ == "__main__":
    raise SystemExit(main())
