"""IMC load: three DUNE vehicles at x5 feeding a real Pierside server that follows an execution on them.

Three real DUNE (lauv-noptilus-1..3, instances 0..2: udp 127.0.0.1:6002..6004, telemetry to
127.0.0.1:6001) each run its part of a plan of CTD samples. The Pierside app (`create_app`, SQLite
in a temporary data dir, PIERSIDE_IMC_PEERS naming the three) is served by uvicorn in this process,
on 127.0.0.1 and a free port; the execution is started through the REST API (fleet imc) and the
executive follows it from the vehicles' telemetry while a client polls GET /api/systems (1 s) and
GET /api/executions/{id} (0.5 s) and reads the execution's WebSocket, as the console does.

Measured on the server's loop, over --duration seconds after a warm-up:
  - event-loop lag: a task sleeping 10 ms, its overshoot, p50 / p99 / max;
  - datagrams received and decoded per second (the link's counters);
  - the socket's receive queue (bytes waiting, /proc/net/udp) and the kernel's drops for it,
    sampled every second (a backlog that grows shows as a rising queue and drops).

    .venv/bin/python bench/imc_load.py [--duration 60] [--mult 5]
    .venv/bin/python bench/imc_load.py --flood 12000 --duration 10   # no DUNE: why a reader thread

`--flood N` compares, without DUNE, the two ways of reading: N datagrams/s of DUNE-like traffic
(99 % unused message ids, the rest EstimatedState / PlanControlState) from one peer, read by an
asyncio DatagramProtocol doing the same header filtering on the loop, then by the `ImcLink`
reader thread; loop lag of each.

Loopback only; every DUNE started here is stopped by its PID at the end.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "backend"))
sys.path.insert(0, str(ROOT / "tests"))

from local import free_port, pct  # noqa: E402

from pierside.execution.imc_link import ImcLink  # noqa: E402

DUNE_DIR = Path(os.environ.get("PIERSIDE_DUNE_DIR", ROOT.parent / "shared" / "dune"))
LINK = ("127.0.0.1", 6001)
VEHICLES = {0: ("lauv-noptilus-1", "noptilus-1", (-8.704, 41.186)),
            1: ("lauv-noptilus-2", "noptilus-2", (-8.7034, 41.1863)),
            2: ("lauv-noptilus-3", "noptilus-3", (-8.7028, 41.1866))}
TOKEN = "imc-load-operator-" + "x" * 16


def start_dune(k: int, mult: float, work: Path) -> subprocess.Popen:
    name, _vid, (lon, lat) = VEHICLES[k]
    cmd = [str(DUNE_DIR / "start-dune"), "--vehicle", name, "--instance", str(k), "--peer", f"{LINK[0]}:{LINK[1]}",
           "--lat", str(lat), "--lon", str(lon), "--mult", str(mult), "--workdir", str(work / f"dune-{k}")]
    with open(work / f"dune-{k}.log", "wb") as log:
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)


def mission() -> dict:
    """Three CTD samples a vehicle, east of its depot (in ~12 m of DUNE's water), long enough to run
    through the measurement at x5."""
    vehicles, tasks = [], []
    for _name, vid, (lon, lat) in VEHICLES.values():
        vehicles.append({"id": vid, "depot": [lon, lat], "speed_mps": 1.0, "battery_wh": 700, "move_w": 14,
                         "payloads": ["ctd"]})
        for j in range(3):
            tasks.append({"id": f"ctd-{vid}-{j}", "type": "sample", "payload": "ctd",
                          "point": [lon + 0.0015 * (j + 1), lat - 0.0006 * (j % 2)]})
    return {"name": "imc-load", "vehicles": vehicles, "tasks": tasks,
            "settings": {"communicate_s": 30, "sample_s": 60}}


async def measure(duration: float, warmup: float, mult: float) -> dict[str, object]:
    import httpx
    import uvicorn
    import websockets

    from pierside.api.app import create_app
    from pierside.config import load_settings

    port = free_port()
    data = Path(tempfile.mkdtemp(prefix="pierside-imc-load-"))
    peers = ",".join(f"127.0.0.1:{6002 + k}" for k in VEHICLES)
    app = create_app(load_settings({"PIERSIDE_DATA_DIR": str(data), "PIERSIDE_OPERATOR_TOKEN": TOKEN,
                                    "PIERSIDE_PORT": str(port), "PIERSIDE_IMC_BIND": f"{LINK[0]}:{LINK[1]}",
                                    "PIERSIDE_IMC_PEERS": peers}))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on"))
    serving = asyncio.create_task(server.serve())
    while not server.started:
        await asyncio.sleep(0.05)
    link = app.state.pierside.imc
    assert link is not None
    lags: list[float] = []
    per_s: list[tuple[int, int]] = []
    queue: list[int] = []
    drops0 = drops1 = None
    ws_messages = [0]
    try:
        async with httpx.AsyncClient(base_url=f"http://127.0.0.1:{port}", timeout=60,
                                     headers={"Authorization": f"Bearer {TOKEN}"}) as client:
            names = {vid: name for name, vid, _ in VEHICLES.values()}
            end_wait = time.monotonic() + 60
            while time.monotonic() < end_wait:
                heard = {x["name"]: x for x in (await client.get("/api/systems")).json()}
                if all(n in heard and heard[n]["op_mode"] == "SERVICE" for n in names.values()):
                    break
                await asyncio.sleep(0.5)
            print(f"systems heard: {sorted(heard)}", flush=True)
            mid = (await client.post("/api/missions", json=mission())).json()["id"]
            plan = (await client.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 2})).json()
            assert plan["status"] == "solved", plan
            eid = None
            for _ in range(8):  # DUNE refuses right after start while its CPU is busy: as an operator, again
                r = await client.post(f"/api/plans/{plan['id']}/executions",
                                      json={"fleet": "imc", "vehicles": names, "time_scale": mult})
                if r.status_code == 201:
                    eid = r.json()["id"]
                    break
                print(f"dispatch: {r.status_code} {r.text}", flush=True)
                await asyncio.sleep(3.0)
            assert eid is not None, "DUNE kept refusing the plan"
            print(f"execution {eid}, planned makespan {plan['makespan_s']:.0f} s", flush=True)
            await asyncio.sleep(warmup)
            stop = time.monotonic() + duration
            drops0 = (link.receive_queue() or {}).get("drops")

            async def sleeper() -> None:
                while time.monotonic() < stop:
                    t0 = time.perf_counter()
                    await asyncio.sleep(0.01)
                    lags.append(time.perf_counter() - t0 - 0.01)

            async def sampler() -> None:
                last = (link.stats["datagrams"], link.stats["decoded"])
                while time.monotonic() < stop:
                    await asyncio.sleep(1.0)
                    now = (link.stats["datagrams"], link.stats["decoded"])
                    per_s.append((now[0] - last[0], now[1] - last[1]))
                    last = now
                    queue.append((link.receive_queue() or {}).get("rx_queue_bytes", 0))

            async def poll(path: str, every: float) -> None:
                while time.monotonic() < stop:
                    (await client.get(path)).raise_for_status()
                    await asyncio.sleep(every)

            async def watch() -> None:
                with contextlib.suppress(Exception):
                    async with websockets.connect(f"ws://127.0.0.1:{port}/ws/executions/{eid}") as ws:
                        while time.monotonic() < stop:
                            with contextlib.suppress(TimeoutError):
                                await asyncio.wait_for(ws.recv(), timeout=max(0.1, stop - time.monotonic()))
                                ws_messages[0] += 1

            await asyncio.gather(sleeper(), sampler(), poll("/api/systems", 1.0),
                                 poll(f"/api/executions/{eid}", 0.5), watch())
            drops1 = (link.receive_queue() or {}).get("drops")
            view = (await client.get(f"/api/executions/{eid}")).json()
            await client.post(f"/api/executions/{eid}/abort")
    finally:
        server.should_exit = True
        await serving
    lags_ms = sorted(x * 1000 for x in lags)
    dg = [a for a, _ in per_s]
    dec = [b for _, b in per_s]
    half = len(queue) // 2
    return {
        "lag_p50_ms": round(pct(lags_ms, 50), 2),
        "lag_p99_ms": round(pct(lags_ms, 99), 2),
        "lag_max_ms": round(lags_ms[-1], 2),
        "lag_samples": len(lags_ms),
        "datagrams_per_s_mean": round(statistics.mean(dg)) if dg else 0,
        "datagrams_per_s_max": max(dg) if dg else 0,
        "decoded_per_s_mean": round(statistics.mean(dec)) if dec else 0,
        "rx_queue_max_bytes": max(queue) if queue else 0,
        "rx_queue_mean_bytes_first_half": round(statistics.mean(queue[:half])) if half else 0,
        "rx_queue_mean_bytes_second_half": round(statistics.mean(queue[half:])) if half else 0,
        "kernel_drops": None if drops0 is None or drops1 is None else drops1 - drops0,
        "ws_messages": ws_messages[0],
        "execution_status": view["status"], "steps_done": view["progress"]["steps_done"],
        "steps_total": view["progress"]["steps_total"], "executive_lag_s": view["lag_s"],
        "systems": len(link.systems),
        "stats": dict(link.stats),
    }


FLOOD_SENDER = r"""
import socket, sys, time, imcpy
rate, secs, dst = float(sys.argv[1]), float(sys.argv[2]), ("127.0.0.1", int(sys.argv[3]))
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", int(sys.argv[4])))
noise = imcpy.EulerAngles(); noise.src = 0x001A
raw = bytearray(imcpy.Packet.serialize(noise)); raw[2:4] = (281).to_bytes(2, "little"); raw = bytes(raw)
es = imcpy.EstimatedState(); es.src = 0x001A; es = bytes(imcpy.Packet.serialize(es))
pcs = imcpy.PlanControlState(); pcs.src = 0x001A; pcs = bytes(imcpy.Packet.serialize(pcs))
t0 = time.perf_counter(); n = 0
while time.perf_counter() - t0 < secs:
    due = int((time.perf_counter() - t0) * rate)
    while n < due:
        n += 1
        s.sendto(es if n % 200 == 0 else (pcs if n % 200 == 100 else raw), dst)
    time.sleep(0.001)
"""


async def _lag_while(secs: float) -> list[float]:
    lags: list[float] = []
    stop = time.monotonic() + secs
    while time.monotonic() < stop:
        t0 = time.perf_counter()
        await asyncio.sleep(0.01)
        lags.append((time.perf_counter() - t0 - 0.01) * 1000)
    return sorted(lags)


async def flood_mode(mode: str, rate: float, secs: float) -> dict[str, object]:
    from pierside.execution.imc_link import HEADER, USED

    sender_port = 6107
    counts = {"datagrams": 0, "decoded": 0}
    transport = link = None
    if mode == "asyncio":
        import imcpy

        class Proto(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
                counts["datagrams"] += 1
                if addr != ("127.0.0.1", sender_port) or len(data) < 22:
                    return
                if HEADER.unpack_from(data)[1] in USED:
                    imcpy.Packet.deserialize(data)
                    counts["decoded"] += 1

        transport, _ = await asyncio.get_running_loop().create_datagram_endpoint(Proto, local_addr=LINK)
    else:
        link = ImcLink(LINK, [("127.0.0.1", sender_port)], 0x4F50)
        await link.start()
    proc = subprocess.Popen([sys.executable, "-c", FLOOD_SENDER, str(rate), str(secs), str(LINK[1]), str(sender_port)])
    try:
        lags = await _lag_while(secs)
    finally:
        proc.terminate()
        proc.wait(5)
        if transport is not None:
            transport.close()
        if link is not None:
            counts = {"datagrams": link.stats["datagrams"], "decoded": link.stats["decoded"]}
            await link.close()
    return {"mode": mode, "lag_p50_ms": round(statistics.median(lags), 2),
            "lag_p99_ms": round(lags[int(0.99 * (len(lags) - 1))], 2), "lag_max_ms": round(lags[-1], 2),
            "datagrams_per_s": round(counts["datagrams"] / secs), "decoded": counts["decoded"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--warmup", type=float, default=8.0)
    ap.add_argument("--mult", type=float, default=5.0)
    ap.add_argument("--flood", type=float, default=0.0, help="no DUNE: N datagrams/s, asyncio vs reader thread")
    a = ap.parse_args()
    if a.flood:
        for mode in ("asyncio", "thread"):
            print(asyncio.run(flood_mode(mode, a.flood, a.duration)), flush=True)
        return 0
    if not (DUNE_DIR / "start-dune").is_file():
        print(f"DUNE is not at {DUNE_DIR}", file=sys.stderr)
        return 2
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # fail early, before starting anything
        s.bind(LINK)
    work = Path(tempfile.mkdtemp(prefix="pierside-imc-load-dune-"))
    procs: list[subprocess.Popen] = []
    load0 = os.getloadavg()
    try:
        for k in VEHICLES:
            procs.append(start_dune(k, a.mult, work))
        res = asyncio.run(measure(a.duration, a.warmup, a.mult))
    finally:
        for p in procs:
            p.terminate()
        for p in procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(15)
            if p.poll() is None:
                p.kill()
                p.wait(5)
    print(f"three DUNE at x{a.mult:g} and the server in one process, {a.duration:g} s, on {os.cpu_count()} cores; "
          f"load average before {load0[0]:.1f}, after {os.getloadavg()[0]:.1f}")
    for k, v in res.items():
        print(f"  {k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
