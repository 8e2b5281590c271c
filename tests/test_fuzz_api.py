"""Schemathesis against a real server whose store holds missions, plans and executions.

A real server (`python -m pierside.api` on 127.0.0.1, a free port) per store, SQLite and
PostgreSQL, seeded over its own API with two missions, a solved plan, a finished execution and
running ones. Then:
  - every documented operation gets generated requests, valid and invalid, path ids now and then
    steered to the stored objects so the cases reach past the 404s;
  - the stateful phase follows the OpenAPI links (mission -> plan -> execution, IMC, evaluation);
  - the failures found so far are replayed as regression tests.
Every answer must be no 5xx, a documented status code and content type, and a body that matches
the documented schema. Solves are capped at a fraction of a second on the fleet engine and
executions run at the top time scale, so the fuzzing costs what it generates. Derandomised: the
same cases every run. PIERSIDE_FUZZ_EXAMPLES / PIERSIDE_FUZZ_STATEFUL scale it up for a campaign
by hand (a few thousand cases per store).
"""

from __future__ import annotations

import contextlib
import http.client
import itertools
import json
import os
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pg_cluster
import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis.errors import FlakyStrategyDefinition, Unsatisfiable
from schemathesis import GenerationMode
from schemathesis.checks import (
    content_type_conformance,
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
)
from schemathesis.core.errors import InvalidSchema

from conftest import load_example

ROOT = Path(__file__).resolve().parents[1]
TOKEN = "fuzz-operator-" + "f" * 20
AUTH = {"Authorization": f"Bearer {TOKEN}"}
PAPER = load_example("paper-example.json")
EXAMPLES_PER_OPERATION = int(os.environ.get("PIERSIDE_FUZZ_EXAMPLES", "15"))
STATEFUL_EXAMPLES = int(os.environ.get("PIERSIDE_FUZZ_STATEFUL", "5"))
STATEFUL_RUNS = 2
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]

MAX_TIME_SCALE = 10_000  # executions the fuzzing starts end in a fraction of a second
FUZZ_SETTINGS = dict(deadline=None, derandomize=True, database=None, suppress_health_check=list(HealthCheck))


class LiveServer:
    """The server as a subprocess in a session of its own, with its output kept in a file."""

    def __init__(self, data_dir: Path, **env: str) -> None:
        self.port = pg_cluster.free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.log = data_dir.parent / f"fuzz-server-{self.port}.log"
        data_dir.mkdir(parents=True, exist_ok=True)
        self.env = {**os.environ, "PIERSIDE_HOST": "127.0.0.1", "PIERSIDE_PORT": str(self.port),
                    "PIERSIDE_DATA_DIR": str(data_dir), "PIERSIDE_OPERATOR_TOKEN": TOKEN,
                    "PIERSIDE_MAX_QUEUE": "16", "PYTHONUNBUFFERED": "1", **env}
        self.env.pop("PIERSIDE_FRONTEND_DIST", None)
        self.proc: subprocess.Popen | None = None

    def start(self) -> LiveServer:
        self._fh = open(self.log, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen([sys.executable, "-m", "pierside.api"], cwd=ROOT, env=self.env,
                                     stdout=self._fh, stderr=subprocess.STDOUT, start_new_session=True)
        t0 = time.monotonic()
        # the first health answer probes every engine: on a loaded machine that takes a while
        while time.monotonic() - t0 < 180:
            if self.proc.poll() is not None:
                raise AssertionError(f"the server exited:\n{self.output()}")
            with contextlib.suppress(OSError):
                if self.request("GET", "/api/health", timeout=30)[0] == 200:
                    return self
            time.sleep(0.3)
        raise AssertionError(f"the server did not answer:\n{self.output()}")

    def output(self) -> str:
        return self.log.read_text(errors="replace")[-4000:] if self.log.exists() else ""

    def request(self, method: str, path: str, body: object = None, timeout: float = 60) -> tuple[int, Any]:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=timeout)
        try:
            conn.request(method, path, body=None if body is None else json.dumps(body),
                         headers={"content-type": "application/json", **AUTH})
            r = conn.getresponse()
            text = r.read().decode(errors="replace")
            try:
                return r.status, json.loads(text)
            except ValueError:
                return r.status, text
        finally:
            conn.close()

    def stop(self) -> None:
        if self.proc is not None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.proc.pid, 15)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(self.proc.pid, 9)
                self.proc.wait(30)
        self._fh.close()


def _wait_status(server: LiveServer, eid: str, want: str, timeout: float = 60) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        status, doc = server.request("GET", f"/api/executions/{eid}")
        assert status == 200, doc
        if doc["status"] == want:
            return doc
        time.sleep(0.2)
    raise AssertionError(f"execution {eid} not {want} in {timeout} s: {doc}")


def seed(server: LiveServer) -> dict[str, Any]:
    """What the store holds before fuzzing: ids of each kind of object, made through the API."""
    ids: dict[str, Any] = {}
    status, m = server.request("POST", "/api/missions", PAPER)
    assert status == 201, m
    ids["mission"] = m["id"]
    ids["put_mission"] = server.request("POST", "/api/missions", {**PAPER, "name": "fuzz-put"})[1]["id"]
    status, plan = server.request("POST", f"/api/missions/{ids['mission']}/plans",
                                  {"engine": "fleet", "time_limit_s": 0.5})
    assert status == 201 and plan["status"] == "solved", plan
    ids["plan"], ids["vehicle"] = plan["id"], plan["steps"][0]["vehicle"]
    status, done = server.request("POST", f"/api/plans/{plan['id']}/executions",
                                  {"time_scale": MAX_TIME_SCALE, "seed": 1, "sea": "realistic"})
    assert status == 201, done
    _wait_status(server, done["id"], "done")
    ids["finished"] = done["id"]
    # running for the whole run (the plan takes about 40 min at 1x); the abortable ones are the
    # only ones abort is steered to, so the running one stays running
    ids["running"] = [server.request("POST", f"/api/plans/{plan['id']}/executions",
                                     {"time_scale": 1, "seed": k, "sea": "rough"})[1]["id"] for k in (2, 3)]
    ids["abortable"] = [server.request("POST", f"/api/plans/{plan['id']}/executions",
                                       {"time_scale": 1, "seed": k})[1]["id"] for k in (4, 5, 6)]
    for eid in ids["running"] + ids["abortable"]:
        _wait_status(server, eid, "running")
    return ids


@pytest.fixture(scope="module", params=["sqlite", "postgres"])
def live(request, tmp_path_factory):
    """(server, ids, counters) on one store, seeded; stopped after the module."""
    env: dict[str, str] = {}
    url = None
    if request.param == "postgres":
        url = pg_cluster.fresh_database()
        env["PIERSIDE_DATABASE_URL"] = url
    else:
        env["PIERSIDE_DATABASE_URL"] = ""
    server = LiveServer(tmp_path_factory.mktemp(f"fuzz-{request.param}") / "data", **env).start()
    try:
        yield server, seed(server), Counter()
    finally:
        server.stop()
        if url:
            pg_cluster.drop_database(url)


@pytest.fixture(scope="module")
def api_schema(live):
    server = live[0]
    # left out: /api/tools/split-surveys, whose body schema makes schemathesis 4.32 give up ("Cannot
    # generate an array with 1 demanded elements": a generator limit; test_api covers that route)
    return schemathesis.openapi.from_url(f"{server.base}/openapi.json").exclude(
        path_regex=r"^/api/tools/split-surveys$")


_turns: dict[str, itertools.count] = {}


def steer(case, ids: dict[str, Any]) -> None:
    """Point some cases at stored objects, and keep solves and executions short."""
    op = f"{case.method} {case.path}"
    n = next(_turns.setdefault(op, itertools.count()))
    params = case.path_parameters if case.path_parameters is not None else {}
    solving = case.method == "POST" and case.path.endswith(("/plans", "/replan"))
    if case.method != "DELETE" and n % (6 if solving else 3) == 0:
        if "mission_id" in params:
            params["mission_id"] = ids["put_mission"] if case.method == "PUT" else ids["mission"]
        if "plan_id" in params:
            params["plan_id"] = ids["plan"]
        if "vehicle" in params and n % 2 == 0:
            params["vehicle"] = ids["vehicle"]
        if "execution_id" in params:
            if case.path.endswith(("/abort", "/emergency-abort", "/replan")):
                params["execution_id"] = ids["abortable"][(n // 3) % len(ids["abortable"])]
            else:
                every = [ids["finished"], *ids["running"]]
                params["execution_id"] = every[(n // 3) % len(every)]
    if case.path.endswith(("/abort", "/emergency-abort", "/replan")) and params.get("execution_id") in ids["running"]:
        # the stateful phase finds the running ones too (schemathesis infers links from the list);
        # a replan to `tasks: []` or one near contact ends a run in seconds (seen in a full run:
        # a "running" one came back done), so abort and replan go to the abortable ones
        params["execution_id"] = ids["abortable"][n % len(ids["abortable"])]
    query = case.query if isinstance(case.query, dict) else None
    r = query.get("runs") if query is not None else None
    if isinstance(r, int) and not isinstance(r, bool) and 5 < r <= 500:
        query["runs"] = 5  # GET .../evaluate: hundreds of simulated runs took over a minute under load
    body = case.body if isinstance(case.body, dict) else None
    if body is not None and case.method == "POST":
        t = body.get("time_limit_s")
        if isinstance(t, int | float) and not isinstance(t, bool) and 0 < t <= 300:
            body["time_limit_s"] = min(float(t), 0.3)
        if body.get("engine") in ("auto", "lpg", "ortools"):
            body["engine"] = "fleet"
        r = body.get("robust_runs")
        if isinstance(r, int) and not isinstance(r, bool) and 5 <= r <= 200:
            body["robust_runs"] = 5
        if case.path.endswith("/executions"):
            s = body.get("time_scale")
            if s is None or (isinstance(s, int | float) and not isinstance(s, bool) and 0 < s <= MAX_TIME_SCALE):
                body["time_scale"] = MAX_TIME_SCALE


def _count(counters: Counter, case, status: int) -> None:
    counters["cases"] += 1
    counters[f"{status // 100}xx"] += 1
    counters[f"op {case.method} {case.path}"] += 1


def test_every_operation_conforms(api_schema, live):
    """Each operation in turn, valid and invalid requests; every failure is listed at the end."""
    _, ids, counters = live
    t0 = time.monotonic()
    failures: list[str] = []
    limited: dict[str, str] = {}
    unsent: list[str] = []
    for result in api_schema.get_all_operations():
        operation = result.ok()
        t_op = time.monotonic()
        sent_before = counters[f"op {operation.method.upper()} {operation.path}"]
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):

            @given(case=operation.as_strategy(generation_mode=mode))
            @settings(max_examples=EXAMPLES_PER_OPERATION, **FUZZ_SETTINGS)
            def fuzz(case) -> None:
                steer(case, ids)
                response = case.call(headers=AUTH, timeout=60)
                _count(counters, case, response.status_code)
                case.validate_response(response, checks=CHECKS)

            try:
                fuzz()
            except Unsatisfiable:
                pass  # nothing in the operation to get wrong (no parameters, no body): no negative cases
            except InvalidSchema as e:
                # schemathesis 4.32's generator gives up on some invalid arrays ("Cannot generate an
                # array with 1 demanded elements"): a limit of the generator, not an answer of the app
                counters["generator limits"] += 1
                limited[f"{operation.label} ({mode})"] = str(e).splitlines()[0]
            except Exception as e:  # noqa: BLE001 - every operation gets its turn; all are reported
                failures.append(f"{operation.label} ({mode}): {e}")
        if counters[f"op {operation.method.upper()} {operation.path}"] == sent_before:
            unsent.append(operation.label)
        print(f"{operation.label}: {time.monotonic() - t_op:.1f} s")
    counters["seconds"] += round(time.monotonic() - t0)
    print(f"generator limits (negative cases it could not make): {limited}")
    assert not failures, "\n\n".join(failures)
    # every operation got requests: none left out in silence by a generator that gave up
    assert not unsent, f"operations fuzzed with no request at all: {unsent}; generator limits: {limited}"
    assert counters["cases"] >= 300 and counters["5xx"] == 0, dict(counters)


def test_stateful_phase_walks_the_links(api_schema, live):
    """Scenarios along the links: a stored mission is read, replaced, planned; its plan is read,
    executed, exported to IMC, evaluated."""
    _, ids, counters = live
    assert api_schema.statistic.transitions.total >= 10, "the OpenAPI links are missing"
    followed: Counter = Counter()

    class Workflow(api_schema.as_state_machine()):
        def before_call(self, case) -> None:
            steer(case, ids)

        def get_call_kwargs(self, case) -> dict[str, Any]:
            return {"headers": AUTH, "timeout": 60}

        def after_call(self, response, case) -> None:
            _count(counters, case, response.status_code)
            followed[f"{case.method} {case.path}"] += 1

        def validate_response(self, response, case, additional_checks=None, **kwargs) -> None:
            case.validate_response(response, checks=CHECKS, transport_kwargs=kwargs)

    # Short runs, no shrinking: the server's state moves on (executions run, solves finish), so the
    # same choices do not always meet the same answers, and hypothesis stops a run it cannot replay
    # (FlakyStrategyDefinition). That is the server being alive, not a failure: the next run goes
    # on. A failed check is raised as it is.
    completed = 0
    for _ in range(STATEFUL_RUNS):
        try:
            Workflow.run(settings=settings(max_examples=STATEFUL_EXAMPLES, stateful_step_count=6,
                                           phases=[Phase.generate], deadline=None, derandomize=False,
                                           database=None, suppress_health_check=list(HealthCheck)))
            completed += 1
        except FlakyStrategyDefinition:
            counters["stateful runs cut short"] += 1
    print(f"stateful: {completed} of {STATEFUL_RUNS} runs complete, {sum(followed.values())} calls: "
          f"{dict(followed.most_common())}")
    # the walk went past the creating operations to what uses their ids
    assert followed["POST /api/missions/{mission_id}/plans"] >= 1, followed
    assert followed["POST /api/plans/{plan_id}/executions"] >= 1, followed


def test_the_fuzzing_reached_the_stored_objects(live):
    """The running executions the fuzzing was pointed at still run (run alone, before any fuzzing,
    it holds too: the counts are asserted where the cases are sent)."""
    server, ids, counters = live
    print(f"fuzzed {counters['cases']} cases: {counters['2xx']} 2xx, {counters['4xx']} 4xx, "
          f"{counters['5xx']} 5xx over {sum(1 for k in counters if k.startswith('op '))} operations "
          f"in {counters['seconds']} s")
    assert counters["5xx"] == 0
    for eid in ids["running"]:
        assert server.request("GET", f"/api/executions/{eid}")[1]["status"] == "running"


# -- replays of what fuzzing found ------------------------------------------------------------------
# NOTE for the integrator: the two tests below replay the 500s of issue 14. They fail on the
# `quality` branch until the executive helper's bounds in api/routes/executions.py are merged
# (`after` bounded to what the store takes; replan bodies validated to a 422): not xfailed on purpose.

def test_replay_events_after_a_number_larger_than_the_store_takes(live):
    server, ids, _ = live
    status, body = server.request("GET", f"/api/executions/{ids['finished']}/events?after=2930386750684000157696")
    assert status == 422, (status, body)
    assert body["detail"][0]["loc"][-1] == "after", body


def test_replay_replan_of_a_running_execution_with_generated_bodies(live):
    """Bodies of the kinds schemathesis generated for .../replan, on a running execution: each is
    planned (201) or refused with a 4xx that names the field, never a 500."""
    server, ids, _ = live
    contact = {"id": "c-new", "type": "sample", "payload": "camera", "point": [-8.7043, 41.1842]}
    bodies = [
        {"engine": "fleet", "time_limit_s": 0.3, "tasks": []},
        {"engine": "fleet", "time_limit_s": 0.3, "tasks": [contact]},
        {"engine": "fleet", "time_limit_s": 5e-324, "tasks": [contact]},
        {"engine": "fleet", "time_limit_s": 0.3, "tasks": [{**contact, "held_by": "auv-1"}]},
        {"engine": "fleet", "time_limit_s": 0.3, "tasks": [{**contact, "id": "auv-1"}]},
        {"engine": "fleet", "time_limit_s": 0.3, "tasks": [contact, {**contact, "id": "C-NEW"}]},
        {"engine": "fleet", "time_limit_s": 0.3, "tasks": [{**contact, "payload": "0"}]},
        {"engine": "fleet", "time_limit_s": 0.3, "tasks": [{**contact, "point": [0.0, 0.0]}]},
        {"engine": "0", "time_limit_s": 0.3},
        {"engine": "fleet", "time_limit_s": 0.3, "tasks": [{"id": "a-0", "type": "survey", "payload": "sidescan",
                                                             "area": {"type": "Polygon", "coordinates": [
                                                                 [[0, 0], [0, 1e-9], [1e-9, 0], [0, 0]]]}}]},
    ]
    for body in bodies:
        status, answer = server.request("POST", f"/api/executions/{ids['running'][0]}/replan", body)
        assert status < 500, (body, status, answer, server.output())
        if status == 422:
            assert answer["detail"] and all(d["loc"] for d in answer["detail"]), (body, answer)
        time.sleep(0.2)  # let a switch settle before the next replan (409 while replanning)
