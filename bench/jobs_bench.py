"""Solves as jobs on PostgreSQL: plans per minute with 1 and 2 workers, and the queue's overhead
per solve (docs/load.md, "Solves on workers").

A throw-away PostgreSQL (tests/pg_cluster.py: initdb in a temporary directory, loopback only),
one server (`python -m pierside.api`, PIERSIDE_CLUSTER=1, 127.0.0.1 and a free port) and 1, then
2, `pierside worker`s of --slots slots each. For --duration seconds, slots + 1 clients ask for
plans back to back (`fleet`, --time-limit, the paper's example) so a job always waits. Then, for
the overhead alone, one client asks one plan at a time (the queue empty, a slot free):

- enqueue to start: from the job's `deferred` event to the worker's task starting (the database's
  clock; the worker logs it per job);
- end to answer: from the worker's solve ending (its child answered) to the HTTP answer
  arriving at the client: storing the plan, the `done` over NOTIFY, the server reading the plan
  and answering;

measured against the same requests to a server with the in-process pool (SQLite, PIERSIDE_MAX_SOLVES
= the same slots), whose overhead is the answer's latency less the solve's own time. Every process
is stopped by its id at the end; only 127.0.0.1 is contacted.

    .venv/bin/python bench/jobs_bench.py                       # 20 s per setting, 1-slot workers
    .venv/bin/python bench/jobs_bench.py --into docs/load.md    # (re)writes its section there
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

from local import free_port, pct, write_section

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
TOKEN = "jobs-bench-operator-" + "x" * 16
SECTION = "## Solves on workers (PostgreSQL jobs)"
PAPER = json.loads((ROOT / "domains" / "examples" / "paper-example.json").read_text())


class Proc:
    """A server or a worker, in a session of its own, stopped by its id."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path) -> None:
        self.log_path = log
        self.log = open(log, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen([sys.executable, *args], cwd=ROOT, env={**os.environ, **env}, stdout=self.log,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    def stop(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(40)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(15)
        self.log.close()


def request(port: int, method: str, path: str, body: object = None, timeout: float = 120) -> tuple[int, dict]:
    req = urllib.request.Request(f"http://127.0.0.1:{port}{path}", method=method,
                                 data=json.dumps(body).encode() if body is not None else None,
                                 headers={"content-type": "application/json", "authorization": f"Bearer {TOKEN}"})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, {}


def server(tmp: Path, env: dict[str, str], name: str) -> tuple[Proc, int]:
    port = free_port()
    p = Proc(["-m", "pierside.api"], {"PIERSIDE_HOST": "127.0.0.1", "PIERSIDE_PORT": str(port),
                                      "PIERSIDE_DATA_DIR": str(tmp / name), "PIERSIDE_OPERATOR_TOKEN": TOKEN, **env},
             tmp / f"{name}.log")
    t0 = time.monotonic()
    while time.monotonic() - t0 < 90:
        with contextlib.suppress(OSError):
            if request(port, "GET", "/api/health", timeout=2)[0] == 200:
                return p, port
        time.sleep(0.2)
    p.stop()
    raise SystemExit(f"the server did not come up: see {tmp / f'{name}.log'}")


def wait_slots(port: int, n: int) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < 90:
        if request(port, "GET", "/api/health")[1]["planner_load"]["slots"] >= n:
            return
        time.sleep(0.3)
    raise SystemExit(f"{n} worker slots did not come up")


def throughput(port: int, mids: list[str], clients: int, duration: float, limit: float) -> dict:
    done: list[float] = []
    lat: list[float] = []
    refused = errors = 0
    end = time.monotonic() + duration
    lock = threading.Lock()

    def client(k: int) -> None:
        nonlocal refused, errors
        i = k
        while time.monotonic() < end:
            t0 = time.monotonic()
            status, plan = request(port, "POST", f"/api/missions/{mids[i % len(mids)]}/plans",
                                   {"engine": "fleet", "time_limit_s": limit})
            with lock:
                if status == 503:
                    refused += 1
                    time.sleep(0.2)
                elif status != 201 or plan.get("status") != "solved":
                    errors += 1
                else:
                    done.append(time.monotonic())
                    lat.append(time.monotonic() - t0)
            i += clients

    threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    for t in threads:
        t.join(duration + limit + 60)
    wall = time.monotonic() - t0
    return {"plans_per_min": round(60 * len(done) / wall, 1), "plans": len(done), "refused": refused,
            "errors": errors, "latency_p50_s": round(pct(lat, 50), 3), "latency_p90_s": round(pct(lat, 90), 3)}


def sequential(port: int, mid: str, n: int, limit: float) -> list[tuple[str, float, float]]:
    """(plan id, latency at the client, the plan's own solve time) of n plans one after another."""
    out = []
    for _ in range(n):
        t0 = time.monotonic()
        status, plan = request(port, "POST", f"/api/missions/{mid}/plans", {"engine": "fleet", "time_limit_s": limit})
        if status == 201:
            out.append((plan["id"], time.monotonic() - t0, float(plan.get("solve_time_s") or 0.0)))
    return out


_JOB_LINE = re.compile(r"plan (p-\w+) \w+ in ([\d.]+) s \(queued ([\d.]+) s\)")


def worker_times(logs: list[Path]) -> dict[str, tuple[float, float]]:
    """plan id -> (the worker's solve wall time, enqueue-to-start), from the workers' logs."""
    out = {}
    for log in logs:
        for m in _JOB_LINE.finditer(log.read_text(errors="replace")):
            out[m.group(1)] = (float(m.group(2)), float(m.group(3)))
    return out


def missions(port: int, n: int) -> list[str]:
    return [request(port, "POST", "/api/missions", {**PAPER, "name": f"bench-{i}"})[1]["id"] for i in range(n)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--time-limit", type=float, default=2.0)
    ap.add_argument("--slots", type=int, default=1, help="slots per worker")
    ap.add_argument("--sequential", type=int, default=20, help="plans one at a time, for the overhead")
    ap.add_argument("--into", help=f"(re)write the section '{SECTION}' of this markdown file")
    a = ap.parse_args(argv)
    a.duration = max(5.0, min(a.duration, 300.0))
    import pg_cluster

    url = pg_cluster.fresh_database()
    tmp = Path(tempfile.mkdtemp(prefix="pierside-jobs-bench-"))
    results: dict[str, dict] = {}
    procs: list[Proc] = []
    try:
        srv, port = server(tmp, {"PIERSIDE_DATABASE_URL": url, "PIERSIDE_CLUSTER": "1"}, "server")
        procs.append(srv)
        mids = missions(port, 20)
        logs = []
        for n in (1, 2):
            log = tmp / f"worker-{n}.log"
            logs.append(log)
            procs.append(Proc(["-m", "pierside.cli", "worker", "--slots", str(a.slots)],
                              {"PIERSIDE_DATABASE_URL": url}, log))
            wait_slots(port, n * a.slots)
            sequential(port, mids[0], 2, a.time_limit)  # warm
            results[f"{n} worker(s)"] = throughput(port, mids, n * a.slots + 1, a.duration, a.time_limit)
            print(f"{n} worker(s) x {a.slots} slot(s):", results[f"{n} worker(s)"], flush=True)
        seq = sequential(port, mids[1], a.sequential, a.time_limit)
        times = worker_times(logs)
        queued = [times[p][1] for p, _, _ in seq if p in times]
        after = [lat - times[p][0] - times[p][1] for p, lat, _ in seq if p in times]
        total = [lat - solve for _, lat, solve in seq]
        results["overhead"] = {"plans": len(seq), "enqueue_to_start_ms_p50": round(1000 * pct(queued, 50), 1),
                               "enqueue_to_start_ms_p90": round(1000 * pct(queued, 90), 1),
                               "end_to_answer_ms_p50": round(1000 * pct(after, 50), 1),
                               "end_to_answer_ms_p90": round(1000 * pct(after, 90), 1),
                               "latency_less_solve_ms_p50": round(1000 * pct(total, 50), 1)}
        print("queue overhead:", results["overhead"], flush=True)
        for p in procs:
            p.stop()
        procs.clear()
        local, lport = server(tmp, {"PIERSIDE_DATABASE_URL": "", "PIERSIDE_MAX_SOLVES": str(2 * a.slots)}, "local")
        procs.append(local)
        lmids = missions(lport, 20)
        sequential(lport, lmids[0], 2, a.time_limit)
        results["in-process pool"] = throughput(lport, lmids, 2 * a.slots + 1, a.duration, a.time_limit)
        lseq = sequential(lport, lmids[1], a.sequential, a.time_limit)
        results["in-process pool"]["latency_less_solve_ms_p50"] = round(
            1000 * pct([lat - solve for _, lat, solve in lseq], 50), 1)
        print("in-process pool:", results["in-process pool"], flush=True)
    finally:
        for p in procs:
            p.stop()
        pg_cluster.drop_database(url)
        shutil.rmtree(tmp, ignore_errors=True)
    if a.into:
        o = results["overhead"]
        body = [
            "With `PIERSIDE_CLUSTER=1` solves are jobs for `pierside worker`s (docs/deployment.md). "
            "`make bench` runs `bench/jobs_bench.py --into docs/load.md`: a throw-away PostgreSQL, one server, "
            "then 1 and 2 workers, and for comparison a server with the in-process pool and as many slots.",
            "",
            f"`bench/jobs_bench.py` (measured {time.strftime('%Y-%m-%d')}, this 2-core machine shared with other "
            f"work; one server, workers of {a.slots} slot(s) each, `fleet` on the paper's example with "
            f"`time_limit_s` {a.time_limit:g}, {a.duration:g} s per setting, slots + 1 clients back to back):",
            "",
            "| setting | plans/min | latency p50 / p90 (s) | 503s | errors |",
            "|---|---|---|---|---|",
        ]
        for k in ("1 worker(s)", "2 worker(s)", "in-process pool"):
            r = results[k]
            label = f"{k} ({2 * a.slots} slots, SQLite)" if k == "in-process pool" else k
            body.append(f"| {label} | {r['plans_per_min']} | {r['latency_p50_s']} / {r['latency_p90_s']} | "
                        f"{r['refused']} | {r['errors']} |")
        body += [
            "",
            f"Queue overhead per solve ({o['plans']} plans one at a time, a slot free): enqueue to start "
            f"{o['enqueue_to_start_ms_p50']} ms p50 ({o['enqueue_to_start_ms_p90']} ms p90); end of the solve to "
            f"the answer at the client {o['end_to_answer_ms_p50']} ms p50 ({o['end_to_answer_ms_p90']} ms p90); "
            f"the answer's latency less the solve's own time {o['latency_less_solve_ms_p50']} ms p50, against "
            f"{results['in-process pool']['latency_less_solve_ms_p50']} ms with the in-process pool.",
            "",
            "What it means: the queue costs about a hundredth of a second each way (a NOTIFY wakes a slot, the "
            "answer comes back as a NOTIFY), small beside any solve; a worker adds its slots to the "
            "deployment's, so plans per minute grow with workers until the cores run out (on this 2-core "
            "machine the second worker shares the cores of the first, the server and the clients). On separate "
            "machines each worker brings its own cores. `fleet` on the paper's example stops well before its "
            "limit, so these figures are dominated by the solve itself: longer solves give proportionally "
            "fewer plans per minute, and the queue's overhead stays the same.",
        ]
        write_section(Path(a.into), SECTION, body)
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
