"""Capture the console's test fixtures from a real server: frontend/tests/fixtures/server-messages.json.

Starts `python -m pierside.api` on a free loopback port with a temporary data dir, plans a small
two-vehicle mission (listening to its planning progress), runs it on the simulated fleet at a high
time scale in a rough sea with a low alert threshold (alerts and proposals), replans once with a
task no vehicle can do (`replan_failed`) and once with a new contact (`replanned`), stops one
vehicle (`abandoned`, `stopped`), brings it home (`home`) and lets them run to the end; every
WebSocket message is kept as sent.
The vitest suite (frontend/tests/messages.test.ts) sends each of them through the console's
handlers; tests/test_console_fixtures.py checks each against the server's models.

Run: .venv/bin/python scripts/capture_console_fixtures.py  (takes about a minute)
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import websockets

from pierside.models.execution import (
    EXECUTION_MESSAGES,
    EventMessage,
    VehicleMessage,
    VehicleNoticeKind,
    wire,
)

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "frontend" / "tests" / "fixtures" / "server-messages.json"
TOKEN = "capture-operator-token"

MISSION = {
    "name": "console fixtures",
    "vehicles": [
        {"id": "auv-1", "depot": [-8.704, 41.186], "speed_mps": 1.0, "battery_wh": 700, "move_w": 14,
         "payloads": ["sidescan", "ctd"], "available": True},
        {"id": "auv-2", "depot": [-8.703, 41.187], "speed_mps": 1.0, "battery_wh": 700, "move_w": 14,
         "payloads": ["sidescan", "ctd"], "available": True},
    ],
    "tasks": [
        {"id": "c-1", "type": "sample", "payload": "ctd", "point": [-8.700, 41.1842]},
        {"id": "c-2", "type": "sample", "payload": "ctd", "point": [-8.698, 41.1850]},
        {"id": "c-3", "type": "sample", "payload": "ctd", "point": [-8.699, 41.1880]},
        {"id": "c-4", "type": "sample", "payload": "ctd", "point": [-8.696, 41.1870]},
    ],
}
IMPOSSIBLE = [{"id": "c-edgetech", "type": "sample", "payload": "edgetech", "point": [-8.701, 41.185]}]
CONTACT = [{"id": "c-new", "type": "sample", "payload": "ctd", "point": [-8.697, 41.1860]}]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _call(base: str, method: str, path: str, body: dict[str, Any] | None = None) -> tuple[int, Any]:
    req = urllib.request.Request(base + path, data=None if body is None else json.dumps(body).encode(),
                                 method=method,
                                 headers={"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=120) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())


async def _listen(url: str, into: list[dict[str, Any]], until: str) -> None:
    async with websockets.connect(url) as ws:
        async for raw in ws:
            msg = json.loads(raw)
            into.append(msg)
            if msg.get("type") == until:
                return


async def _capture(base: str, ws_base: str) -> dict[str, list[dict[str, Any]]]:
    status, created = _call(base, "POST", "api/missions", MISSION)
    assert status == 201, created
    mission = created["id"]
    planning: list[dict[str, Any]] = []
    listener = asyncio.create_task(_listen(f"{ws_base}ws/missions/{mission}/progress", planning, "done"))
    await asyncio.sleep(0.5)
    status, plan = await asyncio.to_thread(_call, base, "POST", f"api/missions/{mission}/plans",
                                           {"engine": "auto", "time_limit_s": 3})
    assert status == 201 and plan["status"] == "solved", plan
    await asyncio.wait_for(listener, 30)

    status, ex = _call(base, "POST", f"api/plans/{plan['id']}/executions",
                       {"time_scale": 20, "sea": "rough", "alert_delay_s": 1, "seed": 3})
    assert status == 201, ex
    execution: list[dict[str, Any]] = []
    listener = asyncio.create_task(_listen(f"{ws_base}ws/executions/{ex['id']}", execution, "done"))

    async def kinds() -> set[str]:
        return {m.get("kind", "") for m in execution if m["type"] == "event"}

    while "start" not in await kinds():
        await asyncio.sleep(0.2)
    status, failed = await asyncio.to_thread(_call, base, "POST", f"api/executions/{ex['id']}/replan",
                                             {"time_limit_s": 3, "tasks": IMPOSSIBLE})
    assert status == 201 and failed["status"] != "solved", failed
    status, replanned = await asyncio.to_thread(_call, base, "POST", f"api/executions/{ex['id']}/replan",
                                                {"time_limit_s": 3, "tasks": CONTACT})
    assert status == 201 and replanned["status"] == "solved", replanned
    while "replanned" not in await kinds():
        await asyncio.sleep(0.2)
    await asyncio.sleep(2)
    status, _ = _call(base, "POST", f"api/executions/{ex['id']}/abort", {"vehicles": ["auv-1"]})
    assert status == 200
    # the stopped vehicle brought home (`home`), delivering what it holds
    status, home = await asyncio.to_thread(_call, base, "POST", f"api/executions/{ex['id']}/vehicles/auv-1/home")
    assert status == 200, home
    await asyncio.wait_for(listener, 600)
    # a finished execution, watched: the replayed stream (it ends with the same `done`)
    replay: list[dict[str, Any]] = []
    await asyncio.wait_for(_listen(f"{ws_base}ws/executions/{ex['id']}", replay, "done"), 30)
    return {"planning": planning, "execution": execution, "replay": replay}


def _thin(stream: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Every message but most `state`s (a few times a second): the first, each change of plan or
    status, every 20th and the last are kept, in order."""
    out: list[dict[str, Any]] = []
    states = [i for i, m in enumerate(stream) if m["type"] == "state"]
    keep = {states[0], states[-1], *states[::20]} if states else set()
    last: tuple[str, str] | None = None
    for i, m in enumerate(stream):
        if m["type"] == "state":
            now = (m["plan_id"], m["status"])
            if i not in keep and now == last:
                continue
            last = now
        out.append(m)
    return out


def _supplement(execution_id: str) -> list[dict[str, Any]]:
    """The messages a simulated run of this mission does not produce, built by the server's own
    models and serialisation: a battery running out, and every notice of a real vehicle's link."""
    msgs = [EventMessage(execution_id=execution_id, seq=None, kind="battery_empty", vehicle="auv-1", plan_id=None,
                         actual_s=900.0, sim_time_s=900.0)]
    # what only real vehicles' executions say: the pre-flight check, a stop and an emergency abort
    msgs += [EventMessage(execution_id=execution_id, seq=None, kind=kind, vehicle="auv-1", actual_s=0.0, sim_time_s=0.0,
                          message=text)
             for kind, text in (("preflight", "3 vehicles checked: all pass (confirmed by operator)"),
                                ("stopped", "PlanControl STOP"), ("emergency_abort", "IMC Abort"))]
    for kind in VehicleNoticeKind.__args__:  # type: ignore[attr-defined]
        msgs.append(VehicleMessage(execution_id=execution_id, seq=None, kind=kind, vehicle="auv-1",
                                   system="lauv-noptilus-1", message=f"{kind} (from the vehicle's link)",
                                   t_s=1_700_000_000.0))
    out = [wire(m) for m in msgs]
    for m in out:
        EXECUTION_MESSAGES.validate_python(m)
    return out


def main() -> None:
    port = _free_port()
    with tempfile.TemporaryDirectory(prefix="pierside-capture-") as data:
        env = {**os.environ, "PIERSIDE_HOST": "127.0.0.1", "PIERSIDE_PORT": str(port), "PIERSIDE_DATA_DIR": data,
               "PIERSIDE_OPERATOR_TOKEN": TOKEN}
        env.pop("PIERSIDE_DATABASE_URL", None)
        env.pop("PIERSIDE_IMC_PEERS", None)
        proc = subprocess.Popen([sys.executable, "-m", "pierside.api"], env=env, cwd=str(ROOT))
        try:
            base = f"http://127.0.0.1:{port}/"
            deadline = time.monotonic() + 60
            while True:
                with contextlib.suppress(OSError), urllib.request.urlopen(base + "api/health", timeout=2):
                    break
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise SystemExit("the server did not start")
                time.sleep(0.5)
            captured = asyncio.run(_capture(base, f"ws://127.0.0.1:{port}/"))
        finally:
            proc.terminate()
            proc.wait(timeout=30)
    captured["execution"] = _thin(captured["execution"])
    captured["supplement"] = _supplement(captured["execution"][0]["execution_id"])
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(captured, indent=1) + "\n")
    seen = sorted({m["type"] + (":" + m["kind"] if "kind" in m and m["type"] == "event" else "")
                   for m in captured["execution"]})
    print(f"{OUT}: {sum(len(v) for v in captured.values())} messages; execution types {seen}")


if __name__ == "__main__":
    main()
