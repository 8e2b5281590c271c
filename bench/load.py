"""A bounded load test on loopback: what one machine's Pierside holds.

Starts a real server (`python -m pierside.api` on 127.0.0.1, a free port, a temporary data dir),
then for a fixed time, all at once:
  - N observers polling GET /api/health and GET /api/missions (HTTP keep-alive, one request in
    flight each, at most --max-requests each),
  - W observers on one execution's WebSocket (/ws/executions/{id}), counting messages,
  - P clients asking for plans back to back (fleet engine, --plan-time-limit s each).
Prints latency percentiles, requests and messages per second, plans per minute, and refusals
(503). Every loop is bounded in count and time; the server is stopped at the end whatever happens.
Nothing but 127.0.0.1 is ever contacted.

    .venv/bin/python bench/load.py                        # defaults: 100 HTTP + 100 WS observers, 2 planners, 30 s
    .venv/bin/python bench/load.py --http 200 --ws 200 --duration 60 --out docs/load-run.md
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import signal
import statistics
import tempfile
import time
from pathlib import Path

import httpx
import websockets
from local import LocalServer, pct

ROOT = Path(__file__).resolve().parents[1]
TOKEN = "load-test-operator-" + "x" * 16
AUTH = {"Authorization": f"Bearer {TOKEN}"}
HARD_STOP_S = 600  # whatever the arguments, nothing runs longer than this


class RawHttp:
    """A minimal HTTP/1.1 keep-alive GET client on asyncio streams: the load generator shares the
    machine with the server, and a full client (httpx) spends more CPU per request than the server does."""

    def __init__(self, port: int) -> None:
        self.port = port
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def get(self, path: str) -> int:
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection("127.0.0.1", self.port)
        self.writer.write(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode())
        await self.writer.drain()
        head = await self.reader.readuntil(b"\r\n\r\n")
        status = int(head.split(b" ", 2)[1])
        length = 0
        for line in head.split(b"\r\n"):
            if line.lower().startswith(b"content-length:"):
                length = int(line.split(b":", 1)[1])
        await self.reader.readexactly(length)
        return status

    async def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            with contextlib.suppress(OSError):
                await self.writer.wait_closed()
            self.writer = None


async def http_observer(port: int, i: int, until: float, max_requests: int,
                        lat: dict[str, list[float]], errors: list[str]) -> None:
    paths = ("/api/health", "/api/missions")
    client = RawHttp(port)
    try:
        for n in range(max_requests):
            if time.monotonic() >= until:
                return
            path = paths[(i + n) % 2]
            t = time.perf_counter()
            try:
                status = await asyncio.wait_for(client.get(path), timeout=60)
                dt = time.perf_counter() - t
                if status == 200:
                    lat[path].append(dt)
                else:
                    errors.append(f"{path}: {status}")
            except (OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, TimeoutError) as e:
                errors.append(f"{path}: {type(e).__name__}")
                await client.close()
                await asyncio.sleep(0.1)
    finally:
        await client.close()


async def ws_observer(url: str, until: float, counts: list[int], gaps: list[float], errors: list[str]) -> None:
    n = 0
    last = None
    try:
        async with websockets.connect(url, open_timeout=30, max_size=2**22) as ws:
            while time.monotonic() < until:
                try:
                    await asyncio.wait_for(ws.recv(), timeout=max(0.05, until - time.monotonic()))
                except TimeoutError:
                    break
                now = time.perf_counter()
                if last is not None:
                    gaps.append(now - last)
                last = now
                n += 1
    except (OSError, websockets.WebSocketException) as e:
        errors.append(f"ws: {type(e).__name__}: {e}")
    counts.append(n)


async def planner(client: httpx.AsyncClient, mission_id: str, until: float, time_limit: float,
                  lat: list[float], refused: list[int], errors: list[str]) -> None:
    for _ in range(10_000):
        if time.monotonic() >= until:
            return
        t = time.perf_counter()
        try:
            r = await client.post(f"/api/missions/{mission_id}/plans", headers=AUTH,
                                  json={"engine": "fleet", "time_limit_s": time_limit}, timeout=120)
        except httpx.HTTPError as e:
            errors.append(f"plan: {type(e).__name__}")
            continue
        if r.status_code == 201 and r.json()["status"] == "solved":
            lat.append(time.perf_counter() - t)
        elif r.status_code == 503:
            refused.append(1)
            await asyncio.sleep(float(r.headers.get("retry-after", "1")))
        else:
            errors.append(f"plan: {r.status_code} {r.text[:80]}")


async def run(args: argparse.Namespace, server: LocalServer) -> dict:
    mission = json.loads((ROOT / "domains" / "examples" / "paper-example.json").read_text())
    limits = httpx.Limits(max_connections=args.planners + 8, max_keepalive_connections=args.planners + 8)
    async with httpx.AsyncClient(base_url=server.base, limits=limits, timeout=60) as client:
        mids = []
        for i in range(args.missions):
            r = await client.post("/api/missions", json={**mission, "name": f"load-{i}"}, headers=AUTH)
            r.raise_for_status()
            mids.append(r.json()["id"])
        # an execution to watch: a plan run at a high time scale so states and events flow
        plan = (await client.post(f"/api/missions/{mids[0]}/plans", headers=AUTH,
                                  json={"engine": "fleet", "time_limit_s": 2}, timeout=120)).json()
        ex = await client.post(f"/api/plans/{plan['id']}/executions", headers=AUTH,
                               json={"time_scale": args.time_scale, "seed": 1, "sea": "realistic"})
        execution_id = ex.json()["id"] if ex.status_code == 201 else None

        lat: dict[str, list[float]] = {"/api/health": [], "/api/missions": []}
        plan_lat: list[float] = []
        refused: list[int] = []
        ws_counts: list[int] = []
        ws_gaps: list[float] = []
        errors: list[str] = []
        t0 = time.monotonic()
        until = t0 + args.duration
        tasks = [http_observer(server.port, i, until, args.max_requests, lat, errors) for i in range(args.http)]
        if execution_id:
            url = server.base.replace("http://", "ws://") + f"/ws/executions/{execution_id}"
            tasks += [ws_observer(url, until, ws_counts, ws_gaps, errors) for _ in range(args.ws)]
        tasks += [planner(client, mids[1 + i % (len(mids) - 1)], until, args.plan_time_limit, plan_lat, refused,
                          errors) for i in range(args.planners)]
        await asyncio.wait_for(asyncio.gather(*tasks), timeout=args.duration + 180)
        wall = time.monotonic() - t0
    all_lat = lat["/api/health"] + lat["/api/missions"]
    return {
        "duration_s": round(wall, 1), "http_observers": args.http, "ws_observers": args.ws if execution_id else 0,
        "planners": args.planners, "missions_stored": args.missions,
        "http_requests": len(all_lat), "http_rps": round(len(all_lat) / wall, 1),
        "latency_ms": {p: {"p50": round(1000 * pct(v, 50), 1), "p90": round(1000 * pct(v, 90), 1),
                           "p99": round(1000 * pct(v, 99), 1), "n": len(v)} for p, v in lat.items()},
        "latency_all_ms": {"p50": round(1000 * pct(all_lat, 50), 1), "p90": round(1000 * pct(all_lat, 90), 1),
                           "p99": round(1000 * pct(all_lat, 99), 1), "max": round(1000 * max(all_lat, default=0), 1)},
        "ws_messages": sum(ws_counts), "ws_messages_per_s": round(sum(ws_counts) / wall, 1),
        "ws_messages_per_client_per_s": round(statistics.mean(ws_counts) / wall, 2) if ws_counts else 0.0,
        "ws_gap_ms": {"p50": round(1000 * pct(ws_gaps, 50), 1), "p99": round(1000 * pct(ws_gaps, 99), 1)},
        "plans_solved": len(plan_lat), "plans_per_minute": round(60 * len(plan_lat) / wall, 1),
        "plan_latency_s": {"p50": round(pct(plan_lat, 50), 2), "p90": round(pct(plan_lat, 90), 2)},
        "plans_refused_503": len(refused), "errors": len(errors), "error_kinds": sorted(set(errors))[:10],
    }


def markdown(res: dict, args: argparse.Namespace) -> str:
    la, lm = res["latency_all_ms"], res["latency_ms"]
    return "\n".join([
        "| setting | value |", "|---|---|",
        f"| duration | {res['duration_s']} s |",
        f"| HTTP observers (health + missions GETs) | {res['http_observers']} |",
        f"| WebSocket observers on one execution (time scale {args.time_scale}) | {res['ws_observers']} |",
        f"| concurrent plan requests (fleet, {args.plan_time_limit} s each) | {res['planners']} |",
        "", "| measured | value |", "|---|---|",
        f"| HTTP requests | {res['http_requests']} ({res['http_rps']}/s) |",
        f"| latency, all GETs p50 / p90 / p99 / max | {la['p50']} / {la['p90']} / {la['p99']} / {la['max']} ms |",
        f"| GET /api/health p50 / p99 | {lm['/api/health']['p50']} / {lm['/api/health']['p99']} ms |",
        f"| GET /api/missions p50 / p99 | {lm['/api/missions']['p50']} / {lm['/api/missions']['p99']} ms |",
        f"| WebSocket messages | {res['ws_messages']} ({res['ws_messages_per_s']}/s in all, "
        f"{res['ws_messages_per_client_per_s']}/s per client) |",
        f"| WebSocket gap between messages p50 / p99 | {res['ws_gap_ms']['p50']} / {res['ws_gap_ms']['p99']} ms |",
        f"| plans solved | {res['plans_solved']} ({res['plans_per_minute']}/min), "
        f"latency p50 {res['plan_latency_s']['p50']} s |",
        f"| plan requests refused (503, retried after Retry-After) | {res['plans_refused_503']} |",
        f"| errors | {res['errors']} {', '.join(res['error_kinds'])} |",
    ]) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--http", type=int, default=100, help="HTTP observers (default 100)")
    ap.add_argument("--ws", type=int, default=100, help="WebSocket observers on one execution (default 100)")
    ap.add_argument("--planners", type=int, default=2, help="clients asking for plans back to back (default 2)")
    ap.add_argument("--plan-time-limit", type=float, default=2.0)
    ap.add_argument("--duration", type=float, default=30.0, help="seconds of load (default 30, at most 300)")
    ap.add_argument("--max-requests", type=int, default=5000, help="per HTTP observer (default 5000)")
    ap.add_argument("--missions", type=int, default=20, help="missions stored before (GET /api/missions lists them)")
    ap.add_argument("--time-scale", type=float, default=60.0)
    ap.add_argument("--max-solves", type=int, default=2)
    ap.add_argument("--max-queue", type=int, default=4)
    ap.add_argument("--out", help="also write the results as a markdown table to this file")
    args = ap.parse_args()
    args.duration = min(max(1.0, args.duration), 300.0)
    args.missions = max(2, args.missions)
    signal.alarm(HARD_STOP_S)  # the last resort: SIGALRM ends this process
    with tempfile.TemporaryDirectory(prefix="pierside-load-") as tmp:
        data = Path(tmp) / "data"
        server = LocalServer(data, TOKEN, Path(tmp) / "server.log",
                             {"PIERSIDE_MAX_SOLVES": str(args.max_solves), "PIERSIDE_MAX_QUEUE": str(args.max_queue)})
        try:
            res = asyncio.run(run(args, server))
        finally:
            server.stop()
    print(json.dumps(res, indent=1))
    md = markdown(res, args)
    print(md)
    if args.out:
        Path(args.out).write_text(md)


if __name__ == "__main__":
    main()
