"""Several servers and workers on one throw-away PostgreSQL (PIERSIDE_CLUSTER=1): two servers
(`python -m pierside.api`) and two `pierside worker`s, all processes of their own on 127.0.0.1.

Plans asked of either server are solved by either worker within their limits; a WebSocket on one
server follows a solve and an execution driven by the other; the server driving an execution is
killed (SIGKILL) and the other finishes it with the events of a run nobody killed; a worker killed
mid-solve leaves no request hanging and no job `doing`; a cancel through either server stops the
solve. About 90 s in all.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pg_cluster
import psycopg
import pytest
from test_server_process import PAPER, ROOT, TOKEN, Server, _step_events, _wait_execution
from websockets.sync.client import connect

from conftest import random_mission
from pierside.execution.sea import Sea
from pierside.execution.simulator import DEFAULT_DT_S, FleetSimulator
from pierside.models.mission import Mission
from pierside.models.plan import PlanDocument

LONG = random_mission(40, 3, seed=1)  # the fleet engine uses its whole limit on it


class WorkerProc:
    """`pierside worker` as a process of its own (its own session: the cleanup takes all it started)."""

    def __init__(self, log: Path, url: str, slots: int = 2) -> None:
        self.log = log
        self.env = {**os.environ, "PIERSIDE_DATABASE_URL": url, "PIERSIDE_WORKER_SLOTS": str(slots),
                    "PYTHONUNBUFFERED": "1"}
        self.proc: subprocess.Popen | None = None

    def start(self) -> WorkerProc:
        self.fh = open(self.log, "ab")  # noqa: SIM115
        self.proc = subprocess.Popen([sys.executable, "-m", "pierside.cli", "worker"], cwd=ROOT, env=self.env,
                                     stdout=self.fh, stderr=subprocess.STDOUT, start_new_session=True)
        return self

    def output(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def solved(self) -> set[str]:
        return {line.split(" plan ")[1].split()[0] for line in self.output().splitlines() if ": plan p-" in line}

    def kill(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(30)

    def cleanup(self) -> None:
        if self.proc is None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(30)
        self.fh.close()


def _children(pid: int) -> set[int]:
    out: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):  # every thread's: a thread started the forkserver
        with contextlib.suppress(OSError):
            out |= {int(x) for x in (task / "children").read_text().split()}
    return out


def _descendants(pid: int) -> set[int]:
    out, todo = set(), [pid]
    while todo:
        kids = _children(todo.pop()) - out
        out |= kids
        todo.extend(kids)
    return out


def _slots(s: Server) -> int:
    return s.request("GET", "/api/health")[1]["planner_load"]["slots"]


def _wait_slots(s: Server, n: int, timeout: float = 90) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if _slots(s) >= n:
            return
        time.sleep(0.3)
    raise AssertionError(f"{n} worker slots not alive within {timeout} s (have {_slots(s)})")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    url = pg_cluster.fresh_database()
    root = tmp_path_factory.mktemp("cluster")
    env = {"PIERSIDE_OPERATOR_TOKEN": TOKEN, "PIERSIDE_DATABASE_URL": url, "PIERSIDE_CLUSTER": "1"}
    servers = [Server(root / f"s{i}" / "data", **env) for i in range(2)]
    for s in servers:
        s.data_dir.parent.mkdir(parents=True)
    workers = [WorkerProc(root / f"worker-{i}.log", url) for i in range(2)]
    try:
        for w in workers:
            w.start()
        for s in servers:
            s.start()
        _wait_slots(servers[0], 4)
        yield url, servers, workers
    finally:
        for p in (*servers, *workers):
            p.cleanup()
        pg_cluster.drop_database(url)


def _plan(s: Server, mid: str, limit: float, engine: str = "fleet") -> tuple[int, dict, float]:
    t0 = time.monotonic()
    status, plan, _ = s.request("POST", f"/api/missions/{mid}/plans", {"engine": engine, "time_limit_s": limit},
                                timeout=limit + 60)
    return status, plan, time.monotonic() - t0


def test_plans_through_either_server_are_solved_by_either_worker_in_time(cluster):
    """Four plans at once, two through each server: four slots on two workers take one each; each
    answer comes within its limit + 0.5 s (queueing included), solved, stored where both servers read it."""
    _, servers, workers = cluster
    mids = [servers[i % 2].request("POST", "/api/missions", {**LONG, "name": f"c-{i}"})[1]["id"] for i in range(4)]
    results: dict[int, tuple[int, dict, float]] = {}

    def ask(i: int) -> None:
        results[i] = _plan(servers[i % 2], mids[i], 3.0)

    threads = [threading.Thread(target=ask, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(120)
    assert sorted(results) == [0, 1, 2, 3]
    for i, (status, plan, took) in results.items():
        assert status == 201, plan
        assert plan["status"] == "solved" and plan["mission_id"] == mids[i], plan
        assert took <= 3.0 + 0.5, (i, took, plan.get("timings_s"))
        # the other server reads the same plan
        assert servers[1 - i % 2].request("GET", f"/api/plans/{plan['id']}")[1]["id"] == plan["id"]
    ids = {plan["id"] for _, plan, _ in results.values()}
    by_worker = [w.solved() & ids for w in workers]
    assert by_worker[0] | by_worker[1] == ids and by_worker[0] and by_worker[1], by_worker


def test_no_worker_slot_free_in_time_is_503_up_front_or_a_timeout(cluster):
    """Past the slots and the queue, a request is refused at once with Retry-After."""
    _, servers, _ = cluster
    mid = servers[0].request("POST", "/api/missions", LONG)[1]["id"]
    answers: list[tuple[int, dict, float]] = []
    threads = [threading.Thread(target=lambda: answers.append(_plan(servers[0], mid, 4.0))) for _ in range(4)]
    for t in threads:
        t.start()
    time.sleep(1.0)  # the four slots taken
    extra: list[tuple[int, dict, float]] = []  # at once: 4 queue, the fifth is refused
    more = [threading.Thread(target=lambda: extra.append(_plan(servers[1], mid, 1.0))) for _ in range(5)]
    for t in more:
        t.start()
        time.sleep(0.05)
    for t in threads + more:
        t.join(60)
    assert [a[0] for a in answers] == [201] * 4
    assert any(status == 503 for status, _, _ in extra), extra
    refused = next(x for x in extra if x[0] == 503)
    assert refused[2] < 2.0  # up front, not after waiting
    # those queued behind four 4 s solves had no slot within their 1 s: answered timeout, in time
    for status, plan, took in extra:
        if status == 201:
            assert plan["status"] in ("timeout", "solved") and took <= 1.0 + 0.5 + 0.5, (plan, took)


def _collect(url: str, stop: callable, into: list[dict], ready: threading.Event) -> None:
    with connect(url, open_timeout=10, close_timeout=2) as ws:
        ready.set()
        while True:
            try:
                m = json.loads(ws.recv(timeout=120))
            except Exception:  # noqa: BLE001 (a timeout, or the socket closed at the end)
                return
            into.append(m)
            if stop(m):
                return


def _ws(s: Server, path: str, stop) -> tuple[threading.Thread, list[dict]]:
    got: list[dict] = []
    ready = threading.Event()
    t = threading.Thread(target=_collect, args=(f"ws://127.0.0.1:{s.port}{path}?token={TOKEN}", stop, got, ready),
                         daemon=True)
    t.start()
    assert ready.wait(15)
    return t, got


def test_a_websocket_on_one_server_follows_a_solve_and_an_execution_of_the_other_which_survives_its_kill(
        cluster, tmp_path):
    url, servers, _ = cluster
    a, b = servers
    mid = b.request("POST", "/api/missions", PAPER)[1]["id"]
    # the solve: asked of B, followed on A
    t, progress = _ws(a, f"/ws/missions/{mid}/progress", lambda m: m["type"] == "done")
    time.sleep(0.3)
    status, plan, _ = _plan(b, mid, 5.0)
    assert status == 201 and plan["status"] == "solved", plan
    t.join(15)
    mine = [m for m in progress if m.get("plan_id") == plan["id"]]
    assert [m["type"] for m in mine][0] == "started" and mine[-1] == {
        "type": "done", "plan_id": plan["id"], "status": "solved", "makespan_s": plan["makespan_s"]}, mine

    # the execution: started through B (B drives it), followed on A
    status, ex, _ = b.request("POST", f"/api/plans/{plan['id']}/executions", {"time_scale": 100, "seed": 1,
                                                                             "sea": "calm"})
    assert status == 201, ex
    eid = ex["id"]
    t, messages = _ws(a, f"/ws/executions/{eid}", lambda m: m["type"] == "done")
    _wait_execution(a, eid, lambda v: v["sim_time_s"] > 600)
    assert any(m["type"] == "event" for m in messages), messages  # B's events, live on A
    time.sleep(2.5)  # a snapshot after the first steps
    with psycopg.connect(url) as conn:
        owner = conn.execute("SELECT owner FROM execution_leases WHERE execution_id = %s", (eid,)).fetchone()[0]
        snap = conn.execute("SELECT state FROM executions WHERE id = %s", (eid,)).fetchone()[0]
    assert owner.startswith("server-")
    snap_t = json.loads(snap)["fleet_state"]["t"]
    # killed just after a step event reached A: the snapshot is older than that event, so the
    # resumed run says it again, and A's socket must not send it twice
    seen = sum(m["type"] == "event" for m in messages)
    t0 = time.monotonic()
    while sum(m["type"] == "event" for m in messages) == seen and time.monotonic() - t0 < 30:
        time.sleep(0.005)
    killed_at = time.monotonic()
    b.kill()
    assert b.proc.returncode == -signal.SIGKILL
    with psycopg.connect(url) as conn:
        status_then = conn.execute("SELECT status FROM executions WHERE id = %s", (eid,)).fetchone()[0]
    assert status_then == "running", "it ended before the kill: nothing to take over"
    # A takes it over within a few seconds (a lease is 5 s) and carries it on from B's snapshot
    while f"execution {eid}: taken over" not in a.output() and time.monotonic() - killed_at < 30:
        time.sleep(0.1)
    took_over_s = time.monotonic() - killed_at
    assert took_over_s < 12, (took_over_s, a.output()[-2000:])
    view = _wait_execution(a, eid, lambda v: v["sim_time_s"] >= snap_t, timeout=10)
    done = _wait_execution(a, eid, lambda v: v["status"] != "running", timeout=120)
    assert done["status"] == "done", done
    t.join(15)
    assert messages[-1]["type"] == "done" and messages[-1]["status"] == "done", messages[-3:]
    status, events, _ = a.request("GET", f"/api/executions/{eid}/events")
    assert status == 200
    assert [e["seq"] for e in events] == list(range(1, len(events) + 1))  # nothing lost, nothing twice
    # and so on A's socket, through the takeover: from B's messages to A's, each once, in order
    live = [m["seq"] for m in messages if m.get("seq") is not None]
    assert live == [e["seq"] for e in events if e["seq"] >= live[0]], live
    mission = Mission.model_validate(a.request("GET", f"/api/missions/{mid}")[1]["mission"])
    ref = FleetSimulator(PlanDocument.model_validate(plan), mission, sea=Sea("calm", 1), seed=1, dt=DEFAULT_DT_S)
    ref.run()
    assert _step_events(events) == _step_events([{"type": "event", **e} for e in ref.drain_events()])
    assert done["discrepancy"] == ref.discrepancy()
    assert view["id"] == eid
    b.start()  # the next test has both servers again


def test_a_worker_killed_mid_solve_leaves_no_request_hanging(cluster):
    url, servers, workers = cluster
    _wait_slots(servers[0], 4)
    mid = servers[0].request("POST", "/api/missions", LONG)[1]["id"]
    result: list[tuple[int, dict, float]] = []
    idle = [_descendants(w.proc.pid) for w in workers]  # the forkserver, multiprocessing's tracker
    t = threading.Thread(target=lambda: result.append(_plan(servers[0], mid, 20.0)), daemon=True)
    t.start()
    # the worker solving it: the one with a new process (its forkserver's child, the solve)
    victim = None
    t0 = time.monotonic()
    while victim is None and time.monotonic() - t0 < 20:
        for w, before in zip(workers, idle, strict=True):
            if _descendants(w.proc.pid) - before:
                victim = w
        time.sleep(0.2)
    assert victim is not None, "no solve started on a worker"
    time.sleep(1.0)
    victim.kill()
    t.join(40)
    assert result, "the request was left hanging"
    status, plan, took = result[0]
    assert status == 201, plan
    # retried on the other worker (enough of its 20 s was left), or answered error: never lost
    assert plan["status"] in ("solved", "timeout", "error"), plan
    assert took <= 20.0 + 0.5 + 1.0, took
    if plan["status"] == "error":
        assert "worker" in plan["message"], plan
    # nothing left `doing` (the survivor marks its job done a moment after the answer went out)
    t0 = time.monotonic()
    while True:
        with psycopg.connect(url) as conn:
            doing = conn.execute("SELECT count(*) FROM procrastinate_jobs WHERE status = 'doing'").fetchone()[0]
        if doing == 0 or time.monotonic() - t0 > 10:
            break
        time.sleep(0.2)
    assert doing == 0
    assert victim.proc.returncode == -signal.SIGKILL and plan["id"] not in victim.solved()
    assert servers[1].request("GET", f"/api/plans/{plan['id']}")[1]["status"] == plan["status"]


def test_a_solve_cancelled_through_the_other_server_stops_its_job(cluster):
    url, servers, _ = cluster
    _wait_slots(servers[0], 2)  # one worker may have been killed before
    mid = servers[0].request("POST", "/api/missions", LONG)[1]["id"]
    result: list[tuple[int, dict, float]] = []
    t = threading.Thread(target=lambda: result.append(_plan(servers[0], mid, 30.0)), daemon=True)
    t.start()
    t0 = time.monotonic()
    pid = None
    while pid is None and time.monotonic() - t0 < 20:
        plans = servers[1].request("GET", f"/api/missions/{mid}/plans")[1]
        pid = next((p["id"] for p in plans if p["status"] == "solving"), None)
        time.sleep(0.2)
    assert pid is not None
    time.sleep(1.0)  # a worker has it
    cancelled_at = time.monotonic()
    status, body, _ = servers[1].request("POST", f"/api/plans/{pid}/cancel")
    assert status == 202, body
    t.join(15)
    assert result, "the request was not answered after its cancel"
    status, plan, _ = result[0]
    assert status == 201 and plan["id"] == pid and plan["status"] == "error", plan
    assert "cancelled" in plan["message"], plan
    assert time.monotonic() - cancelled_at < 10
    t0 = time.monotonic()  # the worker records its job's end a moment after the answer went out
    while True:
        with psycopg.connect(url) as conn:
            row = conn.execute("SELECT status FROM procrastinate_jobs WHERE args->>'plan_id' = %s",
                               (pid,)).fetchone()
        if row is None or row[0] != "doing" or time.monotonic() - t0 > 10:
            break
        time.sleep(0.2)
    assert row is not None and row[0] in ("aborted", "cancelled"), row
    # a plan no longer being solved cannot be cancelled
    assert servers[0].request("POST", f"/api/plans/{pid}/cancel")[0] == 409
