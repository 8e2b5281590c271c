"""A real server: `python -m pierside.api` as a subprocess on 127.0.0.1 and a free port, killed with
SIGKILL and started again. Nothing here talks to anything but 127.0.0.1."""

from __future__ import annotations

import contextlib
import http.client
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pg_cluster
import pytest

from conftest import load_example, random_mission
from pierside.execution.sea import Sea
from pierside.execution.simulator import DEFAULT_DT_S, FleetSimulator
from pierside.models.mission import Mission
from pierside.models.plan import PlanDocument
from pierside.store import open_store

ROOT = Path(__file__).resolve().parents[1]
PAPER = load_example("paper-example.json")
HARD = random_mission(40, 3, seed=1)
TOKEN = "server-test-token-" + "k" * 20


class Server:
    def __init__(self, data_dir: Path, **env: str) -> None:
        self.data_dir = data_dir
        self.port = pg_cluster.free_port()
        self.env = {**os.environ, "PIERSIDE_HOST": "127.0.0.1", "PIERSIDE_PORT": str(self.port),
                    "PIERSIDE_DATA_DIR": str(data_dir), "PYTHONUNBUFFERED": "1", **env}
        for k in [k for k, v in self.env.items() if v is None]:
            del self.env[k]
        self.proc: subprocess.Popen | None = None
        self.log = data_dir.parent / f"server-{self.port}.log"
        self.token = env.get("PIERSIDE_OPERATOR_TOKEN")

    def start(self, wait: bool = True) -> Server:
        self.port = pg_cluster.free_port()
        self.env["PIERSIDE_PORT"] = str(self.port)
        self.log_fh = open(self.log, "wb")  # noqa: SIM115
        # a session of its own: the cleanup can always take every process it started
        self.proc = subprocess.Popen([sys.executable, "-m", "pierside.api"], cwd=ROOT, env=self.env,
                                     stdout=self.log_fh, stderr=subprocess.STDOUT, start_new_session=True)
        if wait:
            self.wait_healthy()
        return self

    def output(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""

    def wait_healthy(self, timeout: float = 60) -> None:
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if self.proc.poll() is not None:
                raise AssertionError(f"server exited with {self.proc.returncode}:\n{self.output()}")
            try:
                if self.request("GET", "/api/health", timeout=2)[0] == 200:
                    return
            except OSError:
                pass
            time.sleep(0.2)
        raise AssertionError(f"server not healthy within {timeout} s:\n{self.output()}")

    def request(self, method: str, path: str, body: object = None, *, auth: bool = True,
                timeout: float = 60, raw: bytes | None = None) -> tuple[int, dict | list | str, dict]:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=timeout)
        headers = {"content-type": "application/json"}
        if auth and self.token:
            headers["authorization"] = f"Bearer {self.token}"
        data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
        try:
            conn.request(method, path, body=data, headers=headers)
            r = conn.getresponse()
            text = r.read().decode(errors="replace")
            try:
                parsed: dict | list | str = json.loads(text)
            except ValueError:
                parsed = text
            return r.status, parsed, {k.lower(): v for k, v in r.getheaders()}
        finally:
            conn.close()

    def descendants(self) -> set[int]:
        out: set[int] = set()
        todo = [self.proc.pid]
        while todo:
            pid = todo.pop()
            for task in Path(f"/proc/{pid}/task").glob("*"):
                try:
                    kids = {int(x) for x in (task / "children").read_text().split()}
                except OSError:
                    continue
                todo.extend(kids - out)
                out |= kids
        return out

    def kill(self) -> None:
        """SIGKILL the server process alone, as a crash would."""
        if self.proc and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(30)
        self.log_fh.close()

    def cleanup(self) -> None:
        if self.proc is None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(30)
        if not self.log_fh.closed:
            self.log_fh.close()


@pytest.fixture
def servers(tmp_path):
    made: list[Server] = []

    def make(**env: str) -> Server:
        s = Server(tmp_path / "data", **env)
        made.append(s)
        return s

    yield make
    for s in made:
        s.cleanup()


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (OSError, IndexError):
        return False


def _wait_solving(s: Server, mid: str, timeout: float = 30) -> str:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        status, plans, _ = s.request("GET", f"/api/missions/{mid}/plans")
        assert status == 200
        solving = [p["id"] for p in plans if p["status"] == "solving"]
        if solving:
            return solving[0]
        time.sleep(0.2)
    raise AssertionError("no solve started")


@pytest.fixture(params=["sqlite", "postgres"])
def db_env(request):
    if request.param == "sqlite":
        yield {}
        return
    url = pg_cluster.fresh_database()
    yield {"PIERSIDE_DATABASE_URL": url}
    pg_cluster.drop_database(url)


def test_restart_keeps_missions_plans_and_the_generated_token(servers, db_env, tmp_path):
    s = servers(**db_env).start()
    out = s.output()
    m = re.search(r"operator token \(generated, kept in (.+?)/operator-token\): (\S+)", out)
    assert m, out
    token = m.group(2)
    assert (tmp_path / "data" / "operator-token").read_text().strip() == token
    assert oct((tmp_path / "data" / "operator-token").stat().st_mode & 0o777) == "0o600"
    s.token = token
    status, created, _ = s.request("POST", "/api/missions", PAPER)
    assert status == 201
    mid = created["id"]
    status, plan, _ = s.request("POST", f"/api/missions/{mid}/plans", {"engine": "fleet", "time_limit_s": 1})
    assert status == 201 and plan["status"] == "solved"
    assert s.request("POST", "/api/missions", PAPER, auth=False)[0] == 401
    s.kill()

    s.start()
    again = s.output()
    # printed once, when generated; read back from the file on a restart, it is never printed again
    assert out.count(token) == 1, out
    assert token not in again and "generated" not in again, again
    assert "kept in" in again and "operator-token" in again, again
    assert s.request("GET", f"/api/missions/{mid}")[1]["mission"] == created["mission"]
    assert s.request("GET", f"/api/plans/{plan['id']}")[1] == plan
    assert [p["id"] for p in s.request("GET", f"/api/missions/{mid}/plans")[1]] == [plan["id"]]
    # the kept token still works after the restart
    assert s.request("DELETE", f"/api/missions/{mid}")[0] == 204


def _websocket_with_query_token(port: int, path: str) -> bytes:
    """A WebSocket handshake the way the console makes it (token in the query), then a close."""
    import base64
    import socket

    key = base64.b64encode(os.urandom(16)).decode()
    with socket.create_connection(("127.0.0.1", port), timeout=10) as sock:
        sock.sendall((f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                      f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n")
                     .encode())
        head = sock.recv(4096)
        with contextlib.suppress(OSError):
            sock.sendall(b"\x88\x82" + b"\x00\x00\x00\x00" + b"\x03\xe8")  # close, code 1000, zero mask
    return head


def test_a_given_token_appears_in_no_output_of_the_server(servers, tmp_path):
    """PIERSIDE_OPERATOR_TOKEN set: across two starts, requests that carry it in the header and in a
    WebSocket's query, and a request with a wrong token, the token is nowhere in what the server writes."""
    s = servers(PIERSIDE_OPERATOR_TOKEN=TOKEN).start()
    status, created, _ = s.request("POST", "/api/missions", PAPER)
    assert status == 201
    assert s.request("GET", f"/api/missions/{created['id']}?token={TOKEN}")[0] == 200
    head = _websocket_with_query_token(s.port, f"/ws/missions/{created['id']}/progress?token={TOKEN}")
    assert head.startswith(b"HTTP/1.1 101"), head
    s.token = TOKEN[:-1] + "x"
    assert s.request("POST", "/api/missions", PAPER)[0] == 401
    s.token = TOKEN
    time.sleep(0.5)  # let the access log lines out
    s.kill()
    first = s.output()
    s.start()
    assert s.request("GET", "/api/health")[0] == 200
    s.kill()
    second = s.output()
    assert "from PIERSIDE_OPERATOR_TOKEN" in first and "from PIERSIDE_OPERATOR_TOKEN" in second
    # the lines that would carry it are there, redacted
    assert "token=[redacted]" in first and "WebSocket" in first, first
    for out in (first, second):
        assert TOKEN not in out, out
        assert TOKEN[:12] not in out, out
    assert not (tmp_path / "data" / "operator-token").exists()


def test_sigkill_mid_solve_marks_the_plan_interrupted(servers, tmp_path):
    s = servers(PIERSIDE_OPERATOR_TOKEN=TOKEN).start()
    mid = s.request("POST", "/api/missions", HARD)[1]["id"]
    errors: list[BaseException] = []

    def solve() -> None:
        try:
            s.request("POST", f"/api/missions/{mid}/plans", {"engine": "lpg", "time_limit_s": 120}, timeout=200)
        except BaseException as e:  # noqa: BLE001 (the server dies under it: expected)
            errors.append(e)

    t = threading.Thread(target=solve, daemon=True)
    t.start()
    pid = _wait_solving(s, mid)
    # wait for LPG to be running under the server (server -> forkserver -> solve -> lpg)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 30 and len(s.descendants()) < 3:
        time.sleep(0.2)
    family = s.descendants()
    assert len(family) >= 3, family
    s.kill()
    t.join(30)
    assert errors, "the request should have lost its server"
    # nothing the server started outlives it: forkserver, the solve and LPG all go
    t0 = time.monotonic()
    while time.monotonic() - t0 < 20 and any(_alive(p) for p in family):
        time.sleep(0.2)
    assert not [p for p in family if _alive(p)], "processes outlived the killed server"

    s.start()
    status, plan, _ = s.request("GET", f"/api/plans/{pid}")
    assert status == 200, plan
    assert plan["status"] == "error" and "interrupted" in plan["message"]
    assert [p["status"] for p in s.request("GET", f"/api/missions/{mid}/plans")[1]] == ["error"]


def test_concurrent_plan_requests_are_all_answered(servers):
    # four slots: a queued request spends its wait out of its own limit (by design), and a CI run
    # once left a queued LPG-TD no time for its first plan; the test is about serving all at once
    s = servers(PIERSIDE_OPERATOR_TOKEN=TOKEN, PIERSIDE_MAX_SOLVES="4").start()
    mids = [s.request("POST", "/api/missions", {**PAPER, "name": f"c-{i}"})[1]["id"] for i in range(4)]
    results: dict[int, tuple] = {}

    def solve(i: int) -> None:
        engine = "lpg" if i % 2 else "fleet"
        results[i] = s.request("POST", f"/api/missions/{mids[i]}/plans", {"engine": engine, "time_limit_s": 8},
                               timeout=120)

    threads = [threading.Thread(target=solve, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    # the event loop keeps serving while the solves run
    time.sleep(0.5)
    t0 = time.monotonic()
    status, health, _ = s.request("GET", "/api/health", timeout=10)
    assert status == 200 and time.monotonic() - t0 < 5
    for t in threads:
        t.join(120)
    assert sorted(results) == [0, 1, 2, 3]
    for i, (status, plan, _) in results.items():
        assert status == 201, plan
        assert plan["status"] == "solved" and plan["mission_id"] == mids[i]
        assert plan["engine"] == ("lpg" if i % 2 else "fleet")
    assert len({plan["id"] for _, plan, _ in results.values()}) == 4


def test_over_capacity_answers_503_with_retry_after(servers):
    s = servers(PIERSIDE_OPERATOR_TOKEN=TOKEN, PIERSIDE_MAX_SOLVES="1", PIERSIDE_MAX_QUEUE="0").start()
    hard = s.request("POST", "/api/missions", HARD)[1]["id"]
    easy = s.request("POST", "/api/missions", PAPER)[1]["id"]
    t = threading.Thread(target=lambda: s.request("POST", f"/api/missions/{hard}/plans",
                                                  {"engine": "lpg", "time_limit_s": 60}, timeout=120), daemon=True)
    t.start()
    pid = _wait_solving(s, hard)
    status, body, headers = s.request("POST", f"/api/missions/{easy}/plans", {"engine": "fleet", "time_limit_s": 1})
    assert status == 503 and int(headers["retry-after"]) >= 1, body
    assert s.request("GET", f"/api/missions/{easy}/plans")[1] == []
    assert s.request("POST", f"/api/plans/{pid}/cancel")[0] == 202
    t.join(30)
    assert s.request("GET", f"/api/plans/{pid}")[1]["status"] == "error"


def test_non_loopback_host_without_a_token_refuses_to_start(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PIERSIDE_OPERATOR_TOKEN"}
    env.update(PIERSIDE_HOST="0.0.0.0", PIERSIDE_PORT=str(pg_cluster.free_port()),
               PIERSIDE_DATA_DIR=str(tmp_path / "data"))
    r = subprocess.run([sys.executable, "-m", "pierside.api"], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode != 0
    assert "refusing to serve on 0.0.0.0" in r.stderr + r.stdout
    assert "Serving" not in r.stdout and not (tmp_path / "data" / "operator-token").exists()


def test_raw_traversal_paths_on_the_real_server(servers, tmp_path):
    dist = tmp_path / "dist"
    dist.mkdir()
    (dist / "index.html").write_text("<!doctype html><title>console</title>")
    (tmp_path / "secret.txt").write_text("TOP-SECRET-xyz")
    s = servers(PIERSIDE_OPERATOR_TOKEN=TOKEN, PIERSIDE_FRONTEND_DIST=str(dist)).start()
    assert s.request("GET", "/")[0] == 200
    for raw in ("/../../etc/passwd", "/../secret.txt", "/%2e%2e/secret.txt", "/%2e%2e/%2e%2e/etc/passwd",
                "/..%2fsecret.txt", "/%2e%2e%2f%2e%2e%2fetc%2fpasswd", "/./../secret.txt", "//etc/passwd",
                "/..%5csecret.txt", "/%252e%252e/secret.txt"):
        status, body, _ = s.request("GET", raw, auth=False)
        assert status in (400, 404), (raw, status)
        assert "TOP-SECRET" not in str(body) and "root:" not in str(body), raw


def _wait_execution(s: Server, eid: str, pred, timeout: float = 120) -> dict:
    t0 = time.monotonic()
    cur: dict = {}
    while time.monotonic() - t0 < timeout:
        cur = s.request("GET", f"/api/executions/{eid}")[1]
        if pred(cur):
            return cur
        time.sleep(0.3)
    raise AssertionError(f"execution {eid} not there within {timeout} s: {cur}")


def _step_events(events: list[dict]) -> list[tuple]:
    return [(e["kind"], e.get("vehicle"), e.get("step"), e["actual_s"], e.get("delta_s"))
            for e in events if e["type"] == "event"]


def test_sigkill_mid_execution_resumes_it_to_the_same_end(servers, tmp_path):
    """SIGKILL mid-execution, restart: it goes on from its last snapshot to `done`, and its events and
    discrepancy are those of the same seed run without a kill (nothing lost, nothing said twice)."""
    s = servers(PIERSIDE_OPERATOR_TOKEN=TOKEN).start()
    mid = s.request("POST", "/api/missions", PAPER)[1]["id"]
    for _ in range(3):  # a loaded machine may time a solve out: this test is about the execution
        plan = s.request("POST", f"/api/missions/{mid}/plans", {"engine": "fleet", "time_limit_s": 5})[1]
        if plan["status"] == "solved":
            break
    assert plan["status"] == "solved", plan
    status, ex, _ = s.request("POST", f"/api/plans/{plan['id']}/executions", {"time_scale": 100, "seed": 1,
                                                                              "sea": "calm"})
    assert status == 201, ex
    eid = ex["id"]
    seen = _wait_execution(s, eid, lambda v: v["sim_time_s"] > 600)["sim_time_s"]
    time.sleep(2.5)  # at least one snapshot after the first steps
    s.kill()
    store = open_store(tmp_path / "data")
    try:
        killed = store.get_execution(eid)
        events_before = store.list_events(eid)
    finally:
        store.close()
    assert killed.status == "running" and events_before, "nothing was persisted while it ran"
    snapshot_seq = killed.state["seq"]

    s.start()
    # a resume, not a re-run from t = 0 with the same seed (whose events would be the same): the
    # first view after the restart is already at the snapshot's time
    snap_t = killed.state["fleet_state"]["t"]
    assert snap_t > 0
    first = s.request("GET", f"/api/executions/{eid}")[1]
    assert first["sim_time_s"] >= snap_t - 1e-6, (first["sim_time_s"], snap_t)
    done = _wait_execution(s, eid, lambda v: v["status"] != "running")
    assert done["status"] == "done", done
    assert done["sim_time_s"] > seen
    status, events, _ = s.request("GET", f"/api/executions/{eid}/events")
    assert status == 200
    assert [e["seq"] for e in events] == list(range(1, len(events) + 1))
    # what was stored up to the snapshot is kept as it was
    assert [{k: v for k, v in e.items() if k != "execution_id"} for e in events[:snapshot_seq]] == [
        {k: v for k, v in e.items() if k != "execution_id"} for e in events_before[:snapshot_seq]]
    assert events[-1]["type"] == "done" and events[-1]["status"] == "done"

    # the same plan and seed, run in one go by the simulator
    mission = Mission.model_validate(s.request("GET", f"/api/missions/{mid}")[1]["mission"])
    ref = FleetSimulator(PlanDocument.model_validate(plan), mission, sea=Sea("calm", 1), seed=1, dt=DEFAULT_DT_S)
    ref.run()
    assert _step_events(events) == _step_events([{"type": "event", **e} for e in ref.drain_events()])
    assert done["discrepancy"] == ref.discrepancy()
    assert done["sim_time_s"] == pytest.approx(ref.t, abs=1e-6)
