"""Store calls never run on the event loop: a write (SQLite's fsync, a PostgreSQL round trip) held
there would stall every execution, WebSocket and request meanwhile (seen before: executions lagged
behind by seconds while a long history was written). Every store method is watched while a mission
is stored, planned, executed, replanned, listed, replayed and aborted through the HTTP API; a call
made from the thread that runs the event loop fails the test.

Written, it found nine of them on the loop (the mission and plan routes, the planner's placeholder
row); broken once on purpose after the fix (`POST /api/missions` an `async def` again): it failed
naming `create_mission`."""

from __future__ import annotations

import asyncio
import copy
import functools
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from conftest import load_example
from pierside.api.app import create_app
from pierside.config import load_settings
from pierside.store.base import Store

TOKEN = "off-loop-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
# what the Store protocol offers, minus `close` (the lifespan's end, after the loop stops serving)
WATCHED = [n for n in dir(Store) if not n.startswith("_") and callable(getattr(Store, n)) and n != "close"]


def _on_loop() -> bool:
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return False
    return True


@pytest.fixture
def watched(tmp_path: Path) -> Iterator[tuple[TestClient, list[str], list[str]]]:
    settings = load_settings({"PIERSIDE_DATA_DIR": str(tmp_path / "data"), "PIERSIDE_OPERATOR_TOKEN": TOKEN})
    on_loop: list[str] = []
    calls: list[str] = []
    lock = threading.Lock()
    with TestClient(create_app(settings)) as client:
        store = client.app.state.pierside.store

        def watch(name: str, method: Callable[..., Any]) -> Callable[..., Any]:
            @functools.wraps(method)
            def call(*args: Any, **kwargs: Any) -> Any:
                with lock:
                    calls.append(name)
                    if _on_loop():
                        on_loop.append(name)
                return method(*args, **kwargs)
            return call

        # the instance every part of the app was handed: its methods wrapped in place
        for name in WATCHED:
            setattr(store, name, watch(name, getattr(store, name)))
        yield client, calls, on_loop


def _until(client: TestClient, eid: str, pred: Callable[[dict[str, Any]], bool], timeout: float = 60) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        view = client.get(f"/api/executions/{eid}").json()
        if pred(view):
            return view
        time.sleep(0.2)
    raise AssertionError(f"execution {eid} did not get there: {view}")


def test_no_store_call_runs_on_the_event_loop(watched) -> None:
    client, calls, on_loop = watched
    mission = copy.deepcopy(load_example("paper-example.json"))
    mid = client.post("/api/missions", json=mission, headers=AUTH).json()["id"]
    client.put(f"/api/missions/{mid}", json=mission, headers=AUTH).raise_for_status()
    plan = client.post(f"/api/missions/{mid}/plans", json={"engine": "fleet", "time_limit_s": 3}, headers=AUTH).json()
    assert plan["status"] == "solved", plan
    for path in (f"/api/missions/{mid}", f"/api/plans/{plan['id']}", "/api/missions", f"/api/missions/{mid}/plans",
                 f"/api/plans/{plan['id']}/pddl"):
        assert client.get(path).status_code == 200, path
    ex = client.post(f"/api/plans/{plan['id']}/executions", json={"time_scale": 200, "seed": 1, "sea": "calm"},
                     headers=AUTH)
    assert ex.status_code == 201, ex.text
    eid = ex.json()["id"]
    _until(client, eid, lambda v: v["sim_time_s"] > 300)
    re = client.post(f"/api/executions/{eid}/replan", json={"engine": "fleet", "time_limit_s": 2}, headers=AUTH)
    assert re.status_code == 201, re.text
    time.sleep(1.5)  # a snapshot and the events are handed to the writer meanwhile
    assert client.get(f"/api/executions/{eid}/events").status_code == 200
    assert client.get("/api/executions").status_code == 200
    assert client.post(f"/api/executions/{eid}/abort", headers=AUTH).status_code == 200
    _until(client, eid, lambda v: v["status"] != "running")
    assert client.get(f"/api/executions/{eid}?steps=true").status_code == 200
    assert client.delete(f"/api/missions/{mid}", headers=AUTH).status_code in (200, 204)
    # the watch saw the work (it would pass vacuously if the app held another store)
    for name in ("create_mission", "update_mission", "save_plan", "get_plan", "save_execution", "list_events",
                 "delete_mission"):
        assert name in calls, (name, sorted(set(calls)))
    assert on_loop == [], f"store calls on the event loop: {sorted(set(on_loop))}"
