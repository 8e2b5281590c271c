"""IMC load: DUNE vehicles at x5 feeding one `ImcLink` in a process with an asyncio loop.

Three vehicles' traffic on one link: two real DUNE (lauv-noptilus-1 and -2, instances 3 and 4,
udp 6005/6006: this machine allows at most two DUNE at once, and these instance numbers are the
only ones free for this bench) running a plan each, and a third vehicle, lauv-noptilus-3, whose
datagrams are DUNE-1's own, relayed as they come by a separate process that re-addresses them
(src 0x001C, sent from 127.0.0.1:6108): the link sees three vehicles' datagrams at DUNE's real
rate and burstiness. (The relay costs less CPU than a third DUNE would; the link's work is the same.)

Measured in the link's process, over --duration seconds after a warm-up:
  - event-loop lag: a task sleeping 10 ms, its overshoot, p50 / p99 / max;
  - datagrams received and decoded per second (the link's counters);
  - the socket's receive queue (bytes waiting, /proc/net/udp) and the kernel's drops for it.

    .venv/bin/python bench/imc_load.py [--duration 60] [--mult 5]
    .venv/bin/python bench/imc_load.py --flood 12000 --duration 10   # no DUNE: why a reader thread

`--flood N` compares, without DUNE, the two ways of reading: N datagrams/s of DUNE-like traffic
(99 % unused message ids, the rest EstimatedState / PlanControlState) from one peer, read by an
asyncio DatagramProtocol doing the same header filtering on the loop, then by the `ImcLink`
reader thread; loop lag of each.

Loopback only; every process started here is stopped by its PID at the end.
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

from pierside.core.planner import plan_mission  # noqa: E402
from pierside.execution.fleet import FleetOptions  # noqa: E402
from pierside.execution.imc_fleet import ImcFleet  # noqa: E402
from pierside.execution.imc_link import ImcLink  # noqa: E402
from pierside.models.mission import Mission  # noqa: E402

DUNE_DIR = Path(os.environ.get("PIERSIDE_DUNE_DIR", ROOT.parent / "shared" / "dune"))
LINK = ("127.0.0.1", 6101)
RELAY_IN = ("127.0.0.1", 6109)  # DUNE-1 sends a copy here
RELAY_OUT = ("127.0.0.1", 6108)  # ... and the relay sends it on from here, as a third vehicle
STARTS = {3: (-8.704, 41.186), 4: (-8.7034, 41.1863)}

RELAY = r"""
import socket, struct, sys, imcpy
USED = {151, 5, 350, 560, 500, 559, 279}  # not LogBookEntry (103): its text names DUNE-1; dropped here
inp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); inp.bind(("127.0.0.1", int(sys.argv[1])))
out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); out.bind(("127.0.0.1", int(sys.argv[2])))
dst = ("127.0.0.1", int(sys.argv[3]))
while True:
    data, _ = inp.recvfrom(65535)
    b = bytearray(data)
    if len(b) < 22 or struct.unpack_from("<H", b, 2)[0] == 103:
        continue
    if struct.unpack_from("<H", b, 2)[0] in USED:   # decoded by the link: a valid message of its own
        try:
            m = imcpy.Packet.deserialize(data); m.src = 0x001C
            b = bytearray(imcpy.Packet.serialize(m))
        except Exception:
            continue
    else:                                           # skipped on its header: re-addressed only
        b[14:16] = struct.pack("<H", 0x001C)
    try:
        out.sendto(bytes(b), dst)
    except OSError:
        pass
"""


def start_dune(k: int, name: str, mult: float, work: Path, extra_peer: tuple[str, int] | None) -> subprocess.Popen:
    lon, lat = STARTS[k]
    cmd = [str(DUNE_DIR / "start-dune"), "--vehicle", name, "--instance", str(k), "--peer", f"{LINK[0]}:{LINK[1]}",
           "--lat", str(lat), "--lon", str(lon), "--mult", str(mult), "--workdir", str(work / f"dune-{k}")]
    if extra_peer:
        cmd += ["--peer", f"{extra_peer[0]}:{extra_peer[1]}"]
    return subprocess.Popen(cmd, stdout=open(work / f"dune-{k}.log", "wb"), stderr=subprocess.STDOUT)


def mission() -> Mission:
    vehicles, tasks = [], []
    for i, (lon, lat) in enumerate(STARTS.values(), start=1):
        vehicles.append({"id": f"noptilus-{i}", "depot": [lon, lat], "speed_mps": 1.0, "battery_wh": 700,
                         "move_w": 14, "payloads": ["ctd"]})
        for j in range(3):
            tasks.append({"id": f"ctd-{i}-{j}", "type": "sample", "payload": "ctd",
                          "point": [lon + 0.0015 * (j + 1), lat - 0.0006 * (j % 2)]})
    return Mission.model_validate({"name": "imc-load", "vehicles": vehicles, "tasks": tasks,
                                   "settings": {"communicate_s": 30, "sample_s": 60}})


async def measure(duration: float, warmup: float, mult: float) -> dict[str, object]:
    link = ImcLink(LINK, [("127.0.0.1", 6005), ("127.0.0.1", 6006), RELAY_OUT], 0x4F50)
    await link.start()
    lags: list[float] = []
    per_s: list[tuple[int, int]] = []
    queue_max, drops0, drops1 = 0, None, None
    try:
        end_wait = time.monotonic() + 40
        while len(link.systems) < 3 and time.monotonic() < end_wait:
            await asyncio.sleep(0.2)
        print(f"systems heard: {sorted(s.name for s in link.systems.values())}", flush=True)
        m = mission()
        plan = plan_mission(m, engine="fleet", time_limit_s=1.0, mission_id="imc-load").plan
        fleet = None
        for _ in range(8):  # DUNE refuses right after start while its CPU is busy: as an operator, again
            try:
                fleet = ImcFleet(plan, m, FleetOptions(kind="imc", time_scale=mult, bindings={
                    "noptilus-1": "lauv-noptilus-1", "noptilus-2": "lauv-noptilus-2"}), link)
                await fleet.dispatch()
                break
            except Exception as e:  # noqa: BLE001 - a refusal or not heard yet: say it and try again
                print(f"dispatch: {e}", flush=True)
                await asyncio.sleep(3.0)
        await asyncio.sleep(warmup)
        stop = time.monotonic() + duration
        q = link.receive_queue() or {}
        drops0 = q.get("drops")

        async def sleeper() -> None:
            while time.monotonic() < stop:
                t0 = time.perf_counter()
                await asyncio.sleep(0.01)
                lags.append(time.perf_counter() - t0 - 0.01)

        async def sampler() -> None:
            nonlocal queue_max
            last = (link.stats["datagrams"], link.stats["decoded"])
            while time.monotonic() < stop:
                await asyncio.sleep(1.0)
                now = (link.stats["datagrams"], link.stats["decoded"])
                per_s.append((now[0] - last[0], now[1] - last[1]))
                last = now
                q = link.receive_queue() or {}
                queue_max = max(queue_max, q.get("rx_queue_bytes", 0))
                if fleet is not None:
                    fleet.advance(0.0, 0.0)
                    fleet.vehicle_views()

        await asyncio.gather(sleeper(), sampler())
        q = link.receive_queue() or {}
        drops1 = q.get("drops")
        if fleet is not None:
            fleet.advance(0.0, 0.0)
            await fleet.hold()
    finally:
        await link.close()
    lags_ms = sorted(x * 1000 for x in lags)
    dg = [a for a, _ in per_s]
    dec = [b for _, b in per_s]
    return {
        "lag_p50_ms": round(statistics.median(lags_ms), 2),
        "lag_p99_ms": round(lags_ms[int(0.99 * (len(lags_ms) - 1))], 2),
        "lag_max_ms": round(lags_ms[-1], 2),
        "lag_samples": len(lags_ms),
        "datagrams_per_s_mean": round(statistics.mean(dg)) if dg else 0,
        "datagrams_per_s_max": max(dg) if dg else 0,
        "decoded_per_s_mean": round(statistics.mean(dec)) if dec else 0,
        "rx_queue_max_bytes": queue_max,
        "kernel_drops": None if drops0 is None or drops1 is None else drops1 - drops0,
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
    for port in (LINK[1], RELAY_IN[1], RELAY_OUT[1]):  # fail early, before starting anything
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", port))
    work = Path(tempfile.mkdtemp(prefix="pierside-imc-load-"))
    procs: list[subprocess.Popen] = []
    try:
        procs.append(subprocess.Popen([sys.executable, "-c", RELAY, str(RELAY_IN[1]), str(RELAY_OUT[1]), str(LINK[1])]))
        procs.append(start_dune(3, "lauv-noptilus-1", a.mult, work, RELAY_IN))
        procs.append(start_dune(4, "lauv-noptilus-2", a.mult, work, None))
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
    print(f"three vehicles at x{a.mult:g} (two DUNE + one relayed), {a.duration:g} s, on {os.cpu_count()} cores")
    for k, v in res.items():
        print(f"  {k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
