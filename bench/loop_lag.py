"""Event-loop lag of the server with executions running on PostgreSQL (docs/load.md).

The app runs in this process under uvicorn, on 127.0.0.1 and a free port, against a throw-away
PostgreSQL (tests/pg_cluster.py: initdb in a temporary directory, loopback only) or the one given
by --database-url. The store is given a history first: one execution run to its end, copied
--history times (finished executions with their whole state). Then --executions executions of
the paper's example run at once (time scale --time-scale, seeds 1..N, realistic sea) for
--duration seconds, while a client lists GET /api/executions every 0.5 s and asks
GET /api/plans/{id}/evaluate?runs=1 every 2 s, and one WebSocket per execution (connected before) is read.

Lag: a task on the server's own loop sleeps 10 ms again and again; the lag is how much later than
asked it wakes (anything that holds the loop, a store call or a JSON parse, shows there). The
client shares the loop and the machine, so the figures are an upper bound for the server alone.

    .venv/bin/python bench/loop_lag.py                      # 10 executions, 30 s, 200 finished in history
    .venv/bin/python bench/loop_lag.py --executions 20 --duration 60
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

import httpx
import uvicorn
import websockets
from local import free_port, pct

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
TOKEN = "loop-lag-operator-" + "x" * 16
AUTH = {"Authorization": f"Bearer {TOKEN}"}
SAMPLE_S = 0.010


async def sample_lag(until: float, out: list[float]) -> None:
    while time.monotonic() < until:
        t = time.perf_counter()
        await asyncio.sleep(SAMPLE_S)
        out.append(time.perf_counter() - t - SAMPLE_S)


async def poll(client: httpx.AsyncClient, path: str, every_s: float, until: float, out: list[float]) -> None:
    while time.monotonic() < until:
        t = time.perf_counter()
        r = await client.get(path)
        r.raise_for_status()
        out.append(time.perf_counter() - t)
        await asyncio.sleep(every_s)


async def watch(ws, until: float, counts: list[int]) -> None:
    n = 0
    with contextlib.suppress(Exception):
        while time.monotonic() < until:
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(ws.recv(), timeout=max(0.1, until - time.monotonic()))
                n += 1
    counts.append(n)


async def wait_status(client: httpx.AsyncClient, eid: str, timeout_s: float = 300) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        v = (await client.get(f"/api/executions/{eid}")).json()
        if v["status"] != "running":
            return v
        await asyncio.sleep(0.2)
    raise SystemExit(f"execution {eid} did not end")


async def run(args: argparse.Namespace, database_url: str) -> dict:
    from conftest import load_example
    from pierside.api.app import create_app
    from pierside.config import load_settings

    port = free_port()
    data = Path(tempfile.mkdtemp(prefix="pierside-lag-"))
    app = create_app(load_settings({"PIERSIDE_DATA_DIR": str(data), "PIERSIDE_OPERATOR_TOKEN": TOKEN,
                                    "PIERSIDE_DATABASE_URL": database_url, "PIERSIDE_PORT": str(port)}))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on"))
    serving = asyncio.create_task(server.serve())
    while not server.started:
        await asyncio.sleep(0.05)
    try:
        async with httpx.AsyncClient(base_url=f"http://127.0.0.1:{port}", headers=AUTH, timeout=120) as client:
            mid = (await client.post("/api/missions", json=load_example("paper-example.json"))).json()["id"]
            plan = (await client.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 5})).json()
            assert plan["status"] == "solved", plan
            # history: one finished execution, copied
            first = (await client.post(f"/api/plans/{plan['id']}/executions", json={"time_scale": 10000})).json()
            await wait_status(client, first["id"])
            store = app.state.pierside.store
            rec = await asyncio.to_thread(store.get_execution, first["id"])
            state_bytes = len(json.dumps(rec.state))
            for i in range(args.history):
                await asyncio.to_thread(store.save_execution,
                                        dataclasses.replace(rec, id=f"x-history-{i:04d}",
                                                            created_at=f"2026-01-01T00:00:{i % 60:02d}"))
            eids = []
            for seed in range(1, args.executions + 1):
                r = await client.post(f"/api/plans/{plan['id']}/executions",
                                      json={"time_scale": args.time_scale, "seed": seed})
                assert r.status_code == 201, r.text
                eids.append(r.json()["id"])
            async with contextlib.AsyncExitStack() as sockets:
                # connected before the measurement: what is measured is the executions, not the handshakes
                wss = [await sockets.enter_async_context(websockets.connect(f"ws://127.0.0.1:{port}/ws/executions/{e}"))
                       for e in eids]
                await asyncio.sleep(1.0)
                until = time.monotonic() + args.duration
                lag: list[float] = []
                listing: list[float] = []
                evaluating: list[float] = []
                counts: list[int] = []
                await asyncio.gather(
                    sample_lag(until, lag),
                    poll(client, "/api/executions", 0.5, until, listing),
                    poll(client, f"/api/plans/{plan['id']}/evaluate?runs=1", 2.0, until, evaluating),
                    *(watch(ws, until, counts) for ws in wss))
            views = [(await client.get(f"/api/executions/{eid}")).json() for eid in eids]
            for eid in eids:
                await client.post(f"/api/executions/{eid}/abort")
    finally:
        server.should_exit = True
        await serving
    return {
        "executions": args.executions, "history": args.history, "state_kib": round(state_bytes / 1024, 1),
        "duration_s": args.duration, "lag_samples": len(lag),
        "lag_ms": {p: round(pct(lag, p) * 1000, 1) for p in (50, 90, 99)} | {"max": round(max(lag) * 1000, 1)},
        "list_ms": {p: round(pct(listing, p) * 1000, 1) for p in (50, 99)},
        "evaluate_ms": {p: round(pct(evaluating, p) * 1000, 1) for p in (50, 99)},
        "ws_messages_per_s": round(sum(counts) / args.duration, 1),
        "lag_s_reported": max(v["lag_s"] for v in views),
        "sim_time_s": [v["sim_time_s"] for v in views][:3],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--executions", type=int, default=10)
    ap.add_argument("--history", type=int, default=200)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--time-scale", type=float, default=60.0)
    ap.add_argument("--database-url", default=None, help="default: a throw-away PostgreSQL on 127.0.0.1")
    args = ap.parse_args()
    args.executions = max(1, min(args.executions, 32))
    args.history = max(0, min(args.history, 5000))
    args.duration = max(5.0, min(args.duration, 300.0))
    url = args.database_url
    if url is None:
        import pg_cluster

        url = pg_cluster.fresh_database()
    print(json.dumps(asyncio.run(run(args, url)), indent=2))


if __name__ == "__main__":
    main()
