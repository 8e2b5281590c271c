"""Schemathesis against the app's own OpenAPI schema, in process (ASGI), with the operator token.

Every documented operation gets generated requests, valid and invalid; every answer must be no
5xx, a documented status code, and a body that matches the documented schema. Path ids are now
and then steered to a stored mission or plan so the cases reach past the 404s. Plan solving is
capped at a fraction of a second on the fleet engine, and the execution routes (which start
simulations) are left out. Derandomised: the same cases every run.
"""

from __future__ import annotations

import atexit
import itertools
import shutil
import tempfile
from pathlib import Path

import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import (
    content_type_conformance,
    not_a_server_error,
    response_schema_conformance,
    status_code_conformance,
)

from conftest import load_example
from pierside.api.app import create_app
from pierside.config import load_settings
from pierside.core.planner import plan_mission
from pierside.models.mission import Mission
from pierside.store import open_store

TOKEN = "fuzz-operator-" + "f" * 20
AUTH = {"Authorization": f"Bearer {TOKEN}"}
DATA = Path(tempfile.mkdtemp(prefix="pierside-fuzz-"))
atexit.register(shutil.rmtree, DATA, ignore_errors=True)
PAPER = load_example("paper-example.json")
MISSION_ID, PUT_ID, PLAN_ID = "m-fuzz", "m-fuzz-put", "p-fuzz"
EXAMPLES_PER_OPERATION = 250


def _seed() -> None:
    store = open_store(DATA)
    try:
        doc = Mission.model_validate(PAPER).model_dump(mode="json", exclude_none=True)
        store.create_mission(MISSION_ID, doc)
        store.create_mission(PUT_ID, doc)
        out = plan_mission(Mission.model_validate(PAPER), engine="fleet", time_limit_s=0.5, mission_id=MISSION_ID,
                           plan_id=PLAN_ID)
        store.save_plan(out.plan.model_dump(mode="json", by_alias=True), out.pddl or None)
    finally:
        store.close()


_seed()
APP = create_app(load_settings({"PIERSIDE_DATA_DIR": str(DATA), "PIERSIDE_OPERATOR_TOKEN": TOKEN,
                                "PIERSIDE_MAX_QUEUE": "16"}))
# left out: the execution routes (they start simulations), and /api/tools/split-surveys, whose body
# schema makes schemathesis 4.32 give up ("Cannot generate an array with 1 demanded elements": a
# generator limit, not an answer of the app; test_api covers that route)
schema = schemathesis.openapi.from_asgi("/openapi.json", APP).exclude(
    path_regex=r"(/executions|/replan$|/evaluate$|^/api/tools/split-surveys$)")
_counters: dict[str, itertools.count] = {}


def _steer(case) -> None:
    """Point some cases at stored data, and keep solves short."""
    op = f"{case.method} {case.path}"
    n = next(_counters.setdefault(op, itertools.count()))
    params = case.path_parameters or {}
    solving = case.method == "POST" and case.path.endswith("/plans")
    if "mission_id" in params and case.method != "DELETE":
        every = 8 if solving else 3
        if n % every == 0:
            params["mission_id"] = PUT_ID if case.method == "PUT" else MISSION_ID
    if "plan_id" in params and case.method != "DELETE" and n % 3 == 0:
        params["plan_id"] = PLAN_ID
    if solving and isinstance(case.body, dict):
        t = case.body.get("time_limit_s")
        if isinstance(t, int | float) and not isinstance(t, bool) and 0 < t <= 300:
            case.body["time_limit_s"] = min(float(t), 0.3)
        if case.body.get("engine") in ("auto", "lpg", "ortools"):
            case.body["engine"] = "fleet"


@schema.parametrize()
@settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
def test_every_operation_conforms(case):
    _steer(case)
    case.call_and_validate(headers=AUTH, checks=[not_a_server_error, status_code_conformance,
                                                 content_type_conformance, response_schema_conformance])


def test_fuzzing_reached_the_stored_data():
    """The steering works: the stored plan and mission were read (and the fuzzing ran at all)."""
    assert sum(1 for k in _counters if k.startswith("GET /api/plans")) >= 1
    total = sum(next(c) for c in _counters.values())
    print(f"fuzzed {total} cases over {len(_counters)} method-path pairs")
    assert total >= 1000
